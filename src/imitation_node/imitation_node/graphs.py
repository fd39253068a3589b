"""Closed-loop lockstep graphs (engine_common.loopgraph; one process per node) of the imitation
controller and of the NMPC it clones, and the run metrics from what a monitor heard
(engine_common.metrics)."""
from __future__ import annotations

from engine_common import metrics, topics
from engine_common.loopgraph import closed_loop_graph
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   TorqueReference)
from engine_sim_node.reference import load

from .segments import START


def run_metrics(meas: dict, refs: dict, status: dict, n: int) -> dict:
    """Cycles 1..n (cycle 0 is the initial steady state), as the paper's table counts them."""
    return metrics.run_summary(meas, refs, status, n)


def run_graph(kind: str, profile: str, cycles: int | None, domain: int,
              timeout_s: float = 1200.0, policy: str | None = None):
    """Run one closed loop; returns (metrics, messages by topic and cycle, run status)."""
    prof = load(profile, cycles=cycles)
    mon_name = f"{kind}_monitor"
    graph = closed_loop_graph(kind, profile, (float(prof.speed_rpm[0]), *START),
                              cycles=prof.cycles, monitors=[mon_name],
                              options={"policy": policy or ""} if kind == "imitation" else {})
    specs, status_topic = graph.nodes, graph.controller.status_topic
    listen = {topics.MEASUREMENT: EngineMeasurement, topics.REFERENCE: TorqueReference,
              topics.COMMAND: ActuatorCommand, status_topic: ControllerStatus}
    with Collector(domain, mon_name, listen) as mon, ProcessGraph(specs, domain) as g:
        def check():
            dead = g.died()
            if dead:
                raise RuntimeError(f"{kind} graph: node(s) died: {dead}: "
                                   + " | ".join(g.output[dead[0]][-5:]))
        run = mon.wait_done(timeout_s, poll=check)
        if run is None:
            raise RuntimeError(f"{kind} graph did not finish in {timeout_s:.0f} s")
    by = {t: mon.by_cycle(t) for t in listen}
    n = run.cycles - 1
    m = run_metrics(by[topics.MEASUREMENT], by[topics.REFERENCE], by[status_topic], n)
    m.update(misses=int(run.misses), rejected=int(run.rejected))
    return m, by, run
