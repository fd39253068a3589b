"""kill -9 of the bag recorder at a random cycle, as the fault suite makes it (respawned after
0.5 s, as `engine-mpc run` respawns it), N runs in lockstep and N in real time at half speed
(docs/reliability.md, "A killed recorder"). For each run: the cycle of the kill, the cycles
lost from the bag, the bag's files, the fallback cycles and deadline misses, the wall time.

    python bench/bench_recorder_kill.py [--runs 5] [--seed 31] [--cycles 300] [--json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import random
import sys
import tempfile
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=31)
    ap.add_argument("--cycles", type=int, default=300)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from engine_common.procgraph import default_domain
    from engine_mpc import faults
    scenarios = {s.name: s for s in faults.SCENARIOS}
    rng = random.Random(args.seed)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_recorder_kill_") as tmp:
        for mode in ("kill_recorder", "kill_recorder_rt"):
            for i in range(args.runs):
                at = rng.randrange(20, args.cycles - 20)
                r = faults.run_scenario(scenarios[mode], default_domain(), Path(tmp) / f"{i}",
                                        cycles=args.cycles, fault_at=at)
                files = next((n.split(": ", 1)[1] for n in r.notes
                              if "continued in" in n), "")
                rows.append(dict(mode=r.mode, kill_at=at, lost=r.lost_cycles,
                                 files=files, fallback=r.fallback_cycles, misses=r.misses,
                                 outcome=r.outcome, wall_s=r.wall_s, verdict=r.verdict))
                print(f"[bench] {r.mode} kill at {at}: lost {r.lost_cycles}, "
                      f"{r.fallback_cycles} fallback, {r.misses} misses, {r.outcome}, "
                      f"{r.wall_s:.0f} s: {r.verdict}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(dict(machine=platform.processor() or platform.machine(), rows=rows),
                         indent=1))
    else:
        print("| mode | kill at cycle | cycles lost | bag files | fallback cycles | misses | "
              "outcome | wall [s] |")
        print("|---|---:|---:|---|---:|---:|---|---:|")
        for x in rows:
            print(f"| {x['mode']} | {x['kill_at']} | {x['lost']} | {x['files']} | "
                  f"{x['fallback']} | {x['misses']} | {x['outcome']} | {x['wall_s']:.0f} |")
    return 0 if all(x["lost"] == 0 for x in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
