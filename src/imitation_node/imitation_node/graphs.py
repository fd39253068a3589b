"""Closed-loop lockstep graphs (one process per node) of the imitation controller and of the
NMPC it clones, and the run metrics from what a monitor heard (engine_common.metrics)."""
from __future__ import annotations

import numpy as np

from engine_common import topics
from engine_common.metrics import load_error_pct
from engine_common.procgraph import NodeSpec

from .collect import PREVIEW, START


def _plant(expected: list[str], source: str, speed0: float) -> NodeSpec:
    return NodeSpec("engine_sim_node", "engine_sim_node", dict(
        expected_nodes=expected, command_source=source, initial_fq_mg=START[0],
        initial_soi_cad_atdc=START[1], initial_vgt_pct=START[2], initial_speed_rpm=speed0))


def imitation_graph(profile: str, cycles: int, speed0: float, monitor: str,
                    policy: str | None = None) -> list[NodeSpec]:
    params = {"policy": policy} if policy else {}
    return [_plant(["reference_node", "imitation_node", monitor], "imitation", speed0),
            NodeSpec("reference_node", "reference_node", dict(profile=profile, cycles=cycles)),
            NodeSpec("imitation_node", "imitation_node", params)]


def nmpc_graph(profile: str, cycles: int, speed0: float, monitor: str) -> list[NodeSpec]:
    return [_plant(["reference_node", "state_estimator_node", "nmpc_node", monitor], "nmpc",
                   speed0),
            NodeSpec("reference_node", "reference_node",
                     dict(profile=profile, cycles=cycles, preview=PREVIEW)),
            NodeSpec("state_estimator_node", "state_estimator_node"),
            NodeSpec("nmpc_node", "nmpc_node")]


def run_metrics(meas: dict, refs: dict, status: dict, n: int) -> dict:
    """Cycles 1..n (cycle 0 is the initial steady state), as the paper's table counts them."""
    ks = range(1, n + 1)
    torque = [meas[k].torque_nm for k in ks]
    t_ref = [refs[k].torque_ref_nm for k in ks]
    nox = np.array([meas[k].nox_ppm for k in ks])
    fq = np.array([meas[k].fq_mg for k in ks])
    ms = np.array([status[k].solve_time_ms for k in ks if k in status])
    return {"cycles": n, "avg_nox_ppm": float(nox.mean()), "cum_nox_ppm": float(nox.sum()),
            "load_error_pct": load_error_pct(torque, t_ref), "avg_fq_mg": float(fq.mean()),
            "cum_fq_g": float(fq.sum() / 1000.0),
            "exec_mean_ms": float(ms.mean()) if len(ms) else float("nan"),
            "exec_max_ms": float(ms.max()) if len(ms) else float("nan")}


def run_graph(kind: str, profile: str, cycles: int | None, domain: int,
              timeout_s: float = 1200.0, policy: str | None = None):
    """Run one closed loop; returns (metrics, messages by topic and cycle, run status)."""
    from engine_common.monitor import Collector
    from engine_common.procgraph import ProcessGraph
    from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                       TorqueReference)
    from engine_sim_node.reference import load
    prof = load(profile, cycles=cycles)
    status_topic = topics.IMITATION_STATUS if kind == "imitation" else topics.NMPC_STATUS
    mon_name = f"{kind}_monitor"
    specs = (imitation_graph(profile, prof.cycles, float(prof.speed_rpm[0]), mon_name, policy)
             if kind == "imitation" else
             nmpc_graph(profile, prof.cycles, float(prof.speed_rpm[0]), mon_name))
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
