"""`engine-mpc bench lpv`: the LPV-MPC's execution time beside the NMPC's, in one run.

One closed loop of the pure cores on the ESM, driven by the NMPC (SQP, the graph's settings);
every cycle the LPV-MPC answers the same measurement and reference as well (its history and bias
updated from the same measurements, its QP solved), and both are timed: the NMPC's solve and the
LPV-MPC's whole step (history, prediction, QP). Ratios are of means over the same cycles.

`--pair default` (the default) times the main job's two: the LPV-MPC as the controller `lpv`
runs it (the scheduled model, `core.SCHEDULED`) beside the default NMPC (the speed-aware model,
`nmpc_node.config.DEFAULT`); `--pair paper` the paper's: the 1500 rpm model with `LpvConfig()`
beside the NMPC in the paper's configuration.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from engine_lstm.artifact import DEFAULT_ARTIFACT, SPEED_ARTIFACT, load_artifact
from engine_lstm.clstm import model_form
from engine_sim_node.esm import EngineModel
from engine_sim_node.reference import ReferencePlayer, load
from nmpc_node.config import config_of
from nmpc_node.controller import NmpcController
from nmpc_node.core import NmpcCore
from nmpc_node.estimator import LstmEstimator

from .core import SCHEDULED, LpvConfig, LpvController, LpvEstimator, LpvMpcCore
from .model import CONTROLLER_MODEL, DEFAULT_MODEL, load_model

# pair: (the NMPC's model, its controller, the LPV model, the LPV-MPC's settings)
PAIRS = {"default": (SPEED_ARTIFACT, "nmpc_speed", CONTROLLER_MODEL, SCHEDULED),
         "paper": (DEFAULT_ARTIFACT, "nmpc", DEFAULT_MODEL, LpvConfig())}


def run(profile: str, cycles: int, warmup: int, pair: str = "default") -> dict:
    prof = load(profile, cycles=cycles or None)
    art_path, controller, model_path, lcfg = PAIRS[pair]
    art, model = load_artifact(art_path), load_model(model_path)
    ncfg = config_of(controller)
    nmpc = NmpcController(NmpcCore(art, ncfg))
    lpv = LpvController(LpvMpcCore(model, lcfg))
    est, hist_est = LstmEstimator(model_form(art)), LpvEstimator(model, lcfg.bias_filter)
    player = ReferencePlayer(prof, preview=ncfg.horizon - 1)
    plant = EngineModel()
    u = np.array([40.0, 4.0, 85.0])
    speed = float(prof.speed_rpm[0])
    out = plant.reset(*u, speed)
    y = (out.torque_nm, out.p_man_pa, out.nox_ppm)
    e, h = est.update(0, u, speed, y), hist_est.update(0, u, y, speed)
    t_n, t_l = [], []
    for k1 in range(1, prof.cycles + 1):
        torque, speed, _, preview = player.at(k1)
        t_ref = [torque] + preview
        applied = None if k1 == 1 else u
        d = nmpc.step(k1, e.x, t_ref, e.bias, speed, applied=applied)
        t0 = time.perf_counter()
        lpv.step(k1, h, t_ref, applied=applied)
        t_l.append(1e3 * (time.perf_counter() - t0))
        t_n.append(d.solve_time_ms)
        u = np.asarray(d.u, float)
        out = plant.step(*u, speed)
        y = (out.torque_nm, out.p_man_pa, out.nox_ppm)
        e = est.update(k1, u, speed, y)
        t0 = time.perf_counter()
        h = hist_est.update(k1, u, y, speed)
        t_l[-1] += 1e3 * (time.perf_counter() - t0)
    n, lp = np.asarray(t_n[warmup:]), np.asarray(t_l[warmup:])
    stats = lambda a: dict(mean_ms=float(a.mean()), p99_ms=float(np.percentile(a, 99)),  # noqa
                           max_ms=float(a.max()))
    return dict(profile=profile, pair=pair, cycles=prof.cycles, warmup=warmup,
                lpv_model=model.identity(),
                nmpc_model=art.identity, nmpc=stats(n), lpv=stats(lp),
                nmpc_over_lpv_mean=float(n.mean() / lp.mean()),
                machine=f"{platform.processor() or platform.machine()}, {platform.system()}")


def main(argv: list[str] | None = None) -> int:
    """the LPV-MPC's execution time beside the NMPC's, one closed-loop run of the pure cores"""
    ap = argparse.ArgumentParser(prog="engine-mpc bench lpv", description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=0, help="cycles of the profile (0: all)")
    ap.add_argument("--warmup", type=int, default=10, help="cycles left out of the timings")
    ap.add_argument("--pair", choices=sorted(PAIRS), default="default",
                    help="the main job's two (default) or the paper's configurations")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = run(a.profile, a.cycles, a.warmup, a.pair)
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        print("| controller | mean [ms] | p99 [ms] | max [ms] |\n|---|---|---|---|")
        for k, label in (("nmpc", "LSTM-NMPC (SQP solve)"), ("lpv", "LPV-MPC (whole step)")):
            s = res[k]
            print(f"| {label} | {s['mean_ms']:.3f} | {s['p99_ms']:.3f} | {s['max_ms']:.3f} |")
        print(f"NMPC / LPV-MPC, mean: {res['nmpc_over_lpv_mean']:.1f}x "
              f"({res['cycles']} cycles of {res['profile']}, the {res['pair']} pair, "
              f"{res['machine']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
