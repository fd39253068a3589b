"""Does a stopped peer hold the real-time loop? The plant demo graph at 1x (80 ms cycles, 100
cycles, recorded); at cycle 20 the recorder is stopped (SIGSTOP) for 2 s, then continued. Per
run: the measurements a listener heard during the stall (about 25 when the plant went on), the
plant's overruns, and whether the plant was held (fewer than 20 heard).

    python bench/bench_stalled_peer.py --runs 40 [--depth 1000] [--profile FILE]

--profile sets FASTRTPS_DEFAULT_PROFILES_FILE for the graph (a file of your own: the project's
localhost profile is not then used, and under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
rmw_fastrtps adds its shared-memory transport): the configuration before `dds.init`, to compare.
A held run's plant threads are listed (`--stacks`: and their kernel stacks) while it is held.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from engine_common import topics
from engine_common.monitor import Collector
from engine_common.procgraph import child_pid, isolated_env

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "ros_ws" / "launch" / "plant_demo.launch.yaml"
BIN = Path(sys.executable).parent


def threads(pid: int, stacks: bool) -> list[str]:
    out = []
    for task in sorted(Path(f"/proc/{pid}/task").iterdir()):
        try:
            line = (task / "comm").read_text().strip()
            if stacks:
                line += "\n" + (task / "stack").read_text()
        except OSError:
            continue
        out.append(line)
    return out


def one_run(domain: int, depth: int, env: dict, bag: Path, stacks: bool) -> dict:
    from engine_interfaces.msg import EngineMeasurement
    proc = subprocess.Popen([str(BIN / "engine-mpc"), "launch", str(DEMO), "--domain-id",
                             str(domain), "cycles:=100", f"bag:={bag}",
                             "--set", "engine_sim_node.mode=realtime",
                             "--set", "engine_sim_node.real_time_factor=1.0",
                             "--set", f"bag_recorder.depth={depth}"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    col = Collector(domain, "stall_probe", {topics.MEASUREMENT: EngineMeasurement})
    seen: list[str] = []
    try:
        recorder = child_pid(proc.pid, "bag_recorder")
        plant = child_pid(proc.pid, "engine_sim_node")
        if not col.spin_until(lambda: len(col.messages[topics.MEASUREMENT]) >= 20, 60):
            raise RuntimeError("the run never reached cycle 20")
        os.kill(recorder, signal.SIGSTOP)
        t0 = time.monotonic()
        col.spin_until(lambda: False, 0.6)
        if len(col.messages[topics.MEASUREMENT]) <= 21:     # held: what is the plant doing?
            seen = threads(plant, stacks)
        col.spin_until(lambda: False, max(0.0, 2.0 - (time.monotonic() - t0)))
        os.kill(recorder, signal.SIGCONT)
        status = col.wait_done(30.0)
        proc.communicate(timeout=60)
    finally:
        col.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    heard = sum(1 for t in col.arrival[topics.MEASUREMENT] if t0 <= t <= t0 + 2.0)
    return dict(heard_during_stall=heard, overruns=status.overruns if status else None,
                held=heard < 20, plant_threads_while_held=seen)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--depth", type=int, default=1000, help="the recorder's queue depth")
    ap.add_argument("--profile", default="", help="FASTRTPS_DEFAULT_PROFILES_FILE for the graph")
    ap.add_argument("--domain-id", type=int, default=150)
    ap.add_argument("--stacks", action="store_true", help="kernel stacks of a held plant")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")   # the listener's too
    if args.profile:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = args.profile
    env = isolated_env(args.domain_id)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            domain = args.domain_id + i % 20
            env["ROS_DOMAIN_ID"] = str(domain)
            row = one_run(domain, args.depth, env, Path(tmp) / f"bag{i}", args.stacks)
            rows.append(row)
            if not args.json:
                print(f"run {i + 1}: {row['heard_during_stall']} measurements heard during the "
                      f"stall, {row['overruns']} overrun(s){', HELD' if row['held'] else ''}",
                      flush=True)
                for line in row["plant_threads_while_held"]:
                    print("   ", line.replace("\n", "\n    "))
    held = sum(r["held"] for r in rows)
    if args.json:
        print(json.dumps(dict(runs=rows, held=held), indent=1))
    else:
        print(f"held in {held} of {len(rows)} run(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
