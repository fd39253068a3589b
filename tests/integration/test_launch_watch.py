"""The launcher's run-status watch lives as long as its process and serves every launch of it
(a sweep runs one after another in one domain): each launch hears its own run's status, never
the one before, and what it lends to a caller (`follow`) ends with that launch."""
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from engine_common import dds, qos, topics
from engine_common.graph import close_participant
from engine_interfaces.msg import RunStatus, SupervisorStatus
from ros_tools import launch


class Peer:
    """A node in its own context, as a plant and a supervisor of one launch would be."""

    def __init__(self, domain):
        self.ctx = Context()
        dds.init(args=[], context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("peer", context=self.ctx, start_parameter_services=False)
        self.status = self.node.create_publisher(RunStatus, topics.RUN_STATUS, qos.LATCHED)
        self.sup = self.node.create_publisher(SupervisorStatus, topics.SUPERVISOR_STATUS,
                                              qos.LOCKSTEP)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def close(self):
        close_participant("the test's peer", self.node, self.ctx, self.ex)


def until(watch, pred, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        watch.poll(0.05)
        if pred():
            return True
    return False


def matched(pub, timeout=15.0):
    deadline = time.monotonic() + timeout
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    return pub.get_subscription_count() > 0


def test_each_launch_hears_its_own_run_status_and_follows_only_while_it_runs(domain_id):
    watch = launch.RunStatusWatch.for_domain(domain_id)
    assert launch.RunStatusWatch.for_domain(domain_id) is watch     # one per process and domain
    try:
        heard = []
        watch.begin()
        watch.follow(topics.SUPERVISOR_STATUS, SupervisorStatus, lambda m: heard.append(m.cycle))
        first = Peer(domain_id)
        try:
            assert matched(first.sup)
            first.sup.publish(SupervisorStatus(cycle=3))
            first.status.publish(RunStatus(cycle=59, done=True, outcome="done"))
            assert until(watch, lambda: watch.status is not None and heard == [3])
            assert watch.status.cycle == 59
            watch.unfollow()                      # the launch ended
            first.sup.publish(SupervisorStatus(cycle=4))
            first.status.publish(RunStatus(cycle=60, done=True, outcome="done"))
            time.sleep(0.5)
        finally:
            first.close()

        watch.begin()                             # the next launch: nothing of the last one
        assert watch.status is None and heard == [3]
        second = Peer(domain_id)
        try:
            assert until(watch, lambda: False, 1.0) is False and watch.status is None
            second.status.publish(RunStatus(cycle=19, done=True, outcome="aborted"))
            assert until(watch, lambda: watch.status is not None)
            assert (watch.status.cycle, watch.status.outcome) == (19, "aborted")
            assert heard == [3]
        finally:
            second.close()
    finally:
        watch.close()
    assert launch.RunStatusWatch.for_domain(domain_id) is not watch   # closed: a new one
    launch.RunStatusWatch.for_domain(domain_id).close()
