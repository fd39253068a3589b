"""The command supervisor's added measurement-to-plant latency: per cycle, the time from the
primary controller's own command (/controller/<name>/command) to the supervisor's signed copy
(/engine/command), both heard by one listener process, in a nominal lockstep run.

    python bench/bench_supervisor.py --controller imitation --cycles 600

That difference is what the supervisor adds to the plant's wait for its command: one more DDS
hop, the decision and the HMAC (the command carries the controller's verdict: no wait for its
status).
Also reported: the supervisor's own decision time (`latency_ms` of /supervisor/status, from the
last input it needed to the publish), over the statuses it sends (on a change, once a second and
on the final cycle: a sample, not every cycle).
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np

from engine_common import topics
from engine_common.loopgraph import closed_loop_graph, controller
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph
from engine_interfaces.msg import ActuatorCommand, SupervisorStatus


def first_arrivals(mon: Collector, topic: str) -> dict[int, float]:
    out: dict[int, float] = {}
    for msg, t in zip(mon.messages[topic], mon.arrival[topic]):
        out.setdefault(msg.cycle, t)
    return out


def stats_ms(values) -> dict:
    v = np.sort(np.asarray(values, float))
    p99 = v[min(len(v) - 1, int(np.ceil(0.99 * len(v))) - 1)]     # nearest rank
    return {"n": int(len(v)), "p50": round(float(np.median(v)), 3), "p99": round(float(p99), 3),
            "max": round(float(v[-1]), 3), "mean": round(float(v.mean()), 3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="imitation")
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=600)
    ap.add_argument("--domain-id", type=int, default=91)
    a = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    spec = controller(a.controller)
    specs = closed_loop_graph(spec, a.profile, (1500.0, 44.0, 4.0, 85.0), cycles=a.cycles,
                              monitors=["bench"]).nodes
    listen = {spec.command_topic: ActuatorCommand, topics.COMMAND: ActuatorCommand,
              topics.SUPERVISOR_STATUS: SupervisorStatus}
    with Collector(a.domain_id, "bench", listen) as mon, ProcessGraph(specs, a.domain_id):
        status = mon.wait_done(120.0 + 0.5 * a.cycles)
    if status is None:
        print("error: the run did not finish")
        return 1
    own, fwd = first_arrivals(mon, spec.command_topic), first_arrivals(mon, topics.COMMAND)
    source = {m.cycle: m.source for m in mon.messages[topics.COMMAND]}
    cycles = [c for c in fwd if c in own and source[c] == spec.name]
    added = [1e3 * (fwd[c] - own[c]) for c in cycles]
    sampled = [m for m in mon.messages[topics.SUPERVISOR_STATUS] if m.active == spec.name]
    out = {"controller": a.controller, "profile": a.profile, "cycles": a.cycles,
           "forwarded_from_primary": len(cycles), "fallback_cycles": int(status.fallback_cycles),
           "added_latency_ms": stats_ms(added),
           "decision_ms": stats_ms([m.latency_ms for m in sampled])}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
