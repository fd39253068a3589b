"""`engine-mpc run`'s stall rule: a run whose cycle stops advancing is stopped after
--stall-timeout, once; a run that advances, or that no supervisor reports on, is left alone."""
import io
import time
from types import SimpleNamespace

from engine_mpc.runner import _Progress


def status(k):
    return SimpleNamespace(cycle=k)


def watch(stall_s, feed, seconds):
    stalls = []
    p = _Progress("paper_1500_ecu", 1000, io.StringIO(), stall_s,
                  lambda: stalls.append(p.last_k)).start()
    t_end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < t_end:
        k = feed(p, k)
        time.sleep(0.05)
    p.stop()
    return stalls


def test_a_cycle_that_stops_advancing_stops_the_run_once():
    def feed(p, k):
        if k < 5:        # five cycles, then the graph hangs
            p._on(status(k + 1))
            return k + 1
        p._on(status(5))          # the same cycle again is no progress
        return k
    assert watch(0.5, feed, 2.5) == [5]


def test_a_run_that_advances_is_never_stopped():
    def feed(p, k):
        p._on(status(k + 1))
        return k + 1
    # a status every 0.05 s against a 1.5 s bound: a loaded machine does not stall a thread so
    assert watch(1.5, feed, 2.5) == []


def test_no_status_heard_is_not_a_stall_and_zero_turns_the_rule_off():
    assert watch(0.3, lambda p, k: k, 1.2) == []            # no supervisor in the graph
    stalls = watch(0.0, lambda p, k: (p._on(status(3)), k)[1], 1.0)
    assert stalls == []


def test_the_stall_watch_judges_from_the_first_cycle_heard_and_once():
    from engine_common.lockstep import StallWatch
    w = StallWatch(10.0)
    assert not w.stalled(1000.0)                 # nothing heard: start-up is not its to judge
    w.saw(0, 0.0)
    w.saw(7, 5.0)
    w.saw(7, 14.0)                               # a re-sent measurement is no progress
    assert not w.stalled(15.0)
    assert w.stalled(15.1)
    assert not w.stalled(30.0)                   # said once
    w2 = StallWatch(10.0)
    w2.saw(1, 0.0)
    w2.saw(2, 9.0)
    assert not w2.stalled(18.0)
