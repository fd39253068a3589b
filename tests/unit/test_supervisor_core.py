"""The command supervisor's pure core: which answer is forwarded, when a cycle can be decided
(lockstep waits only on liveliness, real time also at the cutoff), hand-back, the bounded rate
after a switch, the performance monitors, and command authority (engine_common.auth)."""
import math

import pytest

from engine_common import auth, msgs
from supervisor_node.core import Config, SupervisorCore

NMPC_U = (40.0, 6.0, 72.0)
ECU_U = (42.0, 5.0, 80.0)


def core(**kw):
    return SupervisorCore(Config(primary="nmpc", fallback="ecu", **kw))


def answer(c, source, cycle, u, level=0, held=False, reason=""):
    c.offer_command(source, cycle, u, source)
    c.offer_status(source, cycle, level, held, reason)


def open_cycle(c, cycle, applied=NMPC_U, torque=200.0, nox=300.0):
    c.offer_measurement(cycle - 1, applied, torque, nox)


def test_the_primary_is_forwarded_at_once_when_valid():
    c = core()
    open_cycle(c, 1)
    c.offer_command("nmpc", 1, NMPC_U, "nmpc")
    assert not c.ready(1)                  # its status is part of its answer
    c.offer_status("nmpc", 1, 0, False, "")
    assert c.ready(1)                      # no wait for the ECU
    f = c.decide(1)
    assert (f.u, f.source, f.level, f.switched) == (NMPC_U, "nmpc", 0, False)


def test_lockstep_waits_for_a_live_primary_however_long_and_falls_back_on_liveliness():
    c = core()
    open_cycle(c, 1)
    answer(c, "ecu", 1, ECU_U)
    assert not c.ready(1)                  # no clock: a slow primary is waited for
    assert c.waiting_for(1) == ["nmpc"]
    c.set_alive("nmpc", False)
    assert c.ready(1)
    f = c.decide(1)
    assert f.source == "ecu" and f.switched and "not alive" in f.reason and f.level == 1
    assert c.fallback_cycles == 1 and c.switch_count == 1


@pytest.mark.parametrize("bad,why", [
    (dict(u=(math.nan, 6.0, 72.0)), "non-finite"),
    (dict(u=(90.0, 6.0, 72.0)), "outside the actuator box"),
    (dict(held=True, reason="solver failed"), "held"),
    (dict(level=2, reason="boom"), "error status"),
])
def test_an_invalid_primary_answer_gives_the_ecus_command_for_the_same_cycle(bad, why):
    c = core()
    open_cycle(c, 1)
    args = dict(u=NMPC_U, level=0, held=False, reason="")
    args.update(bad)
    answer(c, "nmpc", 1, args["u"], args["level"], args["held"], args["reason"])
    assert not c.ready(1)                  # the ECU's answer is needed now
    answer(c, "ecu", 1, ECU_U)
    f = c.decide(1)
    assert f.source == "ecu" and why in f.reason


def test_hand_back_after_n_good_answers_at_a_bounded_rate():
    c = core(hand_back_cycles=3)
    applied = NMPC_U
    for k in range(1, 8):
        open_cycle(c, k, applied)
        if k == 1:
            answer(c, "nmpc", k, NMPC_U, held=True, reason="state refused")
        else:
            answer(c, "nmpc", k, (30.0, 6.0, 72.0))
        answer(c, "ecu", k, ECU_U)
        f = c.decide(k)
        applied = f.u
        if k == 1:
            # the switch: from the applied command toward the ECU's, VGT at most 5 % a cycle
            assert f.source == "ecu" and f.u == (42.0, 5.0, 77.0) and f.rate_limited
        elif k == 2:
            assert f.u == ECU_U and not f.rate_limited
        if 1 < k < 4:
            assert f.source == "ecu" and c.good_cycles == k - 1
        elif k == 4:
            assert f.source == "nmpc" and f.switched and "3 good" in f.reason
            assert f.rate_limited and f.u == (38.0, 6.0, 75.0)     # 4 mg, 1 CAD, 5 % a cycle
        elif k == 5:
            assert f.u == (34.0, 6.0, 72.0) and f.rate_limited
        elif k == 6:
            assert f.u == (30.0, 6.0, 72.0) and not f.rate_limited
    assert c.switch_count == 2 and c.fallback_cycles == 3


def test_realtime_cutoff_forwards_what_is_there_and_never_aborts_on_lateness():
    c = core(eager_fallback=True)
    open_cycle(c, 1)
    assert not c.ready(1, cutoff=True)     # nothing yet: the cycle stays open
    answer(c, "ecu", 1, ECU_U)
    assert c.ready(1, cutoff=True)
    f = c.decide(1, cutoff=True)
    assert f.source == "ecu" and "late" in f.reason


def test_realtime_on_the_fallback_the_ecu_goes_at_once_and_the_primary_is_judged_late():
    c = core(eager_fallback=True, hand_back_cycles=2)
    c.set_alive("nmpc", False)
    open_cycle(c, 1)
    answer(c, "ecu", 1, ECU_U)
    assert c.decide(1).source == "ecu"
    c.set_alive("nmpc", True)
    open_cycle(c, 2, ECU_U)
    answer(c, "ecu", 2, ECU_U)
    assert c.ready(2)                      # on the fallback: no wait for the primary
    assert c.decide(2).source == "ecu"
    answer(c, "nmpc", 2, NMPC_U)           # it comes after the forward, before its cutoff
    c.judge_late(2, on_time=True)
    assert c.good_cycles == 1
    open_cycle(c, 3, ECU_U)
    answer(c, "ecu", 3, ECU_U)
    assert not c.ready(3)                  # a hand-back is due: the primary is waited for
    answer(c, "nmpc", 3, NMPC_U)
    f = c.decide(3)
    assert f.source == "nmpc" and f.switched
    # a late answer resets the count
    c2 = core(eager_fallback=True)
    c2.set_alive("nmpc", False)
    open_cycle(c2, 1)
    answer(c2, "ecu", 1, ECU_U)
    c2.decide(1)
    c2.set_alive("nmpc", True)
    open_cycle(c2, 2)
    answer(c2, "ecu", 2, ECU_U)
    c2.decide(2)
    c2.judge_late(2, on_time=False)
    assert c2.good_cycles == 0


def test_no_live_source_means_no_command_and_a_dead_ecu_does_not_stop_the_primary():
    c = core()
    c.set_alive("ecu", False)
    open_cycle(c, 1)
    answer(c, "nmpc", 1, NMPC_U)
    assert c.decide(1).source == "nmpc"
    c.set_alive("nmpc", False)
    open_cycle(c, 2)
    assert c.ready(2)
    f = c.decide(2)
    assert f.u is None and f.level == 2 and "no live source" in f.reason


def test_both_answers_unusable_forwards_the_primarys_own_for_the_plant_to_check():
    c = core()
    open_cycle(c, 1)
    answer(c, "nmpc", 1, (math.nan, 6.0, 72.0))
    answer(c, "ecu", 1, (math.nan, 5.0, 80.0), level=2, reason="maps")
    f = c.decide(1)
    assert f.level == 2 and f.u is not None and "forwarding" in f.reason


def test_performance_monitor_trips_after_z_cycles_and_is_off_by_default():
    c = core(torque_error_nm=20.0, monitor_cycles=2)
    for k in range(1, 4):
        c.offer_reference(k - 1, 250.0)
        open_cycle(c, k, torque=200.0)     # 50 N m off demand
        answer(c, "nmpc", k, NMPC_U)
        answer(c, "ecu", k, ECU_U)
        f = c.decide(k)
    assert f.source == "ecu" and "torque error above 20" in f.reason
    off = core()
    for k in range(1, 4):
        off.offer_reference(k - 1, 250.0)
        open_cycle(off, k, torque=0.0)
        answer(off, "nmpc", k, NMPC_U)
        assert off.decide(k).source == "nmpc"


def test_duplicates_and_stale_answers_change_nothing():
    c = core()
    open_cycle(c, 1)
    answer(c, "nmpc", 1, NMPC_U)
    answer(c, "nmpc", 1, (50.0, 6.0, 72.0))      # a second answer for the cycle: ignored
    assert c.decide(1).u == NMPC_U
    answer(c, "nmpc", 1, (55.0, 6.0, 72.0))      # after the decision: ignored
    open_cycle(c, 1)                             # a re-sent measurement
    assert c.decide(1).u == NMPC_U


def test_bad_configurations_are_refused():
    for kw in (dict(primary=""), dict(primary="ecu", fallback="ecu"),
               dict(primary="x", hand_back_cycles=0), dict(primary="x", max_rate=(1.0, 0.0, 1.0)),
               dict(primary="x", nox_ppm=-1.0)):
        with pytest.raises(ValueError):
            Config(**kw)


def test_the_tag_binds_cycle_values_and_source_under_the_run_key():
    key = bytes.fromhex(auth.new_key())
    cmd = msgs.command(7, 40.0, 6.0, 72.0, "nmpc")
    auth.sign(key, cmd)
    assert len(cmd.auth_tag) == 32 and auth.verified(key, cmd)
    for field, value in (("cycle", 8), ("fq_mg", 40.000001), ("source", "ecu")):
        forged = msgs.command(7, 40.0, 6.0, 72.0, "nmpc")
        forged.auth_tag = cmd.auth_tag
        setattr(forged, field, value)
        assert not auth.verified(key, forged)
    assert not auth.verified(bytes.fromhex(auth.new_key()), cmd)     # another run's key
    assert auth.key_from_env({}) is None
    with pytest.raises(auth.BadKey):
        auth.key_from_env({auth.KEY_ENV: "zz"})
    with pytest.raises(auth.BadKey):
        auth.key_from_env({auth.KEY_ENV: "00ff"})


def test_the_deadline_estimate_follows_the_earliest_arrival_and_a_restarted_schedule():
    from engine_common.units import cycle_period_s
    from supervisor_node.core import DeadlineEstimate
    est = DeadlineEstimate(real_time_factor=0.5, margin=0.3, window=4)
    period = cycle_period_s(1500.0) / 0.5            # 160 ms of wall time per cycle at 0.5x
    sim = cycle_period_s(1500.0)
    # measurement k stamped k * sim, published at 100 s + k * period + the step's compute
    compute = [0.004, 0.001, 0.006, 0.002]
    cut = [est.cutoff(100.0 + k * period + compute[k], k * sim, 1500.0) for k in range(4)]
    # t0 is the earliest offset seen so far: 4 ms, then 1 ms (cycle 1), kept after
    assert abs(est.t0 - 100.001) < 1e-9
    assert abs(cut[0] - (100.004 + period - 0.3 * period)) < 1e-9
    assert abs(cut[3] - (100.001 + 3 * period + period - 0.3 * period)) < 1e-9
    # a stall: the plant restarts its schedule 1 s later; once a whole window of arrivals lies
    # more than half a period after t0, t0 moves there (not before)
    late = [est.cutoff(101.0 + k * period + 0.002, k * sim, 1500.0) for k in range(4, 8)]
    assert abs(est.t0 - (101.002 - 0.0)) < 1e-9 and late[-1] > late[0]
    assert abs(late[-1] - (101.002 + 7 * period + 0.7 * period)) < 1e-9
    assert late[2] < 101.002 + 6 * period             # window not yet full: still the old t0
