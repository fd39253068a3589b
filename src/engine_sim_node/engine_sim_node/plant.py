"""The plant's pure core (no rclpy): command checking, clamping, holding, and cycle bookkeeping
around the engine simulation model. The node maps topics and parameters onto it."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from engine_common import limits
from engine_common.limits import SPEED_RPM
from engine_common.units import cycle_period_s

Command = tuple[float, float, float]   # fq_mg, soi_cad_atdc, vgt_pct


@dataclass
class CommandCheck:
    """Verdict on one received command. kind: accepted | clamped | rejected | duplicate."""

    kind: str
    values: Command | None = None
    reason: str = ""


def clamp_command(values: Command) -> tuple[Command, str]:
    """Clamp to the actuator box; the reason names every clamped actuator."""
    clamped, notes = limits.clamp_command(values)
    return clamped, "; ".join(notes)


@dataclass
class CycleResult:
    cycle: int
    t_s: float
    speed_rpm: float
    outputs: dict
    applied: Command
    flags: dict = field(default_factory=dict)


class PlantCore:
    """Bookkeeping of one run: measurement k was published; command k+1 is awaited.

    A command for cycle k+1 is accepted (clamped into the actuator box if needed). A NaN or
    infinite one is rejected and the last valid command is held for that cycle. A command for an
    old cycle is a duplicate (same values as applied then: the answer to a re-sent measurement,
    ignored) or stale (rejected); one for a later cycle is rejected. Every rejection is counted and
    reported in the next measurement.
    """

    def __init__(self, model, initial: Command, initial_speed_rpm: float, source: str = ""):
        self.model = model
        checked, reason = clamp_command(tuple(float(v) for v in initial))
        if reason or not all(math.isfinite(v) for v in initial):
            raise ValueError(f"initial command must lie in the actuator box: {reason or initial}")
        if not SPEED_RPM.contains(initial_speed_rpm):
            raise ValueError(f"initial speed {initial_speed_rpm} rpm outside "
                             f"{SPEED_RPM.lo:g}..{SPEED_RPM.hi:g}")
        self.initial, self.initial_speed = checked, float(initial_speed_rpm)
        self.source = source
        self.cycle = -1
        self.t_s = 0.0
        self.last_valid: Command = checked
        self.applied_log: dict[int, Command] = {}
        self.rejected_count = 0
        self.miss_count = 0
        self._pending: Command | None = None
        self._pending_source = ""
        self._slot_rejected = False      # the command for k+1 came and was rejected: hold
        self._notes: list[str] = []      # reasons reported with the next measurement
        self._clamped = False
        self._rejected = False

    # -- cycle 0 --------------------------------------------------------------------------
    def start(self) -> CycleResult:
        out = self.model.reset(*self.initial, self.initial_speed)
        self.cycle, self.t_s = 0, 0.0
        self.applied_log = {0: self.initial}
        return CycleResult(0, 0.0, self.initial_speed, out.to_dict(), self.initial,
                           self._flags(held=False))

    # -- commands -------------------------------------------------------------------------
    @property
    def expected_cycle(self) -> int:
        return self.cycle + 1

    @property
    def has_command(self) -> bool:
        """The slot for cycle k+1 is filled (a valid command, or a rejected one to hold over)."""
        return self._pending is not None or self._slot_rejected

    def offer(self, cycle: int, values: Command, source: str = "") -> CommandCheck:
        values = tuple(float(v) for v in values)
        k1 = self.expected_cycle
        finite = all(math.isfinite(v) for v in values)
        if cycle < k1:
            if finite and self.applied_log.get(cycle) == clamp_command(values)[0]:
                return CommandCheck("duplicate", reason=f"duplicate command for cycle {cycle}")
            return self._reject(f"stale command for cycle {cycle} (awaiting {k1})")
        if cycle > k1:
            return self._reject(f"command for future cycle {cycle} (awaiting {k1})")
        if not finite:
            if self.has_command:
                return self._reject(f"non-finite duplicate command for cycle {cycle} ignored")
            self._slot_rejected = True
            return self._reject(f"non-finite command {values} for cycle {cycle}: holding last valid")
        clamped, reason = clamp_command(values)
        if self._pending is not None:
            if clamped == self._pending:
                return CommandCheck("duplicate", reason=f"duplicate command for cycle {cycle}")
            return self._reject(f"second, different command for cycle {cycle} ignored")
        if self._slot_rejected:
            # a valid command after a rejected one for the same cycle: take it
            self._slot_rejected = False
        self._pending, self._pending_source = clamped, source
        if reason:
            self._clamped = True
            self._notes.append(reason)
            return CommandCheck("clamped", clamped, reason)
        return CommandCheck("accepted", clamped)

    def reject(self, reason: str) -> CommandCheck:
        """A command refused before it reached the checks (e.g. not authenticated): counted and
        reported like any rejection; the slot stays open for the right command."""
        return self._reject(reason)

    def force(self, values: Command, source: str, reason: str) -> None:
        """Run the next cycle on `values` whatever was offered (the safe state)."""
        self._pending, self._pending_source = clamp_command(tuple(values))[0], source
        self._slot_rejected = False
        self._notes.append(reason)

    def _reject(self, reason: str) -> CommandCheck:
        self.rejected_count += 1
        self._rejected = True
        self._notes.append(reason)
        return CommandCheck("rejected", reason=reason)

    def count_miss(self, reason: str) -> None:
        """A lockstep timeout or a real-time deadline miss: the step goes on with a held command."""
        self.miss_count += 1
        self._notes.append(reason)

    # -- stepping -------------------------------------------------------------------------
    def step(self, speed_rpm: float) -> CycleResult:
        """Run cycle k+1 with its command (or the held one) at `speed_rpm`."""
        speed = SPEED_RPM.clamp(float(speed_rpm)) if math.isfinite(speed_rpm) else self.initial_speed
        if speed != speed_rpm:
            self._notes.append(f"speed {speed_rpm} rpm clamped to {speed:g}")
        held = self._pending is None
        cmd = self.last_valid if held else self._pending
        source = self._pending_source if not held else "held"
        out = self.model.step(*cmd, speed)
        self.cycle += 1
        self.t_s += cycle_period_s(speed)
        self.last_valid = cmd
        self.applied_log[self.cycle] = cmd
        self.applied_log.pop(self.cycle - 512, None)
        result = CycleResult(self.cycle, self.t_s, speed, out.to_dict(), cmd,
                             self._flags(held=held, source=source))
        self._pending, self._pending_source, self._slot_rejected = None, "", False
        return result

    def _flags(self, held: bool, source: str = "") -> dict:
        flags = dict(clamped=self._clamped, held=held, rejected=self._rejected,
                     reason="; ".join(self._notes),
            rejected_count=self.rejected_count, miss_count=self.miss_count,
            command_source=source)
        self._notes, self._clamped, self._rejected = [], False, False
        return flags


@dataclass(frozen=True)
class Tick:
    """What the real-time plant does when its alarm fires (RealtimeSchedule.tick).

    action: "wait" (re-arm the alarm at `at`), "drain" (re-arm it for now: one pass of the
    executor for a command already queued) or "step" (step the cycle due now; with the held
    command, a deadline miss, when `miss`). overrun: the plant itself fell `behind_s` behind
    its schedule (a stall of its process or the machine), and the schedule restarts."""

    action: str
    at: float = 0.0
    miss: bool = False
    overrun: bool = False
    behind_s: float = 0.0


class RealtimeSchedule:
    """The real-time plant's schedule, drain and overrun rules, without a clock of its own.

    The clock starts with the first command (`start`). Each cycle is due one period (at the
    speed of the cycle due) after the one before. A command that arrived in time counts even
    when the plant's process got the CPU late: before a miss, the executor gets one pass to
    run a command already queued. When the plant falls more than half a period behind, it does
    not step the lost cycles back to back (that would leave the controllers no time for them):
    the schedule restarts from now, as at the first command, and a cycle without its command
    gets a full period first."""

    def __init__(self):
        self.next_deadline = math.inf
        self.drained = False

    def start(self, now: float, period: float) -> None:
        self.next_deadline = now + period

    def tick(self, now: float, has_command: bool, period: float) -> Tick:
        if now < self.next_deadline:
            return Tick("wait", self.next_deadline)
        if not has_command and not self.drained:
            self.drained = True
            return Tick("drain", now)
        self.drained = False
        behind = now - self.next_deadline
        if behind > 0.5 * period:
            if not has_command:
                self.next_deadline = now + period
                return Tick("wait", self.next_deadline, overrun=True, behind_s=behind)
            return Tick("step", overrun=True, behind_s=behind)
        self.next_deadline += period
        return Tick("step", miss=not has_command)

    def after_step(self, tick: Tick, now: float, period: float) -> float:
        """The next alarm time once `tick`'s step is out (`period`: the next cycle's)."""
        if tick.overrun:
            self.next_deadline = now + period
        return self.next_deadline
