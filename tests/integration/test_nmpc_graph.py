"""The LSTM estimator and the NMPC in multi-process graphs with the plant."""
import math
import time

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from engine_common import msgs, qos, topics
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.loopgraph import closed_loop_graph
from engine_common.metrics import load_error_pct, nrmse_pct
from engine_common.monitor import Collector
from engine_common.procgraph import NodeSpec, ProcessGraph
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   LstmState, TorqueReference)
from engine_lstm.artifact import DEFAULT_ARTIFACT
from nmpc_node.names import STATE

NMPC_STATUS = topics.controller_status("nmpc")

pytestmark = pytest.mark.skipif(not (DEFAULT_ARTIFACT / "model.json").exists(),
                                reason="no committed LSTM artifact")
START = (40.0, 4.0, 85.0)


def alive(graph):
    """A poll for Collector.wait_done: fail at once, naming the node, when one dies."""
    def check():
        dead = graph.died()
        if dead:
            raise AssertionError(f"{dead} died: " + " | ".join(graph.output[dead[0]][-5:]))
    return check


def plant(expected, **extra):
    return NodeSpec("engine_sim_node", "engine_sim_node", dict(
        expected_nodes=expected, initial_fq_mg=START[0], initial_soi_cad_atdc=START[1],
        initial_vgt_pct=START[2], initial_speed_rpm=1500.0, **extra))


def test_estimator_predictions_track_the_plant(domain_id):
    cycles = 600
    specs = [plant(["reference_node", "fixed_command_node", "state_estimator_node", "mon"]),
             NodeSpec("reference_node", "reference_node", dict(profile="paper_1500", cycles=cycles)),
             NodeSpec("fixed_command_node", "fixed_command_node", dict(aprbs_seed=7)),
             NodeSpec("state_estimator_node", "state_estimator_node")]
    listen = {topics.MEASUREMENT: EngineMeasurement, STATE: LstmState}
    with Collector(domain_id, "mon", listen) as mon, ProcessGraph(specs, domain_id) as g:
        status = mon.wait_done(180.0, alive(g))
        assert status is not None, g.output["engine_sim_node"][-5:]
    meas, states = mon.by_cycle(topics.MEASUREMENT), mon.by_cycle(STATE)
    assert sorted(states) == sorted(meas) == list(range(cycles + 1))   # one state per measurement
    assert states[0].initialized and not any(states[k].initialized for k in range(1, cycles + 1))
    assert all(len(s.x) == 104 and not s.refused for s in states.values())
    y = np.array([(meas[k].torque_nm, meas[k].p_man_pa, meas[k].nox_ppm) for k in range(cycles + 1)])
    yh = np.array([(states[k].torque_pred_nm, states[k].p_man_pred_pa, states[k].nox_pred_ppm)
                   for k in range(cycles + 1)])
    err = nrmse_pct(y, yh)
    # the paper's co-simulation bars: T_out 2.35 %, P_man 2.21 %, NOx 4.04 %
    assert err[0] <= 2.35 and err[1] <= 2.21 and err[2] <= 4.04, err


def test_nmpc_closed_loop_on_paper_1500(domain_id):
    specs = closed_loop_graph("nmpc", "paper_1500", (1500.0, *START), monitors=["mon"]).nodes
    listen = {topics.MEASUREMENT: EngineMeasurement, topics.REFERENCE: TorqueReference,
              topics.COMMAND: ActuatorCommand, NMPC_STATUS: ControllerStatus}
    with Collector(domain_id, "mon", listen) as mon, ProcessGraph(specs, domain_id) as g:
        status = mon.wait_done(300.0, alive(g))
        assert status is not None, g.output["nmpc_node"][-10:]
    assert status.misses == 0 and status.rejected == 0
    meas, refs, cmds = (mon.by_cycle(t) for t in (topics.MEASUREMENT, topics.REFERENCE,
                                                 topics.COMMAND))
    n = status.cycles - 1
    assert n == 1476
    for c in cmds.values():
        assert FQ_MG.contains(c.fq_mg) and SOI_CAD_ATDC.contains(c.soi_cad_atdc) \
            and VGT_PCT.contains(c.vgt_pct)
    torque = [meas[k].torque_nm for k in range(1, n + 1)]
    t_ref = [refs[k].torque_ref_nm for k in range(1, n + 1)]
    nox = np.array([meas[k].nox_ppm for k in range(1, n + 1)])
    assert load_error_pct(torque, t_ref) <= 2.5
    assert np.mean(nox > 525.0) <= 0.02
    assert not any(m.clamped for m in meas.values())


CMD = topics.controller_command("nmpc")    # the NMPC's own command (the supervisor forwards it)


class FakeUpstream:
    """Plays plant, estimator and reference to one NMPC node, to inject bad states."""

    def __init__(self, mon: Collector):
        n = mon.node
        self.state = n.create_publisher(LstmState, STATE, qos.LOCKSTEP)
        self.ref = n.create_publisher(TorqueReference, topics.REFERENCE, qos.LOCKSTEP)
        self.meas = n.create_publisher(EngineMeasurement, topics.MEASUREMENT, qos.LOCKSTEP)
        self.mon = mon

    def matched(self) -> bool:
        """Every one of our writers matched to the NMPC's reader, and our readers of its command
        and status to its writers: a volatile sample sent before a match is lost (seeing the
        node's endpoints in the graph is not enough)."""
        theirs = [s for s in self.mon.node.subscriptions if s.topic_name in (CMD, NMPC_STATUS)]
        return len(theirs) == 2 and all(s.get_publisher_count() > 0 for s in theirs) and \
            all(p.get_subscription_count() > 0 for p in (self.state, self.ref, self.meas))

    def send(self, k: int, x, refused=False):
        s = LstmState(cycle=k, x=list(map(float, x)), refused=refused,
                      reason="NaN in measurement" if refused else "")
        out = dict(torque_nm=250.0, p_man_pa=1.8e5, nox_ppm=300.0, p_exh_pa=0, t_man_k=0,
                   t_exh_k=0, turbo_speed_rpm=0, air_lambda=0, p_max_pa=0, bsfc_g_per_kwh=0)
        self.meas.publish(msgs.measurement(k, 0.08 * k, 1500.0, out, START))
        self.state.publish(s)
        self.ref.publish(msgs.reference(k + 1, 250.0, 1500.0, False, "t"))

    def command(self, k1: int, timeout=30.0) -> ActuatorCommand:
        got = lambda: [c for c in self.mon.messages[CMD] if c.cycle == k1]  # noqa
        assert self.mon.spin_until(lambda: bool(got()), timeout), f"no command for {k1}"
        return got()[0]

    def status(self, k1: int, timeout=30.0) -> ControllerStatus:
        got = lambda: [s for s in self.mon.messages[NMPC_STATUS] if s.cycle == k1]  # noqa
        assert self.mon.spin_until(lambda: bool(got()), timeout), f"no status for {k1}"
        return got()[0]


def set_param(mon: Collector, name: str, value: float, timeout=20.0):
    cli = mon.node.create_client(SetParameters, "/nmpc_node/set_parameters")
    assert mon.spin_until(lambda: cli.service_is_ready(), timeout)
    pv = (ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
          if isinstance(value, int) else
          ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    req = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
    fut = cli.call_async(req)
    assert mon.spin_until(lambda: fut.done(), timeout)
    return fut.result().results[0]


def test_nmpc_faults_keep_the_node_up_and_say_why(domain_id):
    from engine_lstm import NumpyLstm, load_artifact
    x0, _ = NumpyLstm(load_artifact(DEFAULT_ARTIFACT)).steady_state(np.array(START))
    listen = {NMPC_STATUS: ControllerStatus, CMD: ActuatorCommand}
    with Collector(domain_id, "mon", listen, needs=[]) as mon, ProcessGraph(
            [NodeSpec("nmpc_node", "nmpc_node", dict(fail_cycles=["3"]))], domain_id) as g:
        up = FakeUpstream(mon)
        assert mon.spin_until(lambda: up.matched(), 30.0)
        up.send(0, x0)
        s = up.status(1)
        assert s.status == ControllerStatus.OK and not s.held and s.iterations >= 1
        good = up.command(1)
        bad = x0.copy()
        bad[5] = math.nan
        up.send(1, bad)                                   # NaN state
        s = up.status(2)
        assert s.held and "refused" in s.reason
        up.send(2, x0)                                    # injected solver failure
        s = up.status(3)
        assert s.held and "injected solver failure" in s.reason
        c3 = up.command(3)
        assert (c3.fq_mg, c3.soi_cad_atdc, c3.vgt_pct) == (good.fq_mg, good.soi_cad_atdc,
                                                           good.vgt_pct)
        up.send(3, x0, refused=True)                       # refused by the estimator
        assert "refused" in up.status(4).reason
        r = set_param(mon, "w_nox", -1.0)                 # bad weight: refused with the reason
        assert not r.successful and "w_nox must be >= 0" in r.reason
        r = set_param(mon, "control_horizon", 9)          # in its range, but beyond the horizon
        assert not r.successful and "control_horizon must lie in 1..horizon" in r.reason
        r = set_param(mon, "budget_ms", 1e-6)             # a budget no solve can meet
        assert r.successful
        up.send(4, x0)
        s = up.status(5)
        assert s.held and "budget blown" in s.reason
        r = set_param(mon, "w_nox", 0.3)                  # a good weight takes effect live
        assert r.successful
        assert g.poll()["nmpc_node"] is None              # still up


def _real_time_run(domain_id, prof):
    # real time (66.7 ms per cycle), supervised, with the budget of BENCHMARKS.md's real-time
    # rows (30 ms): the test holds the real-time machinery (timer, hold, budget, miss count) to
    # account; the solver's own times are BENCHMARKS.md's (engine-mpc bench nmpc)
    specs = closed_loop_graph("nmpc", str(prof), (1800.0, *START), monitors=["mon"],
                              plant=dict(mode="realtime", real_time_factor=1.0),
                              node_params={"nmpc_node": dict(budget_ms=30.0)}).nodes
    listen = {topics.MEASUREMENT: EngineMeasurement, NMPC_STATUS: ControllerStatus}
    with Collector(domain_id, "mon", listen) as mon, ProcessGraph(specs, domain_id) as g:
        status = mon.wait_done(120.0, alive(g))
        assert status is not None, g.output["engine_sim_node"][-5:]
    assert status.mode == "realtime" and status.cycles == 251
    missed = [m.cycle for m in mon.messages[topics.MEASUREMENT] if "deadline" in m.reason]
    held = [s.reason for s in mon.messages[NMPC_STATUS] if s.held]
    return status.misses, missed, held


@pytest.mark.wallclock
def test_nmpc_in_real_time_mode_at_1800_rpm_misses_no_deadline(domain_id, new_domain, tmp_path):
    # 250 cycles of 66.7 ms, torque steps as in the paper's profiles
    prof = tmp_path / "steps_1800.csv"
    rows = ["cycle,torque_ref_nm,speed_rpm"]
    rows += [f"{k},{200.0 if (k // 50) % 2 == 0 else 280.0},1800" for k in range(251)]
    prof.write_text("\n".join(rows) + "\n")
    # wall-clock behaviour on a shared 2-core machine: a second run is allowed when another
    # process stole the CPU for a whole cycle; two runs with misses fail
    for attempt in (0, 1):
        misses, missed, held = _real_time_run(domain_id if attempt == 0 else new_domain(),
                                              prof)
        if misses == 0 and not held:
            return
    assert misses == 0, f"{misses} deadline misses at cycles {missed}"
    assert not held, held[0]
