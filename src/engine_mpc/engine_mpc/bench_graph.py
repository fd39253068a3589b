"""`engine-mpc bench graph`: what one lockstep closed-loop graph costs, cycle by cycle.

One run of the closed-loop graph (engine_common.loopgraph: plant, reference, the controller with
its estimator, the ECU as fallback, the supervisor, the recorder), as `engine-mpc run --jobs 1`
starts it, recorded into a scratch bag, and from the bag and /proc:

- start-up: from the launch to cycle 0's measurement;
- the wall time per cycle: the measurements' publish times, median and p99 over cycles 100..N;
- each process's CPU per cycle over the same cycles (utime + stime from /proc/<pid>/stat, by
  node name, sampled every 50 ms);
- messages and bytes per cycle per topic (the bag's);
- the latency chain of a cycle, median over cycles 100..N, from the publish times of measurement
  k, the estimator's state k (where there is one), the controller's command k + 1, the
  supervisor's /engine/command k + 1 and measurement k + 1.

    engine-mpc bench graph [--controller ecu] [--profile paper_1500] [--cycles 600] [--json]

It imports only what every version of the graph has (loopgraph, launch, BagReader), so that the
file can be run with an older checkout's Python to measure old against new side by side:
`OTHER/.venv/bin/python src/engine_mpc/engine_mpc/bench_graph.py ...` (BENCHMARKS.md, "Graph").
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from engine_common.procgraph import default_domain, node_processes

WARMUP = 100


def _children() -> dict[int, str]:
    """pid -> node name of this process's nodes (`__node:=NAME`), forked ones included."""
    out = {}
    for pid, args in node_processes(os.getpid()).items():
        for a in args:
            if a.startswith("__node:="):
                out[pid] = a.split("=", 1)[1]
    return out


def _cpu_s(pid: int) -> float | None:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


class CpuSampler:
    """Samples every child node's CPU seconds with the wall time (time.time_ns), every period."""

    def __init__(self, period_s: float = 0.05):
        self.period_s = period_s
        self.samples: list[tuple[int, dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        names: dict[int, str] = {}
        while not self._stop.is_set():
            if len(names) < 3 or len(self.samples) % 20 == 0:
                names.update(_children())
            now = time.time_ns()
            cpu = {}
            for pid, name in names.items():
                v = _cpu_s(pid)
                if v is not None:
                    cpu[name] = v
            self.samples.append((now, cpu))
            self._stop.wait(self.period_s)

    def __enter__(self) -> "CpuSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def at(self, t_ns: int) -> dict[str, float]:
        """Each node's CPU seconds at wall time `t_ns`, interpolated between the samples on
        either side (a fast graph's window of cycles can lie between two samples)."""
        after = next((i for i, s in enumerate(self.samples) if s[0] >= t_ns), None)
        if after is None or after == 0:
            return {}
        (ta, a), (tb, b) = self.samples[after - 1], self.samples[after]
        w = (t_ns - ta) / max(tb - ta, 1)
        return {n: a[n] + w * (b[n] - a[n]) for n in b if n in a}

    def between(self, t0_ns: int, t1_ns: int) -> dict[str, float]:
        """CPU seconds each node spent between two wall times."""
        a, b = self.at(t0_ns), self.at(t1_ns)
        return {n: b[n] - a[n] for n in b if n in a}


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(round(q / 100 * len(s) + 0.5)) - 1))] if s else float("nan")


def analyse(bag: Path, t_launch_ns: int, sampler: CpuSampler, controller: str) -> dict:
    # these load when it runs, so that this file runs against an older tree too
    from engine_common import topics
    from engine_common.bag import BagReader
    r = BagReader(bag)
    pub: dict[str, dict[int, int]] = {}
    size: dict[str, int] = {}
    count: dict[str, int] = {}
    dec = {}
    for raw in r.raw_messages():
        count[raw.topic] = count.get(raw.topic, 0) + 1
        size[raw.topic] = size.get(raw.topic, 0) + len(raw.data)
        if raw.topic not in dec:
            dec[raw.topic] = r._decoder(raw.topic)
        try:
            c = int(getattr(dec[raw.topic](raw.data), "cycle"))
        except (AttributeError, TypeError, ValueError):
            continue
        pub.setdefault(raw.topic, {}).setdefault(c, raw.publish_time_ns)   # the first of a cycle
    meas = pub.get(topics.MEASUREMENT, {})
    n = max(meas) if meas else 0
    cycles = [k for k in range(WARMUP, n + 1) if k in meas and k - 1 in meas]
    dt = [1e3 * (meas[k] - meas[k - 1]) / 1e9 for k in cycles]
    res = {"cycles": n, "startup_s": (meas[0] - t_launch_ns) / 1e9 if 0 in meas else None,
           "cycle_ms_median": statistics.median(dt) if dt else None,
           "cycle_ms_p99": pct(dt, 99) if dt else None,
           "run_s": (meas[n] - t_launch_ns) / 1e9 if n in meas else None}
    if cycles:
        t0, t1 = meas[cycles[0] - 1], meas[cycles[-1]]
        span = len(cycles)
        res["cpu_ms_per_cycle"] = {k: 1e3 * v / span for k, v in
                                   sorted(sampler.between(t0, t1).items())}
        res["cpu_ms_per_cycle_total"] = sum(res["cpu_ms_per_cycle"].values())
    res["per_cycle"] = {t: {"messages": count[t] / max(n, 1), "bytes": size[t] / max(n, 1)}
                        for t in sorted(count)}
    res["messages_per_cycle"] = sum(v["messages"] for v in res["per_cycle"].values())
    chain = [("measurement k", topics.MEASUREMENT, 0)]
    # a controller's state stream, which its command waits for (/<name>/state: the NMPC's
    # estimator), by the topics' naming convention (older trees have no helper for it)
    for t in sorted(pub):
        if t.endswith("/state") and t.count("/") == 2:
            chain.append((f"{t} k", t, 0))
    ctl = topics.controller_command(controller)
    if ctl in pub:
        chain.append((f"{controller} command k+1", ctl, 1))
    chain += [("/engine/command k+1", topics.COMMAND, 1), ("measurement k+1", topics.MEASUREMENT, 1)]
    hops = {}
    for (a, ta, oa), (b, tb, ob) in zip(chain, chain[1:]):
        d = [1e3 * (pub[tb][k + ob] - pub[ta][k + oa]) / 1e9 for k in cycles
             if k + oa in pub.get(ta, {}) and k + ob in pub.get(tb, {})]
        hops[f"{a} -> {b}"] = statistics.median(d) if d else None
    res["latency_ms"] = hops
    return res


def run(controller: str, profile: str, cycles: int, domain: int, workdir: Path) -> dict:
    # these load when it runs, so that this file runs against an older tree too
    from engine_common import loopgraph
    from ros_tools import launch
    from engine_mpc.runner import start_point
    spec = loopgraph.controller(controller)
    speed, fq, soi, vgt = start_point(profile, cycles)
    bag = workdir / f"{profile}_{controller}"
    graph = loopgraph.closed_loop_graph(spec, profile, (speed, fq, soi, vgt), cycles=cycles,
                                        bag=str(bag))
    desc = launch.from_specs(graph.nodes, f"loopgraph:{controller}")
    t_launch = time.time_ns()
    with open(workdir / "launch.log", "w") as log, CpuSampler() as sampler:
        rc = launch.run(desc, domain, grace_s=10.0, out=log)
    res = analyse(bag, t_launch, sampler, controller)
    res.update(controller=controller, profile=profile, rc=rc)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="engine-mpc bench graph", description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="ecu")
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=600, help="cycles of the profile (0: all)")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = a.domain_id if a.domain_id is not None else default_domain()
    with tempfile.TemporaryDirectory() as tmp:
        res = run(a.controller, a.profile, a.cycles, domain, Path(tmp))
    if a.json:
        print(json.dumps(res, indent=1))
        return 0 if res["rc"] == 0 else 1
    f = lambda v, d=2: "–" if v is None else f"{v:.{d}f}"   # noqa: E731
    print(f"{res['controller']} on {res['profile']}: {res['cycles']} cycles, launch exit {res['rc']}")
    print(f"  start-up {f(res['startup_s'])} s, whole run {f(res['run_s'])} s")
    print(f"  per cycle (cycles {WARMUP}..): median {f(res['cycle_ms_median'])} ms, "
          f"p99 {f(res['cycle_ms_p99'])} ms")
    print(f"  CPU per cycle [ms]: total {f(res.get('cpu_ms_per_cycle_total'))}")
    for k, v in res.get("cpu_ms_per_cycle", {}).items():
        print(f"    {k:22s} {v:6.2f}")
    print(f"  messages per cycle: {res['messages_per_cycle']:.1f}")
    for t, v in res["per_cycle"].items():
        print(f"    {t:28s} {v['messages']:5.2f} msgs {v['bytes']:8.0f} B")
    print("  latency chain, median [ms]:")
    for k, v in res["latency_ms"].items():
        print(f"    {k:50s} {f(v, 3)}")
    return 0 if res["rc"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
