"""The live view's cost: the same lockstep closed loop with and without the Foxglove bridge (a
client subscribed to every channel, as the Foxglove app is), run alternately, side by side.
The client (`live_bridge_node.client`) runs in a process of its own, as the app does.

Per run: the wall time from the start of the run to the plant's final status, as the bench's
gate hears it and by the recorder's clock (its record of measurement 0 to that of the final
status), the bridge's and the client's CPU time; per pair, whether the recorded measurements are
equal (lockstep: they must be).

    python bench/bench_live.py [--controllers ecu,nmpc] [--cycles 600] [--repeats 3]
                               [--client all|layout|none] [--client-in process|thread]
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


def bag_wall_s(bag: Path) -> float:
    """The run's wall time by the recorder's clock: from its record of measurement 0 to that of
    the final run status. The recorder is a lockstep participant, so this is the loop's own
    time, whatever the bench's process is doing."""
    from engine_common import topics
    from engine_common.bag import BagReader
    times = {topics.MEASUREMENT: [], topics.RUN_STATUS: []}
    for m in BagReader(bag).raw_messages(list(times)):
        times[m.topic].append(m.log_time_ns)
    return (max(times[topics.RUN_STATUS]) - min(times[topics.MEASUREMENT])) / 1e9


class ClientProcess:
    """The stand-in for the Foxglove app in a process of its own, as the app is
    (`python -m live_bridge_node.client`)."""

    def __init__(self, port: int, until, only, timeout_s: float = 60.0):
        import select
        import subprocess
        argv = [sys.executable, "-m", "live_bridge_node.client", "--port", str(port),
                "--timeout", str(timeout_s)]
        for t in until:
            argv += ["--until", t]
        for t in sorted(only or ()):
            argv += ["--only", t]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        line = self.proc.stdout.readline() if ready else ""
        said = json.loads(line) if line.strip() else {}
        if "subscribed" not in said:
            self.proc.kill()
            self.proc.wait(10)
            raise RuntimeError(f"the client did not subscribe within {timeout_s} s: "
                               f"{said.get('error', line)!r}")
        self.cpu_at_start = said["cpu_s"]
        self.end: dict = {}

    def stop(self) -> None:
        # the bridge closes the connection once the run is done (after its linger)
        try:
            out, _ = self.proc.communicate(timeout=30)
        except Exception:   # noqa: BLE001 (a client still up: ask it to leave)
            self.proc.terminate()
            out, _ = self.proc.communicate(timeout=10)
        lines = [x for x in out.splitlines() if x.strip()]
        self.end = json.loads(lines[-1]) if lines else {}
        if self.end.get("error"):
            raise RuntimeError(f"the client failed: {self.end['error']}")


def one_run(controller: str, cycles: int, domain: int, bag: Path, live: bool,
            only: set | None = None, bridge: dict | None = None,
            client_in: str = "process") -> dict:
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
            if client_in == "process":
                client = ClientProcess(port, want, only)
            else:
                # the client's thread in this process, beside the gate (the bench before
                # 2026-12-25: the two share this interpreter's lock)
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
            own0 = time.process_time()   # this process: the gate, and a client's thread
            status = gate.wait_done(1800, linger_s=0.0)
            wall = time.monotonic() - t0
            own = time.process_time() - own0
            # the bridge's CPU time during the run (its start-up, imports included, is not)
            bridge_cpu = cpu_s(g.procs[LIVE].pid) - cpu0 if live and g.procs[LIVE].poll() is None \
                else None
        g.wait(20)
    frames, client_cpu = 0, None
    if client is not None:
        client.stop()
        if isinstance(client, ClientProcess):
            frames = client.end.get("frames", {}).get(topics.MEASUREMENT, 0)
            # from its subscription to its end: the run, not its start-up
            client_cpu = client.end["cpu_s"] - client.cpu_at_start
        else:
            frames = sum(1 for t, _, _ in client.frames if t == topics.MEASUREMENT)
    if status is None or not status.done:
        raise RuntimeError(f"{controller} run did not finish: {status}")
    return dict(live=live, wall_s=wall, bag_wall_s=bag_wall_s(bag), bridge_cpu_s=bridge_cpu,
                bench_cpu_s=own, client_cpu_s=client_cpu, measurements_seen=frames,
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
    ap.add_argument("--client-in", choices=("process", "thread"), default="process",
                    help="the client in a process of its own, as the Foxglove app is "
                         "(default), or on a thread of this process beside the gate (the bench "
                         "before 2026-12-25)")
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
                                bridge, args.client_in)
                    r["bag"] = bag
                    rows.append(r)
                    print(f"{c} repeat {i} {'live ' if live else 'plain'}: {r['wall_s']:.2f} s "
                          f"(recorder's clock {r['bag_wall_s']:.2f} s), {r['outcome']}, this "
                          f"process CPU {r['bench_cpu_s']:.2f} s"
                          + (f", bridge CPU {r['bridge_cpu_s']:.2f} s, client process CPU "
                             + (f"{r['client_cpu_s']:.2f} s" if r['client_cpu_s'] is not None
                                else "-") + ", measurements seen "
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
            paired_bag = statistics.median(b["bag_wall_s"] / a["bag_wall_s"]
                                           for a, b in zip(plain, live))
            results.append(dict(
                controller=c, cycles=args.cycles, repeats=args.repeats, client=args.client,
                client_in=args.client_in, bridge=bridge,
                plain_wall_s=[round(r["wall_s"], 2) for r in plain],
                live_wall_s=[round(r["wall_s"], 2) for r in live],
                ratio_median=round(ml / mp, 3), ratio_best=round(bl / bp, 3),
                ratio_paired=round(paired, 3), ratio_paired_recorder=round(paired_bag, 3),
                plain_recorder_wall_s=[round(r["bag_wall_s"], 2) for r in plain],
                live_recorder_wall_s=[round(r["bag_wall_s"], 2) for r in live],
                client_process_cpu_s=[round(r["client_cpu_s"], 3) for r in live
                                      if r["client_cpu_s"] is not None],
                bridge_cpu_s=[round(r["bridge_cpu_s"], 2) for r in live if r["bridge_cpu_s"]],
                # the bench process's CPU, live minus plain: a client on its thread's share
                bench_cpu_added_s=round(statistics.median(r["bench_cpu_s"] for r in live)
                                        - statistics.median(r["bench_cpu_s"] for r in plain), 2),
                every_measurement_seen=all(r["measurements_seen"] == args.cycles + 1 for r in live)
                if args.client != "none" else None,
                results_equal=equal))
    machine = f"{platform.node()} ({os.cpu_count()} CPUs, Python {platform.python_version()})"
    print(f"\nmachine: {machine}; date {time.strftime('%Y-%m-%d')}")
    print("| controller | client watches | client in | cycles | without bridge [s] "
          "| with bridge + client [s] | ratio of medians | best-of ratio | median paired ratio "
          "| median paired ratio, recorder's clock | bridge CPU [s] "
          "| results equal | client saw every measurement |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['controller']} | {r['client']} | {r['client_in']} | {r['cycles']} | "
              f"{', '.join(map(str, r['plain_wall_s']))} | "
              f"{', '.join(map(str, r['live_wall_s']))} | {r['ratio_median']:.3f} | "
              f"{r['ratio_best']:.3f} | {r['ratio_paired']:.3f} | "
              f"{r['ratio_paired_recorder']:.3f} | "
              f"{', '.join(map(str, r['bridge_cpu_s']))} | {r['results_equal']} | "
              f"{r['every_measurement_seen']} |")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(machine=machine, results=results), indent=2))
    return 0 if all(r["results_equal"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
