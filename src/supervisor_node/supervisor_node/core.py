"""The command supervisor's pure core (no rclpy): which controller's command goes to the plant.

Per cycle c (answering measurement c - 1) each controller's answer is its command for c and its
status for c. The primary's answer is forwarded when it is valid (finite, in the actuator box, not
held for a failure, not an error) and its nodes are alive; otherwise the fallback's answer for the
same cycle. After a switch, the forwarded command moves from the applied one at a bounded rate
until it meets the new source's command. On the fallback, the primary takes over again after
`hand_back_cycles` consecutive valid answers.

When to decide is the node's business, told here by `ready(c)`: in lockstep the core waits for the
answers it needs from every live source (liveliness is the only thing that stops a wait, never a
clock, so that lockstep results do not depend on compute speed); in real time the node also
decides at a margin before the deadline with whatever is there (`decide(c, cutoff=True)`), and
on the fallback forwards the fallback's answer at once (`eager_fallback`): the primary's answers
are judged as they come, on time when before the cutoff (`judge_late`), so that a slow primary
never delays the command that keeps the engine running.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from engine_common.levels import Level
from engine_common.limits import ACTUATORS, SPEED_RPM
from engine_common.units import cycle_period_s

Command = tuple[float, float, float]
# default bound on the move per cycle after a switch: FQ [mg], SOI [CAD], VGT [%]
DEFAULT_RATE = (4.0, 1.0, 5.0)


@dataclass
class Answer:
    """A controller's answer for one cycle; `status` None until its status arrived."""

    u: Command | None = None
    source: str = ""
    status_level: int | None = None     # ControllerStatus level
    held: bool = False
    reason: str = ""

    @property
    def complete(self) -> bool:
        return self.u is not None and self.status_level is not None

    def invalid_why(self) -> str:
        """'' when the answer may be forwarded, else why not."""
        if self.u is None:
            return "no command"
        if not all(math.isfinite(v) for v in self.u):
            return "non-finite command"
        out = [n for (n, rng), v in zip(ACTUATORS.items(), self.u) if not rng.contains(v)]
        if out:
            return f"command outside the actuator box ({', '.join(out)})"
        if self.status_level is None:
            return "no status"
        if self.held:
            return f"held ({self.reason or 'no reason given'})"
        if self.status_level >= Level.ERROR:
            return f"error status ({self.reason or 'no reason given'})"
        return ""


@dataclass
class Config:
    primary: str
    fallback: str = ""                    # '' : no fallback (the primary is the ECU itself)
    hand_back_cycles: int = 20
    max_rate: Command = DEFAULT_RATE
    torque_error_nm: float = 0.0          # performance monitor: 0 is off
    nox_ppm: float = 0.0                  # performance monitor: 0 is off
    monitor_cycles: int = 5
    eager_fallback: bool = False          # real time: see the module's doc

    def __post_init__(self):
        if not self.primary:
            raise ValueError("the supervisor needs a primary controller")
        if self.fallback == self.primary:
            raise ValueError("the fallback must differ from the primary")
        if self.hand_back_cycles < 1 or self.monitor_cycles < 1:
            raise ValueError("hand_back_cycles and monitor_cycles must be >= 1")
        if len(self.max_rate) != 3 or not all(r > 0 for r in self.max_rate):
            raise ValueError("max_rate must be three positive numbers (FQ, SOI, VGT per cycle)")
        if self.torque_error_nm < 0 or self.nox_ppm < 0:
            raise ValueError("monitor thresholds must be >= 0 (0: off)")


@dataclass
class Forward:
    """The supervisor's output for one cycle. `u` None: nothing can be forwarded (no live source
    with a usable answer): the run must end in the plant's safe state."""

    cycle: int
    u: Command | None
    source: str
    level: int                 # OK (primary), WARN (fallback, or primary's held command), ERROR
    reason: str
    rate_limited: bool = False
    switched: bool = False


@dataclass
class SupervisorCore:
    cfg: Config
    active: str = ""
    reason: str = "starting on the primary"
    switch_count: int = 0
    fallback_cycles: int = 0
    good_cycles: int = 0
    alive: dict = field(default_factory=dict)
    answers: dict = field(default_factory=dict)     # cycle -> source -> Answer
    measured: dict = field(default_factory=dict)    # cycle c -> applied command of c - 1
    decided: dict = field(default_factory=dict)     # cycle -> Forward (recent ones)
    refs: dict = field(default_factory=dict)        # cycle -> torque demand
    _ramping: bool = False
    _bad_torque: int = 0
    _bad_nox: int = 0
    _tripped: str = ""
    last_decided: int = -1
    last_judged: int = -1
    late_primary: dict = field(default_factory=dict)   # cycle -> the primary's answer, judged late

    def __post_init__(self):
        self.active = self.active or self.cfg.primary
        for s in self.sources:
            self.alive.setdefault(s, True)

    @property
    def sources(self) -> list[str]:
        return [self.cfg.primary] + ([self.cfg.fallback] if self.cfg.fallback else [])

    @property
    def on_fallback(self) -> bool:
        return self.active != self.cfg.primary

    # -- inputs ---------------------------------------------------------------------------
    def set_alive(self, source: str, alive: bool) -> bool:
        """Liveliness of a source's nodes; True when it changed."""
        if source not in self.alive or self.alive[source] == alive:
            return False
        self.alive[source] = alive
        return True

    def _answer(self, cycle: int, source: str) -> Answer:
        return self.answers.setdefault(int(cycle), {}).setdefault(source, Answer(source=source))

    def _slot(self, source: str, cycle: int) -> Answer | None:
        if source == self.cfg.primary and cycle in self.late_primary:
            return self.late_primary[cycle]
        if source in self.alive and cycle > self.last_decided:
            return self._answer(cycle, source)
        return None

    def offer_command(self, source: str, cycle: int, u: Command, msg_source: str = "") -> None:
        a = self._slot(source, cycle)
        if a is not None:
            if a.u is None:   # a re-sent answer to a re-sent measurement: the first stands
                a.u, a.source = tuple(float(v) for v in u), msg_source or source

    def offer_status(self, source: str, cycle: int, level: int, held: bool, reason: str) -> None:
        a = self._slot(source, cycle)
        if a is not None:
            if a.status_level is None:
                a.status_level, a.held, a.reason = int(level), bool(held), reason

    def offer_reference(self, cycle: int, torque_ref_nm: float) -> None:
        self.refs[int(cycle)] = float(torque_ref_nm)

    def offer_measurement(self, cycle: int, applied: Command, torque_nm: float,
                          nox_ppm: float) -> None:
        """Measurement k opens cycle k + 1; it also feeds the performance monitors."""
        c = int(cycle) + 1
        if c in self.measured or c <= self.last_decided:
            return
        self.measured[c] = tuple(float(v) for v in applied)
        ref = self.refs.pop(int(cycle), None)
        if self.cfg.torque_error_nm > 0 and ref is not None and cycle > 0:
            bad = not math.isfinite(torque_nm) or abs(torque_nm - ref) > self.cfg.torque_error_nm
            self._bad_torque = self._bad_torque + 1 if bad else 0
        if self.cfg.nox_ppm > 0 and cycle > 0:
            bad = not math.isfinite(nox_ppm) or nox_ppm > self.cfg.nox_ppm
            self._bad_nox = self._bad_nox + 1 if bad else 0
        n = self.cfg.monitor_cycles
        if not self.on_fallback and not self._tripped:
            if self._bad_torque >= n:
                self._tripped = (f"torque error above {self.cfg.torque_error_nm:g} N m for "
                                 f"{n} cycles")
            elif self._bad_nox >= n:
                self._tripped = f"NOx above {self.cfg.nox_ppm:g} ppm for {n} cycles"

    # -- judging the primary while on the fallback ---------------------------------------
    def _judge(self, cycle: int, why: str) -> None:
        if cycle <= self.last_judged:
            return
        self.last_judged = cycle
        self.good_cycles = 0 if why else self.good_cycles + 1

    def judge_late(self, cycle: int, on_time: bool) -> None:
        """A cycle decided on the fallback before the primary answered: judge the primary's
        answer once it is complete (`on_time`: before the cutoff), or as late once the cutoff
        passed without it."""
        a = self.late_primary.get(cycle)
        if a is None or not (a.complete or not on_time):
            return
        del self.late_primary[cycle]
        if self.on_fallback:
            self._judge(cycle, a.invalid_why() if on_time and a.complete else "late")

    @property
    def _eager(self) -> bool:
        """On the fallback in real time, with no hand-back due yet: do not wait for the primary."""
        return (self.cfg.eager_fallback and self.on_fallback
                and self.good_cycles < self.cfg.hand_back_cycles - 1)

    # -- deciding -------------------------------------------------------------------------
    def _primary_will_do(self, cycle: int) -> bool:
        """On the primary, untripped, and its answer for `cycle` is here and valid."""
        p = self.answers.get(cycle, {}).get(self.cfg.primary, Answer())
        return (not self.on_fallback and not self._tripped and self.alive[self.cfg.primary]
                and p.complete and not p.invalid_why())

    def _needs(self, cycle: int) -> list[str]:
        """Sources whose answer for `cycle` the decision waits for."""
        p, f = self.cfg.primary, self.cfg.fallback
        need = [p] if self.alive[p] else []
        if f and self.alive[f] and not self._primary_will_do(cycle):
            need.append(f)
        return need

    def waiting_for(self, cycle: int) -> list[str]:
        answers = self.answers.get(cycle, {})
        return [s for s in self._needs(cycle) if not answers.get(s, Answer()).complete]

    def ready(self, cycle: int, cutoff: bool = False) -> bool:
        """Whether `cycle` can be decided now. `cutoff` (real time: the margin before the
        deadline has come): as soon as any live source has answered; with none, the cycle stays
        open and the first answer is forwarded late (the plant counts the miss)."""
        if cycle in self.decided or cycle not in self.measured:
            return False
        if self._primary_will_do(cycle):
            return True    # the usual case: forward the primary at once
        answers = self.answers.get(cycle, {})
        if not any(self.alive.values()):
            return True
        f = self.cfg.fallback
        if self._eager and self.alive[f] and answers.get(f, Answer()).complete:
            return True
        if cutoff:
            return any(a.complete for s, a in answers.items() if self.alive.get(s))
        return not self.waiting_for(cycle)

    def decide(self, cycle: int, cutoff: bool = False) -> Forward:
        """The command for `cycle` (`cutoff`: real time, the margin before the deadline came)."""
        if cycle in self.decided:
            return self.decided[cycle]
        p, f = self.cfg.primary, self.cfg.fallback
        answers = self.answers.get(cycle, {})
        p_ans, f_ans = answers.get(p, Answer(source=p)), answers.get(f, Answer(source=f))
        p_why = self._source_why(p, p_ans, cutoff)
        f_why = self._source_why(f, f_ans, cutoff) if f else "no fallback"
        previous = self.active
        if self.on_fallback:
            if self.cfg.eager_fallback and not p_ans.complete and self.alive[p] and not cutoff:
                self.late_primary[cycle] = p_ans       # judged when it comes, or at the cutoff
            else:
                self._judge(cycle, p_why)
            if self.good_cycles >= self.cfg.hand_back_cycles and not p_why:
                self.active, self.reason = p, (f"primary back: {self.good_cycles} good "
                                               "answers in a row")
            elif f_why and not p_why:
                self.active, self.reason = p, f"fallback unusable ({f_why}): primary"
        else:
            why = self._tripped or p_why
            if why and not f_why:
                self.active, self.reason = f, f"primary {p}: {why}"
            elif not why:
                self.reason = "primary"
        switched = self.active != previous
        if switched:
            self.switch_count += 1
            self.good_cycles = 0
            self._ramping = True
            self._tripped = ""
            self._bad_torque = self._bad_nox = 0
        ans = answers.get(self.active, Answer(source=self.active))
        active_why = p_why if self.active == p else f_why
        u, level, reason = ans.u, (Level.OK if self.active == p else Level.WARN), self.reason
        if active_why:
            # neither source has a usable answer: forward the active one's own command as it
            # is (the plant clamps or rejects it and holds, as without a supervisor); with no
            # answer from any live source, nothing: no source alive ends the run in the plant's
            # safe state
            why = f"no usable answer ({p}: {p_why}; {f or 'fallback'}: {f_why})"
            if ans.u is None:
                other = next((a for a in answers.values() if a.u is not None), None)
                ans = other or ans
            if ans.u is not None:
                u, level = ans.u, Level.ERROR
                reason = f"{why}: forwarding {ans.source}'s own command"
            else:
                u, level = None, Level.ERROR
                reason = why if any(self.alive.values()) else f"no live source: {why}"
        limited = False
        if u is not None and self._ramping:
            u, limited = self._rate_limit(cycle, u)
            self._ramping = limited
        if self.on_fallback and u is not None:
            self.fallback_cycles += 1
        out = Forward(cycle, u, ans.source or self.active, level, reason, limited, switched)
        self.decided[cycle] = out
        self.last_decided = max(self.last_decided, cycle)
        self._forget(cycle)
        return out

    def _source_why(self, source: str, ans: Answer, cutoff: bool) -> str:
        if not self.alive.get(source, False):
            return "not alive"
        if not ans.complete and cutoff:
            return "late"
        return ans.invalid_why()

    def _rate_limit(self, cycle: int, u: Command) -> tuple[Command, bool]:
        last = self.measured.get(cycle)
        if last is None:
            return u, False
        out, limited = [], False
        for v, prev, rate in zip(u, last, self.cfg.max_rate):
            step = min(max(v - prev, -rate), rate)
            limited = limited or step != v - prev
            out.append(prev + step if step != v - prev else v)
        return (out[0], out[1], out[2]), limited

    def _forget(self, cycle: int) -> None:
        for d in (self.answers, self.measured):
            for c in [c for c in d if c <= cycle]:
                del d[c]
        for c in [c for c in self.decided if c < cycle - 64]:
            del self.decided[c]
        for c in [c for c in self.refs if c < cycle - 64]:
            del self.refs[c]
        for c in [c for c in self.late_primary if c < cycle - 64]:
            del self.late_primary[c]


class DeadlineEstimate:
    """Real time: when the supervisor must decide cycle c, from the plant's measurements alone.

    The plant's deadline for cycle c is t0 + (sim time of c) / rtf + one period on its clock,
    its schedule set just after it published the first measurement (and again after a stall of
    its own). Every later measurement goes out after the step's compute, so the earliest arrival
    tells t0 best: a later one is compute or the supervisor's own delay. When the last `window`
    arrivals all lie more than half a period after t0, the plant restarted its schedule later,
    and t0 follows. The supervisor decides `margin` of a period before the deadline."""

    def __init__(self, real_time_factor: float, margin: float, window: int = 8):
        self.rtf, self.margin = real_time_factor, margin
        self.t0 = math.inf
        self.recent: deque[float] = deque(maxlen=window)

    def cutoff(self, arrived: float, stamp_s: float, speed_rpm: float) -> float:
        """The decision time of the cycle after the measurement stamped `stamp_s` (sim time)
        that arrived at monotonic time `arrived`; `speed_rpm` is that cycle's speed."""
        period = cycle_period_s(SPEED_RPM.clamp(speed_rpm)) / self.rtf
        offset = arrived - stamp_s / self.rtf
        self.recent.append(offset)
        if offset < self.t0:
            self.t0 = offset
        elif len(self.recent) == self.recent.maxlen and min(self.recent) > self.t0 + 0.5 * period:
            self.t0 = min(self.recent)     # the plant restarted its schedule later
        deadline = self.t0 + stamp_s / self.rtf + period
        return deadline - period * self.margin
