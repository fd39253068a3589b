"""Nodes run with use_sim_time (docs/design.md); their handshake and exit timers must not wait on /clock,
which is silent before the run starts and after it ends. Every executor a node may spin on
(engine_common.graph.EXECUTORS) runs the wall-clock timers and re-arms an Alarm as asked: the
supervisor's confirmation and the plant's real-time schedule are Alarms."""
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from engine_common import dds, graph
from engine_common.graph import Alarm, GraphNode, steady_timer

# timers fire within wall-clock windows
pytestmark = pytest.mark.wallclock


@pytest.fixture(params=sorted(graph.EXECUTORS))
def spun(request, domain_id):
    """(node, spin(seconds)) on a context of its own, spun by one of the node executors."""
    ctx = Context()
    dds.init(context=ctx, domain_id=domain_id)   # the project's Fast DDS profile
    node = GraphNode("timer_probe", context=ctx,
                     parameter_overrides=[Parameter("use_sim_time", value=True)])
    ex = graph.EXECUTORS[request.param](context=ctx)
    ex.add_node(node)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.005)
    try:
        yield node, spin
    finally:
        ex.remove_node(node)
        node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def test_steady_timer_fires_with_sim_time_and_no_clock(spun):
    node, spin = spun
    hits = []
    steady_timer(node, 0.02, lambda: hits.append(1))
    sim = node.create_timer(0.02, lambda: hits.append("sim"))
    spin(0.4)
    assert 1 in hits
    assert "sim" not in hits          # a ROS-time timer would wait for /clock forever
    sim.cancel()


def test_an_alarm_fires_once_at_its_time_and_moves_when_rearmed(spun):
    node, spin = spun
    fired = []
    alarm = Alarm(node, lambda: fired.append(time.monotonic()))

    t0 = time.monotonic()
    alarm.at(t0 + 0.05)
    spin(0.25)
    assert len(fired) == 1 and 0.05 <= fired[0] - t0 < 0.2
    assert alarm.when is None

    # moved earlier before it fired: fires at the new time, once
    fired.clear()
    t0 = time.monotonic()
    alarm.at(t0 + 1.0)
    spin(0.02)
    alarm.at(time.monotonic() + 0.05)
    spin(0.3)
    assert len(fired) == 1 and fired[0] - t0 < 0.3

    # moved later: nothing at the first time
    fired.clear()
    t0 = time.monotonic()
    alarm.at(t0 + 0.03)
    spin(0.01)
    alarm.at(time.monotonic() + 0.3)
    spin(0.15)
    assert fired == []
    spin(0.4)
    assert len(fired) == 1 and fired[0] - t0 >= 0.3

    # cancelled: never
    fired.clear()
    alarm.at(time.monotonic() + 0.05)
    alarm.cancel()
    spin(0.2)
    assert fired == [] and alarm.when is None


def test_the_executor_is_chosen_by_name_and_a_wrong_name_is_refused(monkeypatch):
    monkeypatch.delenv(graph.EXECUTOR_ENV, raising=False)
    assert graph.default_executor() is graph.EXECUTORS["events"]
    monkeypatch.setenv(graph.EXECUTOR_ENV, "single")
    assert graph.default_executor() is graph.EXECUTORS["single"]
    monkeypatch.setenv(graph.EXECUTOR_ENV, "multi")
    with pytest.raises(ValueError, match="ENGINE_MPC_EXECUTOR='multi'.*events, single"):
        graph.default_executor()
