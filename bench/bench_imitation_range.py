"""The imitation clones against their teachers off the training data: paper_1500, paper_1200 and
seeded `random` profiles whose seeds no collection or DAgger round used, each run twice in the
closed loop of the pure cores (ESM plant, LSTM estimator, NMPC; nmpc_node.closed_loop): once
with the NMPC driving (its main-job configuration, preview 4), once with the clone driving.

    .venv/bin/python bench/bench_imitation_range.py [--pairs speed,paper] [--seeds 900,901,902]
        [--json FILE]

Prints per profile the teacher's and the clone's average NOx and load error, the clone's NOx
change against the teacher [%] and its load error change [points].
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

# pair: (LSTM model, policy, the teacher NMPC's controller: its configuration)
PAIRS = {"paper": ("paper", "paper", "nmpc"), "speed": ("speed_aware", "speed_aware", "nmpc_speed")}


def run(lstm: str, policy: str, teacher: str, profile, clone: bool) -> dict:
    from engine_common.metrics import closed_loop_summary
    from engine_lstm.artifact import load_artifact
    from imitation_node.collect import START
    from imitation_node.core import ImitationCore
    from imitation_node.policy import load_policy
    from nmpc_node.closed_loop import NmpcLoop
    from nmpc_node.config import config_of
    loop = NmpcLoop(load_artifact(lstm), config_of(teacher), profile, initial=START)
    core = ImitationCore(load_policy(policy)) if clone else None

    def drive(k1, out, t_ref, speed):
        return core.step(out.torque_nm, out.nox_ppm, out.p_man_pa, t_ref, speed).u
    log = loop.run(drive=drive if clone else None)
    u = np.array(log.u)
    return closed_loop_summary(log.torque, log.torque_ref, log.nox, u[:, 0], log.solve_ms)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", default="speed,paper")
    ap.add_argument("--seeds", default="900,901,902")
    ap.add_argument("--cycles", type=int, default=0, help="cycles per profile (0: all; random: 1476)")
    ap.add_argument("--json", default="")
    a = ap.parse_args()
    from engine_sim_node.reference import PAPER_CYCLES, load
    profiles = [load("paper_1500"), load("paper_1200")] + [
        load("random", cycles=PAPER_CYCLES, seed=int(s)) for s in a.seeds.split(",") if s]
    names = ["paper_1500", "paper_1200"] + [f"random seed {s}" for s in a.seeds.split(",") if s]
    if a.cycles:
        profiles = [p.truncated(a.cycles) for p in profiles]
    rows = []
    t0 = time.monotonic()
    for pair in a.pairs.split(","):
        lstm, policy, teacher = PAIRS[pair]
        for name, prof in zip(names, profiles):
            t = run(lstm, policy, teacher, prof, clone=False)
            c = run(lstm, policy, teacher, prof, clone=True)
            row = dict(pair=pair, profile=name, teacher_avg_nox_ppm=t["avg_nox_ppm"],
                       clone_avg_nox_ppm=c["avg_nox_ppm"],
                       teacher_load_error_pct=t["load_error_pct"],
                       clone_load_error_pct=c["load_error_pct"],
                       nox_change_pct=100.0 * (c["avg_nox_ppm"] - t["avg_nox_ppm"])
                       / t["avg_nox_ppm"],
                       load_error_change_points=c["load_error_pct"] - t["load_error_pct"],
                       fq_change_pct=100.0 * (c["avg_fq_mg"] - t["avg_fq_mg"]) / t["avg_fq_mg"])
            rows.append(row)
            print(f"{pair:6s} {name:18s} NOx {t['avg_nox_ppm']:6.1f} -> {c['avg_nox_ppm']:6.1f} "
                  f"ppm ({row['nox_change_pct']:+.2f} %), load error {t['load_error_pct']:.2f} "
                  f"-> {c['load_error_pct']:.2f} % ({row['load_error_change_points']:+.2f} "
                  f"points)", flush=True)
    doc = dict(command="python bench/bench_imitation_range.py " + " ".join(sys.argv[1:]),
               machine=platform.processor() or platform.machine(), rows=rows,
               wall_s=round(time.monotonic() - t0, 1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
