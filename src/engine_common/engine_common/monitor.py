"""An in-process node that joins a graph as a lockstep participant and collects what it hears.

`engine-mpc demo` prints from it; integration tests assert on it. It announces readiness (role
`monitor`) only once it sees the publishers it listens to, so the plant does not start before
it can hear cycle 0.
"""
from __future__ import annotations

import time
from collections import defaultdict

from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from engine_interfaces.msg import (ActuatorCommand, EngineMeasurement, RunStatus,
                                   TorqueReference)

from . import dds, qos, topics
from .graph import GraphNode, ReadyAnnouncer, RunDoneWatcher, close_participant

DEFAULT_TOPICS = {
    topics.MEASUREMENT: EngineMeasurement,
    topics.REFERENCE: TorqueReference,
    topics.COMMAND: ActuatorCommand,
}


class Collector:
    """Owns its own rclpy context (domain id) so several graphs can run in one test session."""

    def __init__(self, domain_id: int, name: str = "monitor", listen: dict | None = None,
                 needs: list[str] | None = None):
        self.context = Context()
        dds.init(context=self.context, domain_id=domain_id)   # the project's profile (dds.py)
        self.node = GraphNode(name, context=self.context)
        self.listen = dict(DEFAULT_TOPICS if listen is None else listen)
        self.messages: dict[str, list] = defaultdict(list)
        self.arrival: dict[str, list[float]] = defaultdict(list)
        for topic, typ in self.listen.items():
            self.node.create_subscription(typ, topic, self._cb(topic), qos.LOCKSTEP)
        self.run_status: RunStatus | None = None
        self.watcher = RunDoneWatcher(self.node, self._on_done)
        self.announcer = ReadyAnnouncer(self.node, "monitor",
                                        list(self.listen) if needs is None else needs)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _cb(self, topic):
        def cb(msg):
            self.messages[topic].append(msg)
            self.arrival[topic].append(time.monotonic())
        return cb

    def _on_done(self, status: RunStatus) -> None:
        self.run_status = status

    def spin_until(self, predicate, timeout: float, poll=None) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if poll:
                poll()
            if predicate():
                return True
        return False

    def wait_done(self, timeout: float, poll=None, linger_s: float = 0.5) -> RunStatus | None:
        """Spin until the run is done, then a little longer: the answers to the final
        measurement (e.g. the estimator's last state) arrive after the plant's run status."""
        if self.spin_until(lambda: self.run_status is not None, timeout, poll):
            self.spin_until(lambda: False, linger_s, poll)
        return self.run_status

    def by_cycle(self, topic: str) -> dict[int, object]:
        """One message per cycle (the first), as offline metrics keep them."""
        out = {}
        for m in self.messages[topic]:
            out.setdefault(m.cycle, m)
        return out

    def close(self) -> None:
        # a teardown that hangs in the middleware ends the process (exit code 1) rather than
        # hang the tool or test for good
        close_participant(f"the collector '{self.node.get_name()}'", self.node, self.context,
                          self.executor)

    def __enter__(self) -> "Collector":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
