"""Benchmark ECU execution time: one feed-forward command (three bilinear look-ups) per cycle.

Usage: .venv/bin/python bench/bench_ecu.py [--calls N] [--json]
Times BenchmarkEcu.command on the committed maps at the demands of the paper profiles (and with
both corrections on), as the node calls it once per engine cycle.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

from benchmark_ecu_node.ecu import BenchmarkEcu, Corrections
from benchmark_ecu_node.maps import load_maps
from engine_sim_node.reference import load


def time_calls(ecu: BenchmarkEcu, demands, repeats: int, **kw) -> dict:
    per_call = []
    clock = time.perf_counter_ns
    cmd = ecu.command
    for _ in range(repeats):
        for n, T in demands:
            t0 = clock()
            cmd(n, T, **kw)
            per_call.append(clock() - t0)
    per_call.sort()
    # a batch loop, too: the mean without the timer's own overhead per call
    t0 = clock()
    for _ in range(repeats):
        for n, T in demands:
            cmd(n, T, **kw)
    batch_us = (clock() - t0) / 1e3 / (repeats * len(demands))
    us = [v / 1e3 for v in per_call]
    return {"calls": len(us), "mean_us": statistics.mean(us), "median_us": us[len(us) // 2],
            "p99_us": us[int(0.99 * (len(us) - 1))], "max_us": us[-1], "loop_mean_us": batch_us}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200_000, help="calls per case (default 200000)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    maps = load_maps()
    demands = []
    for name in ("paper_1500", "paper_1200"):
        p = load(name)
        demands += list(zip(p.speed_rpm.tolist(), p.torque_ref_nm.tolist()))
    repeats = max(1, args.calls // len(demands))
    cases = {
        "feed-forward (default)": (BenchmarkEcu(maps), {}),
        "with both corrections": (BenchmarkEcu(maps, Corrections(True, True)),
                                  {"t_man_k": 320.0, "p_amb_pa": 90_000.0}),
    }
    results = {}
    for label, (ecu, kw) in cases.items():
        time_calls(ecu, demands[:1000], 1, **kw)   # warm-up
        results[label] = time_calls(ecu, demands, repeats, **kw)
    info = {"python": platform.python_version(), "calibration": maps.hash, "results": results}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"benchmark ECU command, calibration {maps.hash}, Python {info['python']}")
        for label, r in results.items():
            print(f"  {label:<24} {r['calls']} calls: mean {r['mean_us']:.2f} us, median "
                  f"{r['median_us']:.2f} us, p99 {r['p99_us']:.2f} us, max {r['max_us']:.1f} us; "
                  f"loop mean {r['loop_mean_us']:.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
