"""A run's outcome: one definition, for the plant that reports it, `engine-mpc run` that exits on
it and `compare` that refuses what is not a clean run (docs/reliability.md).

- done: the final reference was reached with nothing held, rejected, missed or taken over;
- degraded: it was reached, but some cycles ran on a fallback, a held or a rejected command,
  or a deadline was missed (the counts say which);
- aborted: the run ended before its final reference (the reason says why);
- running: not over (a bag that ends there lost its end: the plant was killed).
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Outcome(StrEnum):
    """RunStatus.outcome's values (a string on the wire: a StrEnum is its value)."""
    RUNNING = "running"
    DONE = "done"
    DEGRADED = "degraded"
    ABORTED = "aborted"


RUNNING, DONE, DEGRADED, ABORTED = Outcome
OUTCOMES = tuple(Outcome)
FINAL_REASON = "final reference reached"   # the plant's reason of a run that reached its end


@dataclass(frozen=True)
class Counts:
    fallback_cycles: int = 0
    misses: int = 0
    rejected: int = 0
    overruns: int = 0
    reproducible: bool = True

    def degradations(self) -> list[str]:
        out = [f"{n} {what}" for n, what in ((self.fallback_cycles, "fallback cycles"),
                                              (self.misses, "deadline misses"),
                                              (self.rejected, "rejected commands"),
                                              (self.overruns, "plant overruns")) if n]
        if not self.reproducible and not self.misses:
            out.append("not reproducible")
        return out


def final_outcome(reached_end: bool, counts: Counts) -> str:
    """The outcome of a run that is over."""
    if not reached_end:
        return ABORTED
    return DEGRADED if counts.degradations() else DONE


def describe(outcome: str, reason: str, counts: Counts) -> str:
    """One line: the outcome, with its counts or its reason."""
    if outcome == DEGRADED:
        return f"degraded ({', '.join(counts.degradations())})"
    if outcome == ABORTED:
        return f"aborted ({reason})"
    return outcome


def of_status(status) -> tuple[str, str]:
    """(outcome, one-line description) of a RunStatus message, of any version: older ones
    (without `outcome`) are judged by their done flag, reason and counts; None (no status
    recorded) and a status still running say the run's end was lost."""
    if status is None:
        return ABORTED, "aborted (no run status recorded)"
    counts = Counts(int(getattr(status, "fallback_cycles", 0)), int(status.misses),
                    int(status.rejected), int(getattr(status, "overruns", 0)),
                    bool(status.reproducible))
    outcome = getattr(status, "outcome", "") or ""
    if not outcome:
        outcome = RUNNING if not status.done else final_outcome(status.reason == FINAL_REASON,
                                                                counts)
    if outcome == RUNNING:
        return RUNNING, (f"the record ends with the run still running at cycle {status.cycle} "
                         "(its end was lost: the plant was killed?)")
    return outcome, describe(outcome, status.reason, counts)
