"""NMPC vs the benchmark ECU on one profile, pure cores (no DDS): the numbers used to choose the
NMPC's cost scales. `python bench/tune_nmpc.py [--cycles N] [--profile P] [--set k=v ...]`."""
from __future__ import annotations

import argparse
import json

import numpy as np

from benchmark_ecu_node.ecu import BenchmarkEcu
from benchmark_ecu_node.maps import load_maps
from engine_common.limits import NOX_LIMIT_PPM
from engine_common.metrics import closed_loop_summary
from engine_sim_node.esm import EngineModel
from engine_sim_node.reference import load
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import NmpcConfig
from engine_lstm import load_artifact
from engine_lstm.artifact import DEFAULT_ARTIFACT


def ecu_run(prof):
    ecu = BenchmarkEcu(load_maps())
    plant = EngineModel()
    u = np.asarray(ecu.command(prof.speed_rpm[0], prof.torque_ref_nm[0]), float)
    plant.reset(*u, prof.speed_rpm[0])
    T, N, F = [], [], []
    for k in range(1, prof.cycles + 1):
        u = ecu.command(prof.speed_rpm[k], prof.torque_ref_nm[k])
        o = plant.step(*u, prof.speed_rpm[k])
        T.append(o.torque_nm), N.append(o.nox_ppm), F.append(u[0])
    s = closed_loop_summary(T, prof.torque_ref_nm[1:], N, F, [])
    return dict(load_error_pct=s["load_error_pct"], avg_nox_ppm=s["avg_nox_ppm"],
                avg_fq_mg=s["avg_fq_mg"],
                nox_over_525=float(np.mean(np.array(N) > 1.05 * NOX_LIMIT_PPM))), tuple(
                    ecu.command(prof.speed_rpm[0], prof.torque_ref_nm[0]))


def nmpc_run(prof, art, cfg, start):
    log = NmpcLoop(art, cfg, prof, initial=start).run().arrays()
    # execution times without the first 10 cycles (start-up)
    s = closed_loop_summary(log["torque"], log["torque_ref"], log["nox"], log["u"][:, 0],
                            log["solve_ms"][10:])
    return dict(load_error_pct=s["load_error_pct"], avg_nox_ppm=s["avg_nox_ppm"],
                avg_fq_mg=s["avg_fq_mg"],
                nox_over_525=float(np.mean(log["nox"] > 1.05 * NOX_LIMIT_PPM)),
                mean_ms=s["exec_mean_ms"], p99_ms=s["exec_p99_ms"],
                max_ms=s["exec_max_ms"], mean_iter=float(log["iterations"].mean()),
                avg_soi=float(log["u"][:, 1].mean()), avg_vgt=float(log["u"][:, 2].mean()))


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=1476)
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    ap.add_argument("--set", nargs="*", default=[], help="NMPC settings, NAME=VALUE")
    a = ap.parse_args()
    changes = {}
    for kv in a.set:
        k, v = kv.split("=")
        changes[k] = type(getattr(NmpcConfig(), k))(v) if not isinstance(
            getattr(NmpcConfig(), k), bool) else v.lower() == "true"
    prof = load(a.profile, cycles=a.cycles)
    ecu, start = ecu_run(prof)
    nm = nmpc_run(prof, load_artifact(a.artifact), NmpcConfig().replace(**changes), start)
    out = dict(profile=a.profile, cycles=prof.cycles, settings=changes, ecu=ecu, nmpc=nm,
               nox_change_pct=100 * (nm["avg_nox_ppm"] - ecu["avg_nox_ppm"]) / ecu["avg_nox_ppm"],
               fq_change_pct=100 * (nm["avg_fq_mg"] - ecu["avg_fq_mg"]) / ecu["avg_fq_mg"])
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
