"""The live view's cost: the same lockstep closed loop with and without the Foxglove bridge (a
client subscribed to every channel, as the Foxglove app is), run alternately, side by side.

Per run: the wall time from the start of the run to the plant's final status, and the bridge's
CPU time in that span; per pair, whether the recorded measurements are equal (lockstep: they must be).

    python bench/bench_live.py [--controllers ecu,nmpc] [--cycles 600] [--repeats 3]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import yaml

TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """utime + stime of a live process, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def layout_topics() -> set[str]:
    """What the committed Foxglove layout shows (docs/foxglove/): the realistic client."""
    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove" /
                         "engine-mpc.foxglove.json").read_text())
    out = set()
    for cfg in layout["configById"].values():
        for v in [p["value"] for p in cfg.get("paths", [])] + [cfg.get("topicPath", ""),
                                                              cfg.get("topicToRender", "")]:
            if v.startswith("/") and not v.startswith("/studio_script/"):
                out.add(v.partition(".")[0])
    return out


def one_run(controller: str, cycles: int, domain: int, bag: Path, live: bool,
            only: set | None = None, bridge: dict | None = None) -> dict:
    from engine_common import topics
    from engine_common.loopgraph import LIVE, closed_loop_graph
    from engine_common.monitor import Collector
    from engine_common.procgraph import ProcessGraph
    from engine_interfaces.msg import EngineMeasurement
    from engine_mpc.runner import start_point
    from live_bridge_node.client import Client, bridge_takes

    port = free_port()
    nodes = closed_loop_graph(controller, "paper_1500", start_point("paper_1500", cycles),
                              cycles=cycles, bag=str(bag), monitors=["bench_gate"],
                              live=dict(port=port, **(bridge or {})) if live else None).nodes
    client = None
    with ProcessGraph(nodes, domain) as g:
        if live:
            deadline = time.monotonic() + 60
            watch = only is None or only
            while not any("live view on ws://" in line for line in g.output[LIVE]):
                if time.monotonic() > deadline:
                    raise RuntimeError("the bridge did not start: " + "\n".join(g.output[LIVE]))
                time.sleep(0.05)
            want = (topics.MEASUREMENT, topics.REFERENCE)
        if live and watch:
            client = Client(port, until=want, only=only).start()
            while not client.subscribed >= set(want):
                if client.error or time.monotonic() > deadline:
                    raise RuntimeError(f"the client did not subscribe: {client.error}")
                time.sleep(0.05)
            bridge_takes(domain, want)
        # the gate opens the run; it is timed from its first measurement to its final status
        with Collector(domain, "bench_gate", listen={topics.MEASUREMENT: EngineMeasurement}) as gate:
            gate.spin_until(lambda: bool(gate.messages[topics.MEASUREMENT]), 120)
            t0 = time.monotonic()
            cpu0 = cpu_s(g.procs[LIVE].pid) if live else 0.0
            own0 = time.process_time()   # this process: the gate, and the client's thread
            status = gate.wait_done(1800, linger_s=0.0)
            wall = time.monotonic() - t0
            own = time.process_time() - own0
            # the bridge's CPU time during the run (its start-up, imports included, is not)
            bridge_cpu = cpu_s(g.procs[LIVE].pid) - cpu0 if live and g.procs[LIVE].poll() is None \
                else None
        g.wait(20)
    frames = 0
    if client is not None:
        client.stop()
        frames = sum(1 for t, _, _ in client.frames if t == topics.MEASUREMENT)
    if status is None or not status.done:
        raise RuntimeError(f"{controller} run did not finish: {status}")
    return dict(live=live, wall_s=wall, bridge_cpu_s=bridge_cpu, bench_cpu_s=own,
                measurements_seen=frames,
                outcome=f"{status.outcome} ({status.misses} misses, {status.reason})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", default="ecu,nmpc")
    ap.add_argument("--cycles", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--domain-id", type=int, default=210)
    ap.add_argument("--json", default=None, help="write the results here too")
    ap.add_argument("--keep", default=None, help="keep the bags in this folder")
    ap.add_argument("--client", choices=("all", "layout", "none"), default="all",
                    help="the client subscribes to every channel, or to what the committed "
                         "layout shows (default %(default)s)")
    ap.add_argument("--bridge", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of the bridge (e.g. background:=false), repeatable")
    args = ap.parse_args(argv)
    bridge = {}
    for item in args.bridge:
        name, sep, value = item.partition(":=")
        if not sep:
            ap.error(f"--bridge takes NAME:=VALUE, not {item!r}")
        bridge[name] = yaml.safe_load(value)   # as ros2 run's -p reads a value
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from engine_common import topics
    from engine_common.bag import BagReader
    results = []
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.keep or scratch
        for c in args.controllers.split(","):
            rows = []
            for i in range(args.repeats):
                for live in (False, True) if i % 2 == 0 else (True, False):
                    bag = Path(tmp) / f"{c}_{i}_{'live' if live else 'plain'}"
                    r = one_run(c, args.cycles, args.domain_id, bag, live,
                                {"all": None, "layout": layout_topics(), "none": set()}[args.client],
                                bridge)
                    r["bag"] = bag
                    rows.append(r)
                    print(f"{c} repeat {i} {'live ' if live else 'plain'}: {r['wall_s']:.2f} s, "
                          f"{r['outcome']}, this process (gate + client) CPU "
                          f"{r['bench_cpu_s']:.2f} s"
                          + (f", bridge CPU {r['bridge_cpu_s']:.2f} s, measurements seen "
                             f"{r['measurements_seen']}" if live else ""), flush=True)
            plain = [r for r in rows if not r["live"]]
            live = [r for r in rows if r["live"]]
            ref = BagReader(plain[0]["bag"]).by_cycle(topics.MEASUREMENT)
            equal = all(BagReader(r["bag"]).by_cycle(topics.MEASUREMENT) == ref for r in rows)
            mp, ml = (statistics.median(r["wall_s"] for r in x) for x in (plain, live))
            # best of N, and the median of each repeat's pair (run back to back, the order
            # alternating): this VM's run-to-run spread is its neighbours', not the bridge's
            bp, bl = (min(r["wall_s"] for r in x) for x in (plain, live))
            paired = statistics.median(b["wall_s"] / a["wall_s"] for a, b in zip(plain, live))
            results.append(dict(
                controller=c, cycles=args.cycles, repeats=args.repeats, client=args.client,
                bridge=bridge,
                plain_wall_s=[round(r["wall_s"], 2) for r in plain],
                live_wall_s=[round(r["wall_s"], 2) for r in live],
                ratio_median=round(ml / mp, 3), ratio_best=round(bl / bp, 3),
                ratio_paired=round(paired, 3),
                bridge_cpu_s=[round(r["bridge_cpu_s"], 2) for r in live if r["bridge_cpu_s"]],
                client_cpu_s=round(statistics.median(r["bench_cpu_s"] for r in live)
                                   - statistics.median(r["bench_cpu_s"] for r in plain), 2),
                every_measurement_seen=all(r["measurements_seen"] == args.cycles + 1 for r in live)
                if args.client != "none" else None,
                results_equal=equal))
    machine = f"{platform.node()} ({os.cpu_count()} CPUs, Python {platform.python_version()})"
    print(f"\nmachine: {machine}; date {time.strftime('%Y-%m-%d')}")
    print("| controller | client watches | cycles | without bridge [s] | with bridge + client [s] "
          "| ratio of medians | best-of ratio | median paired ratio | bridge CPU [s] "
          "| results equal | client saw every measurement |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['controller']} | {r['client']} | {r['cycles']} | "
              f"{', '.join(map(str, r['plain_wall_s']))} | "
              f"{', '.join(map(str, r['live_wall_s']))} | {r['ratio_median']:.3f} | "
              f"{r['ratio_best']:.3f} | {r['ratio_paired']:.3f} | "
              f"{', '.join(map(str, r['bridge_cpu_s']))} | {r['results_equal']} | "
              f"{r['every_measurement_seen']} |")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(machine=machine, results=results), indent=2))
    return 0 if all(r["results_equal"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
