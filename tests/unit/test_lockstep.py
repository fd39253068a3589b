"""The lockstep protocol's pure logic: joins by cycle, duplicate answers, watchdog timing."""
import pytest

from engine_common.lockstep import LockstepJoin, SilenceWatchdog, missing_nodes


def test_controller_join_waits_for_both_inputs_in_any_order():
    j = LockstepJoin({"measurement": 1, "reference": 0})
    r = j.offer("reference", 5, "ref5")
    assert (r.action, r.cycle, r.missing) == ("wait", 5, ("measurement",))
    r = j.offer("measurement", 4, "meas4")
    assert r.action == "compute" and r.cycle == 5
    assert r.inputs == {"measurement": "meas4", "reference": "ref5"}
    j.answered(5, "cmd5")
    # the other order for the next cycle
    assert j.offer("measurement", 5, "meas5").action == "wait"
    assert j.offer("reference", 6, "ref6").action == "compute"


def test_duplicate_input_is_answered_from_cache():
    j = LockstepJoin({"measurement": 1})
    assert j.offer("measurement", 0, "m0").action == "compute"
    j.answered(1, "ref1")
    r = j.offer("measurement", 0, "m0 again")
    assert (r.action, r.output) == ("repeat", "ref1")


def test_cache_is_bounded_and_old_inputs_are_stale():
    j = LockstepJoin({"measurement": 1}, cache_size=3)
    for k in range(10):
        j.offer("measurement", k, k)
        j.answered(k + 1, f"out{k + 1}")
    assert j.offer("measurement", 1, 1).action == "stale"
    assert j.offer("measurement", 9, 9).action == "repeat"
    assert j.last_answered == 10


def test_answering_drops_older_pending_inputs():
    j = LockstepJoin({"a": 0, "b": 0})
    j.offer("a", 3, "a3")
    j.offer("a", 4, "a4")
    j.offer("b", 4, "b4")
    j.answered(4, "o4")
    assert j.missing(3) == ("a", "b")


def test_unknown_stream_is_an_error():
    with pytest.raises(KeyError):
        LockstepJoin({"a": 0}).offer("b", 0, None)
    with pytest.raises(ValueError):
        LockstepJoin({})


def test_watchdog_resend_stall_and_timeout():
    w = SilenceWatchdog(resend_s=1.0, stall_warn_s=3.0, timeout_s=5.0)
    assert not w.poll(0.0).resend          # not armed
    w.arm(10.0)
    assert not w.poll(10.5).resend
    ev = w.poll(11.0)
    assert ev.resend and not ev.stall and not ev.timeout
    assert not w.poll(11.5).resend          # next re-send one period later
    assert w.poll(12.0).resend
    assert w.poll(13.0).stall
    ev = w.poll(15.0)
    assert ev.timeout and ev.waited_s == pytest.approx(5.0)
    assert not w.poll(16.0).timeout         # declared once
    w.arm(20.0)
    assert not w.poll(20.9).resend


def test_watchdog_without_timeout_never_times_out():
    w = SilenceWatchdog(timeout_s=0.0)
    w.arm(0.0)
    assert not any(w.poll(t).timeout for t in range(0, 10_000, 100))
    with pytest.raises(ValueError):
        SilenceWatchdog(resend_s=0.0)


def test_missing_nodes_ignores_leading_slash_and_unready():
    ready = {"/reference_node": True, "/nmpc_node": False}
    assert missing_nodes(["reference_node", "/nmpc_node", "ecu"], ready) == ["/nmpc_node", "ecu"]


def test_cycle_gaps_count_what_a_listener_missed_after_its_first_cycle():
    from engine_common.lockstep import CycleGaps
    g = CycleGaps()
    for c in [7, 8, 9, 9, 12, 11, 13, 20]:    # joined at 7, a repeat, a late one
        g.heard(c)
    assert g.missed == 2 + 6 and g.ranges == [(10, 11), (14, 19)]
    assert g.describe() == "10-11, 14-19" and g.last == 20
    g.heard(22)
    assert g.describe(most=2) == "10-11, 14-19, ..." and g.missed == 9


def test_the_recorder_gate_holds_the_next_cycle_until_the_measurement_is_written():
    from engine_common.lockstep import RecorderGate
    gate = RecorderGate(window=0)
    assert gate.open_for(1)                  # no recorder alive: nothing holds the loop
    gate.alive = True
    assert not gate.open_for(1)              # measurement 0 published, not yet written
    gate.acknowledge(0)
    assert gate.open_for(1) and not gate.open_for(2)
    gate.acknowledge(5)
    gate.acknowledge(3)                      # a late duplicate does not move it back
    assert gate.recorded == 5 and gate.open_for(6) and not gate.open_for(7)
    gate.alive = False                       # killed or stalled: the run goes on without it
    assert gate.open_for(100)


def test_a_lost_recorder_holds_the_run_for_its_wait_then_a_respawned_one_takes_over():
    from engine_common.lockstep import RecorderGate
    gate = RecorderGate(window=0, wait_s=10.0)
    gate.set_alive(True, 0.0)
    gate.acknowledge(41)
    assert gate.open_for(42, 1.0)
    gate.set_alive(False, 2.0)               # killed at cycle 42: nothing steps meanwhile
    assert gate.waiting(5.0) and not gate.open_for(43, 5.0) and not gate.open_for(42, 11.9)
    gate.set_alive(True, 4.0)                # respawned: held until it has written 42 again
    assert not gate.waiting(4.0) and not gate.open_for(43, 4.0)
    gate.acknowledge(42)
    assert gate.open_for(43, 4.0)
    gate.set_alive(False, 20.0)              # killed for good: the run goes on after 10 s
    assert not gate.open_for(44, 29.9) and gate.open_for(44, 30.0)
    assert RecorderGate(wait_s=10.0).open_for(1, 0.0)   # no recorder ever: nothing held
    with pytest.raises(ValueError):
        RecorderGate(wait_s=-1.0)


def test_the_plant_runs_at_most_the_window_ahead_of_the_recorder():
    from engine_common.lockstep import RECORDER_WINDOW, RecorderGate
    gate = RecorderGate()
    gate.alive = True
    assert gate.window == RECORDER_WINDOW
    # nothing written yet: measurements 0..W may go out, W+1 waits
    assert gate.open_for(RECORDER_WINDOW) and not gate.open_for(RECORDER_WINDOW + 1)
    gate.acknowledge(4)
    assert gate.open_for(5 + RECORDER_WINDOW) and not gate.open_for(6 + RECORDER_WINDOW)


def test_acknowledging_every_few_cycles_never_stalls_the_window():
    """The recorder acknowledges its first measurement and every 4th after; whatever cycle the
    plant is at, once the recorder wrote every measurement published the plant may step."""
    from engine_common.lockstep import AckCadence, RecorderGate
    acks, gate = AckCadence(), RecorderGate()
    gate.alive = True
    sent = []
    for k in range(200):
        if acks.due(k):
            gate.acknowledge(k)
            sent.append(k)
        assert gate.open_for(k + 1), k       # measurement k written: step k+1
    assert sent[:3] == [0, 4, 8] and len(sent) == 50
    # a gap (cycles missed in real time) does not shift the cadence off the window
    acks2 = AckCadence(every=4)
    assert acks2.due(10) and not acks2.due(11) and acks2.due(17) and not acks2.due(20)
    with pytest.raises(ValueError):
        AckCadence(every=0)
    with pytest.raises(ValueError):
        RecorderGate(window=-1)
