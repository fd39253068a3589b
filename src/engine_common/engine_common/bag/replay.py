"""Replay of a recorded closed-loop run into a controller, the pure part (no rclpy nodes):
what a bag must hold to be replayed, the order the inputs are fed in, and the report that
compares the replayed commands with the recorded ones (docs/replay.md).

A recorded run holds, per cycle k, the plant's measurement k and the reference k+1 that the
controller answered with command k+1. A replay feeds exactly those, one cycle at a time in
lockstep, and collects the controller's new answers; an unchanged controller gives the same
commands, so a difference is a change of behaviour, cycle by cycle.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .. import topics
from ..msgs import command_values
from .errors import BagError
from .reader import BagReader

ACTUATORS = (("fq_mg", "FQ", "mg"), ("soi_cad_atdc", "SOI", "CAD aTDC"), ("vgt_pct", "VGT", "%"))


class ReplayError(BagError):
    """A bag that cannot be replayed into the controller asked for; the message says why."""


@dataclass
class ReplayInputs:
    """The recorded inputs of a run and the commands a controller answered them with.

    cycles: the command cycles to replay, in order (c answers measurement c-1 and reference c);
    measurements / references: the recorded messages by cycle (installed message types);
    recorded: the recorded command of each cycle, (FQ, SOI, VGT); source: the topic they came
    from (the controller's own command topic, or /engine/command filtered by source).
    """

    bag: str
    controller: str
    cycles: list[int]
    measurements: dict[int, object]
    references: dict[int, object]
    recorded: dict[int, tuple[float, float, float]]
    source: str
    profile: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def final(self) -> int:
        return self.cycles[-1]


def _command_tuple(msg) -> tuple[float, float, float]:
    return tuple(float(v) for v in command_values(msg))


def load_inputs(path: str | Path, controller: str, preview: int = 0,
                cycles: int = 0) -> ReplayInputs:
    """Read and check what a replay of `controller` needs from the bag at `path`.

    preview: the cycles of reference preview the controller uses beyond k+1 (the bag's
    references must carry at least that many); cycles: replay only the first this many command
    cycles (0: all). Raises ReplayError (a BagError) with one line saying what is wrong.
    """
    reader = BagReader(path)   # BagError: missing, not a bag, not MCAP
    name = Path(path).name
    if not reader.complete:
        raise ReplayError(f"bag '{path}' was cut off (its writer was killed): "
                          f"`engine-mpc bag reindex {path}` repairs it, then replay")
    need = [topics.MEASUREMENT, topics.REFERENCE]
    missing = [t for t in need if t not in reader.topics or not reader.topics[t].message_count]
    if missing:
        raise ReplayError(f"bag '{path}' has no {' and no '.join(missing)}: it is not the record "
                          f"of a closed-loop run (it holds {', '.join(sorted(reader.topics)) or 'nothing'})")
    own = topics.controller_command(controller)
    if own in reader.topics and reader.topics[own].message_count:
        recorded = {c: _command_tuple(m) for c, m in reader.by_cycle(own).items()}
        source = own
    else:
        recorded, sources = {}, {}
        if topics.COMMAND in reader.topics:
            for m in reader.messages([topics.COMMAND]):
                sources[m.msg.source] = sources.get(m.msg.source, 0) + 1
                if m.msg.source == controller:
                    recorded.setdefault(int(m.msg.cycle), _command_tuple(m.msg))
        if not recorded:
            others = sorted({t.split("/")[2] for t in reader.topics
                             if t.startswith("/controller/") and t.endswith("/command")}
                            | {s for s in sources if s and s != "supervisor"})
            raise ReplayError(f"bag '{path}' holds no command of controller '{controller}' "
                              f"(commands in it come from: {', '.join(others) or 'nobody'}); "
                              f"replay it with --controller {others[0]}" if others else
                              f"bag '{path}' holds no command of controller '{controller}'")
        source = topics.COMMAND
    meas = reader.by_cycle(topics.MEASUREMENT)
    refs = reader.by_cycle(topics.REFERENCE)
    answerable = sorted(c for c in recorded if c - 1 in meas and c in refs)
    if not answerable:
        raise ReplayError(f"bag '{path}': no recorded command of '{controller}' has its "
                          "measurement and reference in the bag")
    first = answerable[0]
    want = [c for c in range(first, max(answerable) + 1)]
    gaps = [c for c in want if c - 1 not in meas or c not in refs]
    if gaps:
        c = gaps[0]
        what = f"measurement {c - 1}" if c - 1 not in meas else f"reference {c}"
        raise ReplayError(f"bag '{path}' lost {what} (of {len(gaps)} incomplete cycle(s)): a "
                          "lockstep replay needs every cycle's inputs")
    if cycles > 0:
        want = want[:cycles]
    have = min(len(refs[c].torque_ref_preview_nm) for c in want)
    if have < preview:
        raise ReplayError(f"controller '{controller}' needs {preview} cycles of reference preview; "
                          f"the references in bag '{path}' carry {have}: the run was recorded "
                          "for another controller")
    notes = []
    if first != 1:
        notes.append(f"the bag starts at cycle {first - 1}: the controller starts fresh there, so "
                     "its first cycles may differ until its state has converged")
    missing_cmds = [c for c in want if c not in recorded]
    if missing_cmds:
        notes.append(f"{len(missing_cmds)} cycle(s) have no recorded command to compare with "
                     f"(first: {missing_cmds[0]})")
    return ReplayInputs(str(path), controller, want, {c - 1: meas[c - 1] for c in want},
                        {c: refs[c] for c in want}, recorded, source,
                        profile=str(getattr(refs[want[0]], "profile", "")) or name, notes=notes)


class Feed:
    """The lockstep order of a replay: cycle c is fed (measurement c-1, reference c) once
    command c-1 has come back; `answered(cycle, command)` returns True when it moved on."""

    def __init__(self, cycles: list[int]):
        if not cycles:
            raise ValueError("nothing to replay")
        self.cycles = list(cycles)
        self.index = 0
        self.answers: dict[int, tuple[float, float, float]] = {}

    @property
    def done(self) -> bool:
        return self.index >= len(self.cycles)

    @property
    def current(self) -> int | None:
        return None if self.done else self.cycles[self.index]

    def answered(self, cycle: int, command: tuple[float, float, float]) -> bool:
        if self.done or int(cycle) != self.current:
            return False     # a repeat of an earlier answer, or not asked for
        self.answers[int(cycle)] = tuple(float(v) for v in command)
        self.index += 1
        return True


@dataclass
class ActuatorDiff:
    name: str
    label: str
    unit: str
    max_abs: float
    mean_abs: float
    max_at: int | None
    first_over: int | None     # first cycle beyond the tolerance


@dataclass
class ReplayReport:
    bag: str
    controller: str
    tol: float
    cycles: int                 # compared (both a recorded and a replayed command)
    first_cycle: int
    last_cycle: int
    actuators: list[ActuatorDiff]
    differing: list[int]        # cycles where any actuator differs beyond tol
    unanswered: list[int]       # cycles the controller never answered in the replay
    unrecorded: list[int]       # cycles with no recorded command
    notes: list[str] = field(default_factory=list)
    changes: dict = field(default_factory=dict)   # what was changed for the replay (--set ...)
    # the numerics fingerprints (engine_common.numerics): recorded, now, what differs
    numerics: dict = field(default_factory=dict)

    @property
    def first_differing(self) -> int | None:
        firsts = [c for c in (self.differing[:1] + self.unanswered[:1]) if c is not None]
        return min(firsts) if firsts else None

    @property
    def ok(self) -> bool:
        return not self.differing and not self.unanswered and self.cycles > 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(ok=self.ok, first_differing=self.first_differing,
                 differing=ranges(self.differing), unanswered=ranges(self.unanswered),
                 unrecorded=ranges(self.unrecorded), differing_count=len(self.differing),
                 unanswered_count=len(self.unanswered))
        return d

    def summary(self) -> str:
        return (f"replay of {self.controller} on '{self.bag}': {self.cycles} cycles "
                f"({self.first_cycle}..{self.last_cycle}) compared, tolerance {self.tol:g}: "
                + self.verdict())

    def verdict(self) -> str:
        if self.ok:
            return "every command matches"
        parts = []
        if self.differing:
            parts.append(f"{len(self.differing)} cycle(s) differ, the first at cycle "
                         f"{self.differing[0]}")
        if self.unanswered:
            parts.append(f"{len(self.unanswered)} cycle(s) unanswered, the first at cycle "
                         f"{self.unanswered[0]}")
        if not self.cycles:
            parts.append("nothing compared")
        return "; ".join(parts)

    def markdown(self) -> str:
        lines = [f"# Replay of `{self.controller}` on `{self.bag}`", "",
                 f"- {self.summary()}"]
        if self.changes:
            lines.append("- changed for this replay: " + ", ".join(
                f"`{k}={v}`" for k, v in self.changes.items()))
        lines += [f"- note: {n}" for n in self.notes]
        lines += ["", "| actuator | max abs. difference | at cycle | mean abs. difference | "
                      f"first cycle beyond {self.tol:g} |", "|---|---|---|---|---|"]
        for a in self.actuators:
            lines.append(f"| {a.label} [{a.unit}] | {a.max_abs:.3g} | "
                         f"{'' if a.max_at is None else a.max_at} | {a.mean_abs:.3g} | "
                         f"{'none' if a.first_over is None else a.first_over} |")
        if self.differing:
            lines += ["", f"Cycles that differ: {ranges(self.differing)}"]
        if self.unanswered:
            lines += ["", f"Cycles not answered: {ranges(self.unanswered)}"]
        return "\n".join(lines) + "\n"


def ranges(cycles: list[int]) -> str:
    """[1, 2, 3, 7, 9, 10] -> '1-3, 7, 9-10'."""
    out, start, prev = [], None, None
    for c in sorted(cycles):
        if start is None:
            start = prev = c
        elif c == prev + 1:
            prev = c
        else:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = c
    if start is not None:
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(out)


def compare_commands(inputs: ReplayInputs, replayed: dict[int, tuple[float, float, float]],
                     tol: float) -> ReplayReport:
    """Per actuator the largest and mean absolute difference, the first cycle beyond `tol`, and
    the cycles that differ. A non-finite replayed value differs from any recorded one."""
    if not (tol >= 0 and math.isfinite(tol)):
        raise ValueError(f"the tolerance must be a finite number >= 0, got {tol}")
    both = [c for c in inputs.cycles if c in inputs.recorded and c in replayed]
    unanswered = [c for c in inputs.cycles if c not in replayed]
    unrecorded = [c for c in inputs.cycles if c not in inputs.recorded]
    diffs = []
    over: set[int] = set()
    for i, (name, label, unit) in enumerate(ACTUATORS):
        d = {}
        for c in both:
            a, b = inputs.recorded[c][i], replayed[c][i]
            d[c] = abs(a - b) if math.isfinite(b) and math.isfinite(a) else math.inf
        worst = max(d, key=d.get) if d else None
        beyond = [c for c in both if d[c] > tol]
        over.update(beyond)
        top = d[worst] if d else 0.0
        diffs.append(ActuatorDiff(name, label, unit, top, sum(d.values()) / len(d) if d else 0.0,
                                  worst if top > 0 else None, beyond[0] if beyond else None))
    return ReplayReport(inputs.bag, inputs.controller, tol, len(both), inputs.cycles[0],
                        inputs.cycles[-1], diffs, sorted(over), unanswered, unrecorded,
                        list(inputs.notes))
