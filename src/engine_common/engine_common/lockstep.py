"""The lockstep protocol's pure logic (docs/design.md, "Lockstep protocol"), shared by every node.

No rclpy here: the join of per-cycle inputs, the reply cache that answers re-sent inputs, and the
silence watchdog are plain objects that unit tests drive directly. `engine_common.graph` wires them
to topics.
"""
from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from typing import Any, Mapping


@dataclass
class JoinResult:
    """What a node should do after an input arrived.

    action: "compute" (every input for `cycle` is here, first time), "repeat" (a duplicate of an
    input already answered: publish `output` again), "wait" (inputs still `missing`) or "stale"
    (older than anything still tracked; ignore).
    """

    action: str
    cycle: int
    inputs: dict[str, Any] = field(default_factory=dict)
    output: Any = None
    missing: tuple[str, ...] = ()


class LockstepJoin:
    """Joins named input streams by output cycle and answers duplicates from a cache.

    `streams` maps a stream name to its offset: an input message of cycle k on that stream belongs
    to output cycle k + offset (a controller's measurement k feeds command k+1: offset 1; its
    reference k+1 feeds command k+1: offset 0).
    """

    def __init__(self, streams: Mapping[str, int], cache_size: int = 256):
        if not streams:
            raise ValueError("a lockstep join needs at least one input stream")
        self.streams = dict(streams)
        self.cache_size = cache_size
        self._pending: dict[int, dict[str, Any]] = {}
        self._answered: OrderedDict[int, Any] = OrderedDict()

    @property
    def last_answered(self) -> int | None:
        return next(reversed(self._answered)) if self._answered else None

    def offer(self, stream: str, cycle: int, msg: Any) -> JoinResult:
        if stream not in self.streams:
            raise KeyError(f"unknown lockstep stream '{stream}'")
        out_cycle = int(cycle) + self.streams[stream]
        if out_cycle in self._answered:
            return JoinResult("repeat", out_cycle, output=self._answered[out_cycle])
        oldest = next(iter(self._answered)) if self._answered else None
        if oldest is not None and out_cycle < oldest:
            return JoinResult("stale", out_cycle)
        slot = self._pending.setdefault(out_cycle, {})
        slot[stream] = msg  # a re-sent input replaces the earlier copy
        missing = tuple(s for s in self.streams if s not in slot)
        if missing:
            return JoinResult("wait", out_cycle, missing=missing)
        return JoinResult("compute", out_cycle, inputs=dict(slot))

    def answered(self, cycle: int, output: Any) -> None:
        """Record the output for `cycle` so that duplicates of its inputs get the same answer."""
        self._answered[cycle] = output
        self._pending.pop(cycle, None)
        for c in [c for c in self._pending if c < cycle]:
            del self._pending[c]
        while len(self._answered) > self.cache_size:
            self._answered.popitem(last=False)

    def missing(self, cycle: int) -> tuple[str, ...]:
        slot = self._pending.get(cycle, {})
        return tuple(s for s in self.streams if s not in slot)

    def reset(self) -> None:
        self._pending.clear()
        self._answered.clear()


@dataclass
class WatchdogEvent:
    resend: bool = False     # re-send the last output (lost-message recovery)
    stall: bool = False      # log a stall warning naming what is awaited
    timeout: bool = False    # give up waiting for this cycle (only with a finite timeout)
    waited_s: float = 0.0


class SilenceWatchdog:
    """Times the silence while a node waits for the inputs of one cycle.

    After `resend_s` of silence (and every `resend_s` after) it asks for a re-send; every
    `stall_warn_s` it asks for a stall warning; with `timeout_s` > 0 it declares a timeout once.
    Time is passed in, so tests need no clock.
    """

    def __init__(self, resend_s: float = 1.0, stall_warn_s: float = 5.0, timeout_s: float = 0.0):
        if resend_s <= 0 or stall_warn_s <= 0 or timeout_s < 0:
            raise ValueError("watchdog periods must be positive (timeout 0 means none)")
        self.resend_s, self.stall_warn_s, self.timeout_s = resend_s, stall_warn_s, timeout_s
        self._t0: float | None = None
        self._next_resend = self._next_stall = 0.0
        self._timed_out = False

    def arm(self, now: float) -> None:
        self._t0 = now
        self._next_resend = now + self.resend_s
        self._next_stall = now + self.stall_warn_s
        self._timed_out = False

    def disarm(self) -> None:
        self._t0 = None

    @property
    def armed(self) -> bool:
        return self._t0 is not None

    def poll(self, now: float) -> WatchdogEvent:
        ev = WatchdogEvent()
        if self._t0 is None:
            return ev
        ev.waited_s = now - self._t0
        if now >= self._next_resend:
            ev.resend = True
            self._next_resend = now + self.resend_s
        if now >= self._next_stall:
            ev.stall = True
            self._next_stall = now + self.stall_warn_s
        if self.timeout_s > 0 and not self._timed_out and ev.waited_s >= self.timeout_s:
            ev.timeout = True
            self._timed_out = True
        return ev


# The recorder acknowledges every RECORDER_ACK_EVERY-th measurement it wrote (and its first);
# the plant runs at most RECORDER_WINDOW cycles ahead of the last acknowledgement. An
# acknowledgement per cycle put the recorder on the loop's critical path in about a fifth of
# the cycles and cost a message per cycle; a window of a few cycles keeps the recorder a
# participant (it can never fall further behind than the window, far inside its queue) without
# the loop waiting on it.
RECORDER_ACK_EVERY = 4
RECORDER_WINDOW = 2 * RECORDER_ACK_EVERY


class RecorderGate:
    """In lockstep the recorder is a participant: the plant steps cycle k+1 only once the
    recorder has written measurement k - `window`, so it never falls behind a faster graph by
    more than the window (its readers would overflow and the bag lose cycles).

    A recorder that loses liveliness mid-run (killed or stalled: its acknowledgement writer
    stopped asserting) holds the run for `wait_s`, long enough for a respawned one to continue
    the bag (BagWriter's session) and take what it missed from the writers' kept history
    (qos.LOCKSTEP_KEPT): nothing is lost. Past `wait_s` the run goes on without it, and the bag
    misses what comes meanwhile. A graph with no recorder is held by nothing."""

    def __init__(self, window: int = RECORDER_WINDOW, wait_s: float = 0.0):
        if window < 0:
            raise ValueError("the recorder window must be >= 0")
        if wait_s < 0:
            raise ValueError("the recorder wait must be >= 0 s")
        self.window = window
        self.wait_s = wait_s
        self.recorded = -1          # last measurement cycle acknowledged
        self.alive = False
        self.lost_at: float | None = None   # when a recorder that was alive lost liveliness

    def acknowledge(self, cycle: int) -> None:
        self.recorded = max(self.recorded, int(cycle))

    def set_alive(self, alive: bool, now: float) -> None:
        if alive:
            self.lost_at = None
        elif self.alive:
            self.lost_at = now
        self.alive = alive

    def waiting(self, now: float) -> bool:
        """Is the run held for a recorder that lost liveliness (not yet past `wait_s`)?"""
        return self.lost_at is not None and now - self.lost_at < self.wait_s

    def open_for(self, next_cycle: int, now: float = 0.0) -> bool:
        """May the plant step `next_cycle` (its measurement `next_cycle - 1` was published)?"""
        if self.alive:
            return self.recorded >= next_cycle - 1 - self.window
        return not self.waiting(now)


class AckCadence:
    """When the recorder acknowledges a measurement it wrote: its first, then whenever
    `every` cycles have passed since the last acknowledgement (RecorderGate's window must be
    at least `every`, or the plant would wait for an acknowledgement that never comes)."""

    def __init__(self, every: int = RECORDER_ACK_EVERY):
        if every < 1:
            raise ValueError("acknowledge at least every cycle")
        self.every = every
        self.last: int | None = None

    def due(self, cycle: int) -> bool:
        if self.last is None or cycle - self.last >= self.every:
            self.last = int(cycle)
            return True
        return False


class CycleGaps:
    """Cycles a listener missed: the gaps in the cycle numbers it heard, after the first one
    (a recorder started mid-run misses nothing before it). In real time nothing waits for the
    recorder, so what a stalled one misses beyond its queue is counted here and said."""

    def __init__(self):
        self.last: int | None = None
        self.missed = 0
        self.ranges: list[tuple[int, int]] = []   # (first, last) cycle of each gap

    def heard(self, cycle: int) -> None:
        cycle = int(cycle)
        if self.last is not None and cycle > self.last + 1:
            self.missed += cycle - self.last - 1
            self.ranges.append((self.last + 1, cycle - 1))
        if self.last is None or cycle > self.last:
            self.last = cycle

    def describe(self, most: int = 5) -> str:
        text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in self.ranges[:most])
        return text + (", ..." if len(self.ranges) > most else "")


def missing_nodes(expected: list[str], ready: Mapping[str, bool]) -> list[str]:
    """Expected node names (with or without a leading '/') not yet announced ready."""
    have = {n.lstrip("/") for n, ok in ready.items() if ok}
    return [n for n in expected if n.lstrip("/") not in have]


def missing_roles(expected: list[str], ready: Mapping[str, bool],
                  roles: Mapping[str, str]) -> list[str]:
    """Roles of the graph (a role listed twice needs two nodes) not yet announced by enough ready
    nodes; a graph declares what it is made of, not what its nodes are called."""
    short = Counter(expected) - Counter(roles.get(n, "") for n, ok in ready.items() if ok)
    return list(short.elements())


class LogBudget:
    """Which occurrences of a repeated event to log: the first `first`, then every `every`th
    (each one is still counted): a run with thousands of misses must not drown its log."""

    def __init__(self, first: int = 10, every: int = 100):
        self.first, self.every, self.count = first, every, 0

    def hit(self) -> bool:
        self.count += 1
        return self.count <= self.first or self.count % self.every == 0


# A lockstep cycle takes milliseconds and a tool hears of the cycle at least once a second: this
# long without a new cycle is a graph that hangs (a node deadlocked, or stopped), not a slow one.
STALL_S = 120.0


class StallWatch:
    """A tool's judgement that a running graph hangs: no new cycle for `stall_s` seconds after
    the first one heard (start-up is the plant's to time out; 0 turns it off). `stalled` is true
    once, at the first check past the bound."""

    def __init__(self, stall_s: float = STALL_S):
        self.stall_s = stall_s
        self.cycle: int | None = None
        self.since = 0.0
        self.fired = False

    def saw(self, cycle: int, now: float) -> None:
        if self.cycle is None or cycle > self.cycle:
            self.cycle, self.since = cycle, now

    def stalled(self, now: float) -> bool:
        if self.fired or self.stall_s <= 0 or self.cycle is None:
            return False
        self.fired = now - self.since > self.stall_s
        return self.fired
