"""What starting a graph costs, its nodes forked from the fork server against started the plain
way (ENGINE_MPC_FORK=0), in alternated pairs on this machine. Per run of one short closed-loop
graph through the main job's command (`engine-mpc run --cycles N --no-compare`):

- wall: the whole command, launch to exit (what a test or a sweep waits for per graph);
- start-up: launch to cycle 0 (`engine-mpc bench graph`'s figure, from the same graph);
- CPU: user + system seconds of the command and every process under it (nodes, server).

    python bench/bench_startup.py --pairs 5 [--controller ecu] [--cycles 60] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def one(fork: bool, controller: str, cycles: int, out: Path) -> dict:
    env = dict(os.environ, ENGINE_MPC_FORK="1" if fork else "0")
    cpu0, t0 = _children_cpu(), time.monotonic()
    res = subprocess.run([str(BIN / "engine-mpc"), "run", "--profiles", "paper_1500",
                          "--controllers", controller, "--cycles", str(cycles), "--out", str(out),
                          "--no-compare"], env=env, capture_output=True, text=True)
    wall, cpu = time.monotonic() - t0, _children_cpu() - cpu0
    if res.returncode != 0:
        raise SystemExit(f"run failed ({res.returncode}):\n{res.stderr[-2000:]}")
    bench = subprocess.run([str(BIN / "engine-mpc"), "bench", "graph", "--controller", controller,
                            "--profile", "paper_1500", "--cycles", str(cycles), "--json"],
                           env=env, capture_output=True, text=True)
    startup = json.loads(bench.stdout).get("startup_s") if bench.returncode == 0 else None
    return {"fork": fork, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "startup_s": None if startup is None else round(startup, 3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--controller", default="ecu")
    ap.add_argument("--cycles", type=int, default=60)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            # alternate which goes first: the VM's speed drifts within a pair too
            for fork in ((True, False) if i % 2 == 0 else (False, True)):
                rows.append(dict(one(fork, args.controller, args.cycles, Path(tmp) / str(i)),
                                 pair=i))
                print(f"pair {i} {'fork ' if fork else 'plain'}: " + ", ".join(
                    f"{k} {v}" for k, v in rows[-1].items() if k.endswith("_s")),
                    file=sys.stderr, flush=True)
    summary = {}
    for key in ("wall_s", "cpu_s", "startup_s"):
        ratios = []
        for i in range(args.pairs):
            f = next(r[key] for r in rows if r["pair"] == i and r["fork"])
            p = next(r[key] for r in rows if r["pair"] == i and not r["fork"])
            if f is not None and p:
                ratios.append(f / p)
        summary[key] = {
            "fork_median": statistics.median(r[key] for r in rows if r["fork"] and r[key]),
            "plain_median": statistics.median(r[key] for r in rows if not r["fork"] and r[key]),
            "ratio_median": round(statistics.median(ratios), 3) if ratios else None,
            "ratio_range": [round(min(ratios), 3), round(max(ratios), 3)] if ratios else None}
    if args.json:
        print(json.dumps({"runs": rows, "summary": summary}, indent=1))
    else:
        print(f"{args.controller}, {args.cycles} cycles, {args.pairs} alternated pairs "
              "(fork / plain)")
        for key, s in summary.items():
            print(f"  {key:<10} fork {s['fork_median']:.2f}  plain {s['plain_median']:.2f}  "
                  f"paired ratio median {s['ratio_median']} {s['ratio_range']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
