"""`bag_replayer`: plays a recorded closed-loop run into a controller, in lockstep.

It stands in for the plant and the reference player of the run (engine_common.bag.replay): it
waits, as the plant does, until every role of the replay graph has announced itself, then for
each recorded cycle c publishes /clock (while subscribed) and measurement c-1 (/engine/measurement) and reference
c (/reference) exactly as recorded, and waits for the controller's command c on its own command
topic before feeding the next cycle. A lost message is re-sent after `resend_period_s` of
silence (lockstep nodes answer a repeat from their cache). A recorder of the replay is a
participant as in a run (lockstep.RecorderGate): the replay runs at most the gate's window of
cycles ahead of the recorder's last acknowledgement, so the replay's bag holds every cycle. At
the end it publishes the latched /engine/run_status (done), which ends the controller's nodes
and the recorder.
"""
from __future__ import annotations

import time

from rclpy.event_handler import SubscriptionEventCallbacks
from std_msgs.msg import Int64

from engine_interfaces.msg import ActuatorCommand, EngineMeasurement, RunStatus, TorqueReference
from rosgraph_msgs.msg import Clock

from engine_common import msgs, outcome, qos, topics
from engine_common.bag import BagError
from engine_common.bag.replay import Feed, load_inputs
from engine_common.graph import (GraphNode, Param, ReadinessMonitor, declare_params,
                                 publish_clock, run_node, steady_timer)
from engine_common.lockstep import RecorderGate, SilenceWatchdog, missing_roles

PARAMS = (
    Param("bag", "", "the recorded run to replay (bag folder)", read_only=True),
    Param("controller", "", "the controller whose commands answer the replay (its name: "
          "/controller/<name>/command)", read_only=True),
    Param("preview", 0, "cycles of reference preview the controller needs", (0, 1000),
          read_only=True),
    Param("cycles", 0, "replay only the first this many cycles (0: all)", (0, 10**9),
          read_only=True),
    Param("expected_roles", [], "lockstep roles that must announce readiness first",
          read_only=True),
    Param("startup_timeout_s", 60.0, "give up when the graph is not ready after this long",
          (0.5, 3600.0)),
    Param("startup_settle_s", 0.5, "wait this long after the graph is ready", (0.0, 10.0)),
    Param("resend_period_s", 1.0, "re-send the cycle's inputs after this silence", (0.05, 60.0)),
    Param("answer_timeout_s", 120.0, "end the replay when a cycle is not answered after this "
          "long (the rest counts as unanswered)", (0.5, 3600.0)),
    Param("linger_s", 1.0, "after the end, exit once every reader acknowledged the final status, "
          "or after this long at most", (0.0, 60.0)),
)


class BagReplayer(GraphNode):
    def __init__(self):
        super().__init__("bag_replayer")
        p = self.p = declare_params(self, PARAMS)
        try:
            self.inputs = load_inputs(p["bag"], p["controller"], int(p["preview"]),
                                      int(p["cycles"]))
        except BagError as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        self.feed = Feed(self.inputs.cycles)
        self.command_topic = topics.controller_command(p["controller"])
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self.pub_meas = self.create_publisher(EngineMeasurement, topics.MEASUREMENT,
                                              qos.LOCKSTEP_KEPT)
        self.pub_ref = self.create_publisher(TorqueReference, topics.REFERENCE, qos.LOCKSTEP_KEPT)
        self.pub_status = self.create_publisher(RunStatus, topics.RUN_STATUS, qos.LATCHED)
        self.create_checked_subscription(ActuatorCommand, self.command_topic, self.on_command,
                                         qos.LOCKSTEP)
        self.recorder = RecorderGate()
        self.sent_meas = -1          # cycle of the last measurement sent
        self.held = False            # answered, the next cycle waits for the recorder
        self.create_subscription(
            Int64, topics.RECORDED, self.on_recorded, qos.LOCKSTEP_WATCHED,
            event_callbacks=SubscriptionEventCallbacks(
                liveliness=lambda info: self.on_recorder_liveliness(info.alive_count)))
        self.readiness = ReadinessMonitor(self)
        self.watchdog = SilenceWatchdog(p["resend_period_s"], 5.0, p["answer_timeout_s"])
        self.t_start, self.t_ready = time.monotonic(), None
        self.running = self.done = False
        self._status(False, "waiting for the graph")
        self.startup_timer = steady_timer(self, 0.05, self.check_startup)
        self.get_logger().info(
            f"replaying {len(self.inputs.cycles)} cycles of '{p['bag']}' into "
            f"{p['controller']} (commands on {self.command_topic}, recorded ones from "
            f"{self.inputs.source}); waiting for roles {list(p['expected_roles'])}")

    def _missing(self) -> list[str]:
        missing = [f"a {r} node" for r in missing_roles(list(self.p["expected_roles"]),
                                                        self.readiness.ready,
                                                        self.readiness.roles)]
        if self.count_publishers(self.command_topic) == 0:
            missing.append(f"a publisher of {self.command_topic}")
        for pub, topic in ((self.pub_meas, topics.MEASUREMENT), (self.pub_ref, topics.REFERENCE)):
            if pub.get_subscription_count() == 0:
                missing.append(f"a subscriber of {topic}")
        return missing

    def check_startup(self) -> None:
        missing = self._missing()
        now = time.monotonic()
        if not missing:
            self.t_ready = self.t_ready or now
            if now - self.t_ready >= self.p["startup_settle_s"]:
                self.startup_timer.cancel()
                self.running = True
                self._status(False, "running")
                self.send()
                steady_timer(self, 0.05, self.on_watchdog)
            return
        self.t_ready = None
        if now - self.t_start > self.p["startup_timeout_s"]:
            self.startup_timer.cancel()
            self.end(f"start-up timeout, graph not ready: missing {', '.join(missing)}", 1)

    def send(self) -> None:
        c = self.feed.current
        meas, ref = self.inputs.measurements[c - 1], self.inputs.references[c]
        publish_clock(self.pub_clock, meas.header.stamp)
        self.pub_meas.publish(meas)
        self.pub_ref.publish(ref)
        self.sent_meas = int(meas.cycle)
        self.watchdog.arm(time.monotonic())

    def on_command(self, msg: ActuatorCommand) -> None:
        if not self.running or self.done:
            return
        if not self.feed.answered(msg.cycle, msgs.command_values(msg)):
            return
        self.advance()

    def advance(self) -> None:
        """The current cycle is answered: end, or feed the next one once the recorder (if one
        is alive) has the last measurement sent."""
        self.held = False
        if self.feed.done:
            self.end("replay done", 0)
        elif self.recorder.open_for(self.sent_meas + 1):
            self.send()
        else:
            self.held = True

    def on_recorded(self, msg: Int64) -> None:
        self.recorder.acknowledge(msg.data)
        if self.running and not self.done and self.held:
            self.advance()

    def on_recorder_liveliness(self, alive_count: int) -> None:
        was = self.recorder.alive
        self.recorder.alive = alive_count > 0
        if was and not self.recorder.alive and self.running and not self.done:
            self.get_logger().warn("the recorder lost liveliness: the replay goes on without "
                                   "waiting for it")
            if self.held:
                self.advance()

    def on_watchdog(self) -> None:
        if self.done or not self.watchdog.armed:
            return
        ev = self.watchdog.poll(time.monotonic())
        if self.held:
            # answered; the recorder is a window behind the last measurement sent: send that
            # one again (never the next cycle past the gate); its liveliness ends the wait
            if ev.resend:
                self.pub_meas.publish(self.inputs.measurements[self.sent_meas])
            elif ev.stall:
                self.get_logger().warn(f"waiting {ev.waited_s:.1f} s for the recorder to "
                                       "acknowledge measurement "
                                       f"{self.sent_meas - self.recorder.window}")
            return
        if ev.timeout:
            self.end(f"cycle {self.feed.current} not answered after {ev.waited_s:.1f} s", 1)
        elif ev.stall:
            self.get_logger().warn(f"waiting {ev.waited_s:.1f} s for command {self.feed.current} "
                                   f"on {self.command_topic}")
        elif ev.resend:
            c = self.feed.current
            self.pub_meas.publish(self.inputs.measurements[c - 1])
            self.pub_ref.publish(self.inputs.references[c])

    def _status(self, done: bool, reason: str, result: str = outcome.RUNNING) -> None:
        answered = len(self.feed.answers)
        last = self.feed.cycles[self.feed.index - 1] if self.feed.index else 0
        msg = RunStatus(cycle=last, done=done, cycles=answered, misses=0, rejected=0,
                        reproducible=True, mode="replay", reason=reason, outcome=result)
        if self.feed.index:
            msg.header.stamp = self.inputs.references[last].header.stamp
        self.pub_status.publish(msg)

    def end(self, reason: str, code: int) -> None:
        if self.done:
            return
        self.done = True
        self.watchdog.disarm()
        self._status(True, reason, outcome.DONE if code == 0 else outcome.ABORTED)
        text = f"{reason}: {len(self.feed.answers)} of {len(self.feed.cycles)} cycles answered"
        # rclpy fixes a call site's severity: one call site per level
        if code == 0:
            self.get_logger().info(text)
        else:
            self.get_logger().error(text)
        self.leave(code, self.p["linger_s"])


def main(args=None) -> int:
    return run_node(BagReplayer, args, prog="bag_replayer", description=__doc__.strip(),
                    params=PARAMS)
