"""The imitation controller in a multi-process lockstep graph with the plant."""
import numpy as np
import pytest

from engine_common import topics
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.metrics import load_error_pct
from imitation_node.graphs import run_graph
from imitation_node.policy import DEFAULT_POLICY, load_policy

IMITATION_STATUS = topics.controller_status("imitation")

CYCLES = 200


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """The committed policy; without one, a random policy (the graph must run all the same)."""
    if (DEFAULT_POLICY / "policy.json").exists():
        return DEFAULT_POLICY, True
    return random_policy(tmp_path_factory.mktemp("policy") / "p"), False


def random_policy(folder):
    import torch

    from imitation_node.policy import PolicyArchitecture, PolicyArtifact
    from imitation_node.torch_policy import TorchPolicy
    torch.manual_seed(0)
    net = TorchPolicy(PolicyArchitecture()).double()
    art = PolicyArtifact(PolicyArchitecture(), np.array([230.0, 0.0, 350.0, 1.8e5, 1500.0]),
                         np.array([60.0, 25.0, 120.0, 3e4, 170.0]), np.array([45.0, 4.0, 85.0]),
                         np.array([10.0, 3.0, 8.0]), net.export())
    return art.save(folder)


def test_imitation_graph_runs_with_commands_in_bounds(domain_id, policy):
    folder, trained = policy
    m, by, run = run_graph("imitation", "paper_1500", CYCLES, domain_id, timeout_s=300.0,
                           policy=str(folder))
    assert run.misses == 0 and run.rejected == 0 and run.cycles == CYCLES + 1
    cmds, status = by[topics.COMMAND], by[IMITATION_STATUS]
    assert sorted(cmds) == list(range(1, CYCLES + 1)) == sorted(status)
    for c in cmds.values():
        assert c.source == "imitation"
        assert FQ_MG.contains(c.fq_mg) and SOI_CAD_ATDC.contains(c.soi_cad_atdc) \
            and VGT_PCT.contains(c.vgt_pct)
    ident = load_policy(folder).identity
    assert all(s.calibration == ident and s.controller == "imitation" for s in status.values())
    assert all(0.0 < s.solve_time_ms < 50.0 for s in status.values())
    assert all(s.clipped == ("clipped" in s.reason) for s in status.values())
    meas = by[topics.MEASUREMENT]
    assert not any(meas[k].held or meas[k].rejected for k in range(1, CYCLES + 1))
    if trained:   # the trained clone tracks the load (the NMPC's own bar is 2.5 % on the full run)
        refs = by[topics.REFERENCE]
        err = load_error_pct([meas[k].torque_nm for k in range(1, CYCLES + 1)],
                             [refs[k].torque_ref_nm for k in range(1, CYCLES + 1)])
        assert err <= 6.0, err
        assert np.isfinite(m["avg_nox_ppm"])


def test_node_holds_on_a_nan_measurement_answers_duplicates_and_stays_up(domain_id, tmp_path):
    """Played measurement/reference pairs: normal, NaN (held, WARN), normal again, a duplicate."""
    from engine_common import msgs, qos
    from engine_common.monitor import Collector
    from engine_common.procgraph import NodeSpec, ProcessGraph
    from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                       TorqueReference)
    folder = random_policy(tmp_path / "p")
    CMD = topics.controller_command("imitation")     # its own topic (the supervisor forwards it)
    listen = {IMITATION_STATUS: ControllerStatus, CMD: ActuatorCommand}
    node = NodeSpec("imitation_node", "imitation_node", dict(policy=str(folder)))
    with Collector(domain_id, "mon", listen, needs=[]) as mon, ProcessGraph([node], domain_id) as g:
        n = mon.node
        pub_m = n.create_publisher(EngineMeasurement, topics.MEASUREMENT, qos.LOCKSTEP)
        pub_r = n.create_publisher(TorqueReference, topics.REFERENCE, qos.LOCKSTEP)
        # matched both ways (a volatile sample sent before a match is lost)
        theirs = [s for s in n.subscriptions if s.topic_name in (CMD, IMITATION_STATUS)]
        assert mon.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (pub_m, pub_r))
                              and len(theirs) == 2
                              and all(s.get_publisher_count() > 0 for s in theirs), 30.0)

        def send(k, torque=250.0):
            out = dict(torque_nm=torque, p_man_pa=1.8e5, nox_ppm=300.0, p_exh_pa=0, t_man_k=0,
                       t_exh_k=0, turbo_speed_rpm=0, air_lambda=0, p_max_pa=0, bsfc_g_per_kwh=0)
            pub_m.publish(msgs.measurement(k, 0.08 * k, 1500.0, out, (40.0, 4.0, 85.0)))
            pub_r.publish(msgs.reference(k + 1, 260.0, 1500.0, False, "t"))

        def status(k1):
            got = lambda: [s for s in mon.messages[IMITATION_STATUS]  # noqa: E731
                           if s.cycle == k1]
            cmd = lambda: [c for c in mon.messages[CMD] if c.cycle == k1]  # noqa: E731
            # the two topics arrive in either order: wait for both
            assert mon.spin_until(lambda: bool(got()) and bool(cmd()), 20.0), f"nothing for {k1}"
            return got()[-1]

        def command(k1):
            return [c for c in mon.messages[CMD] if c.cycle == k1][-1]
        for k in range(3):
            send(k)
            assert not status(k + 1).held
        send(3, torque=float("nan"))
        s = status(4)
        assert s.held and s.status == ControllerStatus.WARN and "non-finite" in s.reason
        c3, c4 = command(3), command(4)
        assert (c4.fq_mg, c4.soi_cad_atdc, c4.vgt_pct) == (c3.fq_mg, c3.soi_cad_atdc, c3.vgt_pct)
        send(4)
        assert not status(5).held
        before = len(mon.messages[CMD])
        send(4)                                   # a duplicate: answered from the cache
        assert mon.spin_until(lambda: len(mon.messages[CMD]) > before, 20.0)
        assert mon.messages[CMD][-1].fq_mg == command(5).fq_mg
        assert g.poll()["imitation_node"] is None   # still up
