"""Node scaffolding of the lockstep participants: a node supplies its input streams and a pure
answer per cycle; the scaffold does the rest of the protocol (docs/design.md, "Lockstep
protocol"): the join of the streams by cycle, the reply cache that answers a re-sent input with
the same output, the readiness announcement, the exit at the end of the run.

`LockstepController` adds what every controller publishes: command k+1 on its own
/controller/<name>/command (the command supervisor forwards it to /engine/command), its
ControllerStatus on /<name>/status and a /diagnostics status, with a log line only when the
status changes. The command writer asserts DDS liveliness, so the supervisor sees a killed or
stopped controller.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from engine_interfaces.msg import ActuatorCommand, ControllerStatus

from . import msgs, qos, topics
from .graph import GraphNode, Param, ReadyAnnouncer
from .levels import Level
from .limits import CONTROLLER_SAFE_COMMAND, FQ_MG, SOI_CAD_ATDC, VGT_PCT
from .lockstep import LockstepJoin


def safe_command_params(live: bool = True) -> tuple[Param, Param, Param]:
    """A controller's safe_* parameters: the command it sends while it has no good one of its
    own yet (limits.CONTROLLER_SAFE_COMMAND unless set)."""
    fq, soi, vgt = CONTROLLER_SAFE_COMMAND
    return (Param("safe_fq_mg", fq, "safe command sent when no good one exists yet: FQ",
                  (FQ_MG.lo, FQ_MG.hi), live=live),
            Param("safe_soi_cad_atdc", soi, "safe command: SOI", (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi),
                  live=live),
            Param("safe_vgt_pct", vgt, "safe command: VGT", (VGT_PCT.lo, VGT_PCT.hi), live=live))


def safe_command(p: dict) -> tuple[float, float, float]:
    """The safe command a node's parameters (safe_command_params) say."""
    return (p["safe_fq_mg"], p["safe_soi_cad_atdc"], p["safe_vgt_pct"])


@dataclass(frozen=True)
class Stream:
    """An input: messages of cycle k on `topic` feed output cycle k + offset."""

    topic: str
    msg_type: type
    offset: int


class LockstepNode(GraphNode):
    """Joins its input streams by cycle; `answer(cycle, inputs)` is called once per cycle, its
    output cached and `publish`ed, and published again for a duplicate input."""

    def __init__(self, name: str, role: str, streams: dict[str, Stream], **kwargs):
        super().__init__(name, **kwargs)
        self.role, self.streams = role, dict(streams)
        self.join: LockstepJoin | None = None
        self.announcer: ReadyAnnouncer | None = None

    def start_lockstep(self) -> None:
        """Subscribe and announce readiness; call once the node's publishers and core exist (a
        node that refused its configuration never calls it and exits with its code)."""
        self.join = LockstepJoin({s: st.offset for s, st in self.streams.items()})
        for s, st in self.streams.items():
            self.create_checked_subscription(st.msg_type, st.topic,
                                             lambda m, s=s: self.on_input(s, m), qos.LOCKSTEP)
        self.announcer = ReadyAnnouncer(self, self.role, [st.topic for st in self.streams.values()])
        self.exit_when_run_done()

    def on_input(self, stream: str, msg) -> None:
        res = self.join.offer(stream, msg.cycle, msg)
        if res.action == "repeat":
            self.publish(res.output, repeat=True)
        elif res.action == "compute":
            out = self.answer(res.cycle, res.inputs)
            self.join.answered(res.cycle, out)
            self.publish(out, repeat=False)

    def answer(self, cycle: int, inputs: dict[str, Any]):
        raise NotImplementedError

    def publish(self, output, repeat: bool) -> None:
        raise NotImplementedError


@dataclass
class Control:
    """A controller's answer for one cycle: the command, its status level and reason, more
    ControllerStatus fields (held, clipped, solve_time_ms, iterations, cost, ...), and the key
    values of its /diagnostics status."""

    u: tuple[float, float, float]
    level: int = Level.OK
    reason: str = ""
    status: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)


class LockstepController(LockstepNode):
    """A controller node: `compute(cycle, inputs) -> Control` on its pure core.

    controller: its name (status topic /<name>/status, the status's `controller` field);
    source: the commands' `source` field (the plant accepts one source); calibration: identity
    of the model or maps it runs on; what: a few words for /diagnostics.
    """

    normal = "running normally"

    def __init__(self, name: str, controller: str, streams: dict[str, Stream], *,
                 source: str | None = None, what: str = "", **kwargs):
        super().__init__(name, "controller", streams, **kwargs)
        self.controller, self.source = controller, source or controller
        self.what = what or controller
        self.calibration = ""
        # the cycle-k input (offset 1) carries the sim time the command answers
        self._clock_stream = next((s for s, st in streams.items() if st.offset == 1),
                                  next(iter(streams)))
        self._last_log = None
        self.pub_command = None   # created by start_lockstep: see there
        self.pub_status = self.create_publisher(ControllerStatus,
                                                topics.controller_status(controller),
                                                qos.LOCKSTEP_KEPT)
        self.pub_diag = self.create_publisher(msgs.DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.diag_rate = msgs.DiagnosticsRate()

    def start_lockstep(self) -> None:
        super().start_lockstep()
        # the command writer is what the supervisor watches for liveliness: it comes up last,
        # once the node listens, so that a restarted controller counts alive only when it can
        # answer
        self.pub_command = self.create_publisher(ActuatorCommand,
                                                 topics.controller_command(self.controller),
                                                 qos.LOCKSTEP_KEPT_WATCHED)

    def compute(self, cycle: int, inputs: dict[str, Any]) -> Control:
        raise NotImplementedError

    def answer(self, cycle: int, inputs: dict[str, Any]):
        t = msgs.seconds(inputs[self._clock_stream].header.stamp)
        c = self.compute(cycle, inputs)
        # the command carries its verdict: the supervisor decides on it alone
        cmd = msgs.command(cycle, *c.u, self.source, t, status=c.level,
                           held=bool(c.status.get("held", False)), reason=c.reason)
        status = msgs.controller_status(cycle, self.controller, c.level, c.reason, t,
                                        calibration=self.calibration, **c.status)
        diag = None
        if self.diag_rate.due(c.level):
            diag = msgs.diagnostics(f"{self.get_name()}: {self.what}", self.calibration, c.level,
                                    c.reason or "ok", {"cycle": cycle, **c.diagnostics,
                                     "malformed_messages": sum(self.malformed.values())}, t)
        self._log_on_change(cycle, c)
        return cmd, status, diag

    def publish(self, output, repeat: bool) -> None:
        cmd, status, diag = output
        self.pub_command.publish(cmd)
        self.pub_status.publish(status)
        if diag is not None and not repeat:
            self.pub_diag.publish(diag)

    def _log_on_change(self, cycle: int, c: Control) -> None:
        key = (c.level, c.reason.split(" (")[0].split(":")[0])
        if key == self._last_log:
            return
        self._last_log = key
        # rclpy fixes a call site's severity: one call site per level
        if c.level >= Level.ERROR:
            self.get_logger().error(f"cycle {cycle}: {c.reason}")
        elif c.level == Level.WARN:
            self.get_logger().warn(f"cycle {cycle}: {c.reason}")
        else:
            self.get_logger().info(f"cycle {cycle}: {self.normal}")
