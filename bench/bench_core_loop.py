#!/usr/bin/env python3
"""The NMPC's pure-core closed loop (plant, estimator, NMPC with its fault policy:
nmpc_node.closed_loop.NmpcLoop) on one profile, timed whole: the per-cycle path of the NMPC's
core and solver without DDS. Run it under two trees alternately to compare them:

    PYTHONPATH=$(ls -d OLD/src/*/ | grep -v engine_interfaces | tr '\\n' :) python bench/bench_core_loop.py old
    PYTHONPATH=$(ls -d NEW/src/*/ | grep -v engine_interfaces | tr '\\n' :) python bench/bench_core_loop.py new

It prints the wall and CPU time of the loop, the mean solve time the core reports and a sum of
the commands (equal between trees that compute the same bits).
"""
import sys
import time

import numpy as np

from engine_lstm.artifact import load_artifact
from engine_sim_node.reference import load
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import NmpcConfig


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    label = argv[0] if argv else "tree"
    profile = argv[1] if len(argv) > 1 else "paper_1500"
    loop = NmpcLoop(load_artifact("paper"), NmpcConfig(), load(profile))
    t0, c0 = time.perf_counter(), time.process_time()
    log = loop.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"{label} {profile}: wall {wall:.3f} s, cpu {cpu:.3f} s, {len(log.u)} cycles, mean solve "
          f"{np.mean(log.solve_ms):.4f} ms, command sum {np.asarray(log.u).sum():.12g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
