"""`command_supervisor`: the one publisher of /engine/command.

Listens to the primary controller and the fallback (the benchmark ECU) on their own topics
(/controller/<name>/command, each command with its controller's verdict: status level, held,
reason) and forwards, per cycle, the primary's command when it is valid and its nodes are alive,
else the fallback's for the same cycle (supervisor_node.core).
Liveliness is DDS's: the controllers' command writers, and any further topic named in
`primary_topics` / `fallback_topics` (the NMPC's estimator state), assert it; a killed or
stopped process loses it within the lease. Lockstep: waits for the live sources' answers, never
for a clock. Real time: also decides `deadline_margin` of the cycle period before the plant's
deadline with what is there. Signs every command with the run's key (engine_common.auth) and
publishes /supervisor/status per cycle, logging every change of the active source.
"""
from __future__ import annotations

import time

from rclpy.event_handler import SubscriptionEventCallbacks

from engine_common import auth, msgs, qos, topics
from engine_common.bag.errors import BagError
from engine_common.bag.typesupport import message_class
from engine_common.graph import Alarm, GraphNode, Param, ReadyAnnouncer, declare_params, run_node
from engine_common.levels import Level
from engine_interfaces.msg import (ActuatorCommand, EngineMeasurement, SupervisorStatus,
                                   TorqueReference)

from .core import Config, DEFAULT_RATE, DeadlineEstimate, SupervisorCore

NAME = "command_supervisor"
PARAMS = (
    Param("primary", "", "the primary controller (its command source)", read_only=True),
    Param("fallback", "", "the fallback controller ('' for none)", read_only=True),
    Param("primary_topics", [], "more topics whose publishers must stay alive for the primary "
          "to count as alive, as TOPIC or TOPIC=pkg/msg/Type (e.g. its estimator's state)",
          read_only=True),
    Param("fallback_topics", [], "the same for the fallback", read_only=True),
    Param("mode", "lockstep", "lockstep or realtime (the plant's mode)", read_only=True),
    Param("real_time_factor", 1.0, "realtime: the plant's sim seconds per wall second",
          (0.01, 100.0)),
    Param("deadline_margin", 0.3, "realtime: decide this fraction of the cycle period before "
          "the plant's deadline with the answers there", (0.01, 0.9)),
    Param("hand_back_cycles", 20, "on the fallback, hand back after this many consecutive "
          "valid answers of the primary", (1, 100000)),
    Param("max_rate", list(DEFAULT_RATE), "after a switch, move at most this much per cycle "
          "(FQ mg, SOI CAD, VGT %) until the new source's command is met"),
    Param("monitor_torque_error_nm", 0.0, "performance monitor: fall back when the torque "
          "error exceeds this for monitor_cycles cycles (0: off)", (0.0, 10000.0)),
    Param("monitor_nox_ppm", 0.0, "performance monitor: fall back when NOx exceeds this for "
          "monitor_cycles cycles (0: off)", (0.0, 100000.0)),
    Param("monitor_cycles", 5, "performance monitor: cycles in a row", (1, 100000)),
    Param("dead_confirm_s", 0.5, "with no source left alive, wait this long for one to come "
          "back before the cycle goes out with none (and the plant ends the run in its safe "
          "state); in real time the plant holds its last command meanwhile", (0.0, 60.0)),
)


# the types of the topics a controller's spec may list in `watch`, unless the entry names one
KNOWN_TYPES = {topics.MEASUREMENT: "engine_interfaces/msg/EngineMeasurement"}


def watched_type(entry: str) -> tuple[str, type]:
    """'TOPIC' or 'TOPIC=pkg/msg/Type' -> (topic, message class)."""
    topic, _, name = entry.partition("=")
    name = name or KNOWN_TYPES.get(topic, "")
    if not name:
        raise ValueError(f"watched topic '{topic}': give its type as {topic}=pkg/msg/Type")
    try:
        return topic, message_class(name)
    except BagError as exc:
        raise ValueError(f"watched topic '{topic}': {exc}") from None


class SupervisorNode(GraphNode):
    def __init__(self):
        super().__init__(NAME)
        p = declare_params(self, PARAMS)
        self.p = p
        try:
            self.key = auth.key_from_env()
            self.core = SupervisorCore(Config(
                primary=p["primary"], fallback=p["fallback"],
                hand_back_cycles=p["hand_back_cycles"],
                max_rate=tuple(float(v) for v in p["max_rate"]),
                torque_error_nm=p["monitor_torque_error_nm"], nox_ppm=p["monitor_nox_ppm"],
                monitor_cycles=p["monitor_cycles"], eager_fallback=p["mode"] == "realtime"))
            if p["mode"] not in ("lockstep", "realtime"):
                raise ValueError(f"mode must be lockstep or realtime, got '{p['mode']}'")
        except (ValueError, TypeError) as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        try:
            for t in list(p["primary_topics"]) + list(p["fallback_topics"]):
                watched_type(t)
        except ValueError as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        if self.key is None:
            self.get_logger().warn(f"{auth.KEY_ENV} is not set: commands go out unsigned, and a "
                                   "plant that holds a key will reject them")
        self.realtime = p["mode"] == "realtime"
        self.pub_cmd = self.create_publisher(ActuatorCommand, topics.COMMAND,
                                             qos.LOCKSTEP_KEPT_WATCHED)
        self.pub_status = self.create_publisher(SupervisorStatus, topics.SUPERVISOR_STATUS,
                                                qos.LOCKSTEP_KEPT_WATCHED)
        self.pub_diag = self.create_publisher(msgs.DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.diag_rate = msgs.DiagnosticsRate()
        # /supervisor/status on a change of what it reports (source, level, liveliness, rate
        # limit), once a second, and on the final cycle: per cycle it cost the supervisor, the
        # plant and the recorder a message each, and /engine/command already carries each
        # cycle's decision (source, level, reason)
        self.status_rate = msgs.DiagnosticsRate()
        self.final_cycle: int | None = None
        self.last_status: SupervisorStatus | None = None
        # liveliness: alive counts per watched topic; a topic counts alive until DDS first
        # reports on it (the plant only starts once every node announced itself)
        self._counts: dict[str, dict[str, int | None]] = {}
        needs = []
        for src, extra in ((self.core.cfg.primary, p["primary_topics"]),
                           (self.core.cfg.fallback, p["fallback_topics"])):
            if not src:
                continue
            cmd_topic = topics.controller_command(src)
            extra_types = [watched_type(t) for t in extra if t]
            watch = [cmd_topic] + [t for t, _ in extra_types]
            self._counts[src] = {t: None for t in watch}
            self.create_checked_subscription(ActuatorCommand, cmd_topic,
                                             lambda m, s=src: self.on_command(s, m),
                                             qos.LOCKSTEP_WATCHED,
                                             event_callbacks=self._events(src, cmd_topic))
            for t, typ in extra_types:
                # watched for liveliness only: raw, so that nothing is decoded
                self.create_subscription(typ, t, lambda m: None, qos.LOCKSTEP_WATCHED,
                                         event_callbacks=self._events(src, t), raw=True)
            needs += watch
        self.create_checked_subscription(EngineMeasurement, topics.MEASUREMENT,
                                         self.on_measurement, qos.LOCKSTEP)
        self.create_checked_subscription(TorqueReference, topics.REFERENCE, self.on_reference,
                                         qos.LOCKSTEP)
        self.speeds: dict[int, float] = {}
        self.cutoffs: dict[int, float] = {}
        self.past_cutoff: set[int] = set()
        self.judge_at: dict[int, float] = {}     # fallback-forwarded cycles: the primary's cutoff
        self.deadlines = DeadlineEstimate(p["real_time_factor"], p["deadline_margin"])
        self.arrived: dict[int, float] = {}
        self.last_key: tuple | None = None
        self.published: dict[int, ActuatorCommand] = {}
        self.alarm = Alarm(self, self.on_tick) if self.realtime else None
        # DDS has reported a healthy source's liveliness lost for some 50 ms at the very moment
        # another source's lapsed (seen with a SIGSTOPped fallback; likely also the cause of a
        # real-time run that ended at once, in CI, as a SIGSTOPped primary lapsed): "no source
        # left" is confirmed before it ends the run. In lockstep waiting costs nothing; in
        # real time the plant holds its last command (counted misses)
        self.none_alive_since: float | None = None
        self.confirm = Alarm(self, self.try_decide)
        self.announcer = ReadyAnnouncer(self, "supervisor",
                                        needs + [topics.MEASUREMENT, topics.REFERENCE])
        self.exit_when_run_done()
        self.get_logger().info(f"primary {self.core.cfg.primary}, fallback "
                               f"{self.core.cfg.fallback or 'none'}, {p['mode']}; hand-back after "
                               f"{self.core.cfg.hand_back_cycles} good cycles")

    def _events(self, source: str, topic: str) -> SubscriptionEventCallbacks:
        return SubscriptionEventCallbacks(
            liveliness=lambda info, s=source, t=topic: self.on_liveliness(s, t, info.alive_count))

    # -- inputs ---------------------------------------------------------------------------
    def on_liveliness(self, source: str, topic: str, alive_count: int) -> None:
        self._counts[source][topic] = alive_count
        alive = all(c is None or c > 0 for c in self._counts[source].values())
        if self.core.set_alive(source, alive):
            dead = [t for t, c in self._counts[source].items() if c == 0]
            if alive:
                self.none_alive_since = None
                self.confirm.cancel()
                self.get_logger().info(f"{source} is alive again")
            else:
                self.get_logger().warn(f"{source} lost liveliness (no live publisher of "
                                       f"{', '.join(dead)})")
            self.try_decide()

    def on_command(self, source: str, msg: ActuatorCommand) -> None:
        # the command carries its controller's verdict (ActuatorCommand version 3): one
        # message decides, without waiting for the controller's status
        self.core.offer_command(source, msg.cycle, msgs.command_values(msg), msg.source)
        self.core.offer_status(source, msg.cycle, msg.status, msg.held, msg.reason)
        self._answered(source, msg.cycle)

    def _answered(self, source: str, cycle: int) -> None:
        if cycle in self.judge_at:   # a cycle forwarded from the fallback before this answer
            self.core.judge_late(cycle, on_time=time.monotonic() < self.judge_at[cycle])
            if cycle not in self.core.late_primary:
                del self.judge_at[cycle]
                self._rearm()
            return
        self._arrived(cycle)
        self.try_decide(cycle)

    def on_reference(self, msg: TorqueReference) -> None:
        self.core.offer_reference(msg.cycle, msg.torque_ref_nm)
        self.speeds[msg.cycle] = msg.speed_rpm
        if msg.final:
            self.final_cycle = msg.cycle
            st = self.last_status
            if st is not None and st.cycle >= msg.cycle:   # decided before its reference came
                self.pub_status.publish(st)
        self.try_decide(msg.cycle)

    def on_measurement(self, msg: EngineMeasurement) -> None:
        c = msg.cycle + 1
        if c in self.published:         # a re-sent measurement: the same answer again
            self.pub_cmd.publish(self.published[c])
            return
        self.core.offer_measurement(msg.cycle, (msg.fq_mg, msg.soi_cad_atdc, msg.vgt_pct),
                                    msg.torque_nm, msg.nox_ppm)
        # real time: the plant's clock starts with the first command (it waits for it)
        if self.realtime and c not in self.cutoffs and msg.cycle > 0:
            self.cutoffs[c] = self.deadlines.cutoff(time.monotonic(),
                                                    msgs.seconds(msg.header.stamp),
                                                    self.speeds.get(c, msg.speed_rpm))
            self._rearm()
        self._arrived(c)
        self.try_decide(c)

    def _arrived(self, cycle: int) -> None:
        self.arrived[cycle] = time.monotonic()

    # -- deciding -------------------------------------------------------------------------
    def try_decide(self, cycle: int | None = None) -> None:
        c = self.core.last_decided + 1 if cycle is None else cycle
        cut = c in self.past_cutoff
        if self.core.ready(c, cutoff=cut):
            if not any(self.core.alive.values()):
                now = time.monotonic()
                if self.none_alive_since is None:
                    self.none_alive_since = now
                    self.get_logger().warn(f"cycle {c}: no source alive; waiting "
                                           f"{self.p['dead_confirm_s']:g} s for one to return")
                if now - self.none_alive_since < self.p["dead_confirm_s"]:
                    self.confirm.at(self.none_alive_since + self.p["dead_confirm_s"])
                    return
            self.forward(self.core.decide(c, cutoff=cut))

    def on_tick(self) -> None:
        now = time.monotonic()
        for c in [c for c, t in self.judge_at.items() if now >= t]:
            del self.judge_at[c]
            self.core.judge_late(c, on_time=False)
        for c in sorted(self.cutoffs):
            if now < self.cutoffs[c]:
                break
            del self.cutoffs[c]
            if c > self.core.last_decided:
                self.past_cutoff.add(c)
                self.try_decide(c)
        self._rearm()

    def _rearm(self) -> None:
        """The alarm at the next cutoff (of an open cycle, or of a primary answer awaited)."""
        if self.alarm is None:
            return
        due = list(self.cutoffs.values()) + list(self.judge_at.values())
        if not due:
            self.alarm.cancel()
        elif self.alarm.when is None or min(due) != self.alarm.when:
            self.alarm.at(min(due))

    def forward(self, f) -> None:
        t_in = self.arrived.pop(f.cycle, time.monotonic())
        for c in [c for c in self.arrived if c < f.cycle]:
            del self.arrived[c]
        cut = self.cutoffs.pop(f.cycle, None)
        if f.cycle in self.core.late_primary and cut is not None:
            self.judge_at[f.cycle] = cut
        self._rearm()
        self.past_cutoff = {c for c in self.past_cutoff if c > f.cycle}
        self.speeds = {c: v for c, v in self.speeds.items() if c > f.cycle}
        if f.u is not None:
            cmd = msgs.command(f.cycle, *f.u, f.source, status=f.level, reason=f.reason)
            if self.key is not None:
                auth.sign(self.key, cmd)
            self.pub_cmd.publish(cmd)
            self.published[f.cycle] = cmd
            self.published.pop(f.cycle - 64, None)
        core = self.core
        st = SupervisorStatus(
            cycle=f.cycle, status=f.level, active=f.source if f.u is not None else "",
            primary=core.cfg.primary, fallback=core.cfg.fallback, reason=f.reason,
            primary_alive=core.alive.get(core.cfg.primary, False),
            fallback_alive=core.alive.get(core.cfg.fallback, False),
            rate_limited=f.rate_limited, switch_count=core.switch_count,
            fallback_cycles=core.fallback_cycles, good_cycles=core.good_cycles,
            latency_ms=(time.monotonic() - t_in) * 1e3)
        self.last_status = st
        if self.status_rate.due((st.active, f.level, st.primary_alive, st.fallback_alive,
                                 st.rate_limited)) or f.cycle == self.final_cycle:
            self.pub_status.publish(st)
        key = (st.active, f.level)
        if key != self.last_key:
            self.last_key = key
            text = f"cycle {f.cycle}: {st.active or 'no source'} ({f.reason})"
            # rclpy fixes a call site's severity: one call site per level
            if f.level >= Level.ERROR:
                self.get_logger().error(text)
            elif f.level == Level.WARN:
                self.get_logger().warn(text)
            else:
                self.get_logger().info(text)
        if self.diag_rate.due(key):
            self.pub_diag.publish(msgs.diagnostics(
                f"{NAME}: command authority", "supervisor", f.level, f.reason or "ok",
                {"cycle": f.cycle, "active": st.active, "switch_count": core.switch_count,
                 "fallback_cycles": core.fallback_cycles,
                 "primary_alive": st.primary_alive, "fallback_alive": st.fallback_alive,
                 "malformed_messages": sum(self.malformed.values())}))
        # a decision may unblock the next cycle (its inputs may all be here already)
        self.try_decide(f.cycle + 1)


def main(args=None) -> int:
    return run_node(SupervisorNode, args, prog=NAME, description=__doc__.strip(), params=PARAMS)
