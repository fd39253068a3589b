"""The plant's command handling: clamp, reject, hold, duplicates, counting."""
import math
from dataclasses import asdict, dataclass

import pytest

from engine_sim_node.plant import PlantCore, clamp_command


@dataclass
class _Out:
    torque_nm: float

    def to_dict(self):
        return asdict(self)


class RecordingModel:
    """Stands in for the ESM: records what the plant applied (the bookkeeping is under test)."""

    def __init__(self):
        self.calls = []

    def reset(self, fq, soi, vgt, speed):
        self.calls.append(("reset", fq, soi, vgt, speed))
        return _Out(fq * 6.0)

    def step(self, fq, soi, vgt, speed):
        self.calls.append(("step", fq, soi, vgt, speed))
        return _Out(fq * 6.0)


def plant():
    m = RecordingModel()
    core = PlantCore(m, (40.0, 2.0, 85.0), 1500.0)
    core.start()
    return core, m


def test_valid_command_is_applied():
    core, m = plant()
    assert core.offer(1, (50.0, 3.0, 90.0)).kind == "accepted"
    r = core.step(1500.0)
    assert r.cycle == 1 and r.applied == (50.0, 3.0, 90.0)
    assert m.calls[-1] == ("step", 50.0, 3.0, 90.0, 1500.0)
    assert not (r.flags["clamped"] or r.flags["held"] or r.flags["rejected"])
    assert r.t_s == pytest.approx(0.08)


def test_out_of_range_is_clamped_and_flagged():
    core, _ = plant()
    check = core.offer(1, (120.0, -9.0, 30.0))
    assert check.kind == "clamped" and check.values == (80.0, -2.0, 70.0)
    r = core.step(1500.0)
    assert r.applied == (80.0, -2.0, 70.0)
    assert r.flags["clamped"] and "fq_mg 120 clamped to 80" in r.flags["reason"]
    assert not core.step(1500.0).flags["clamped"]   # flags belong to one cycle


@pytest.mark.parametrize("bad", [(math.nan, 2.0, 85.0), (40.0, math.inf, 85.0),
                                 (40.0, 2.0, -math.inf)])
def test_non_finite_command_is_rejected_and_last_valid_held(bad):
    core, m = plant()
    core.offer(1, (45.0, 1.0, 80.0))
    core.step(1500.0)
    assert core.offer(2, bad).kind == "rejected"
    assert core.has_command            # the slot is taken: the plant steps with the held one
    r = core.step(1500.0)
    assert r.applied == (45.0, 1.0, 80.0)
    assert r.flags["held"] and r.flags["rejected"] and r.flags["rejected_count"] == 1
    assert all(math.isfinite(v) for c in m.calls for v in c[1:])


def test_stale_future_and_conflicting_commands_are_rejected():
    core, _ = plant()
    core.offer(1, (45.0, 1.0, 80.0))
    core.step(1500.0)
    assert core.offer(0, (60.0, 1.0, 80.0)).kind == "rejected"      # stale
    assert core.offer(5, (60.0, 1.0, 80.0)).kind == "rejected"      # future
    assert not core.has_command
    assert core.offer(2, (50.0, 1.0, 80.0)).kind == "accepted"
    assert core.offer(2, (55.0, 1.0, 80.0)).kind == "rejected"      # conflicting
    r = core.step(1500.0)
    assert r.applied == (50.0, 1.0, 80.0)
    assert r.flags["rejected_count"] == 3 and not r.flags["held"]


def test_protocol_duplicates_are_ignored_not_counted():
    core, _ = plant()
    core.offer(1, (45.0, 1.0, 80.0))
    assert core.offer(1, (45.0, 1.0, 80.0)).kind == "duplicate"
    core.step(1500.0)
    assert core.offer(1, (45.0, 1.0, 80.0)).kind == "duplicate"     # answer to a re-send
    assert core.rejected_count == 0


def test_step_without_command_holds_and_counts_a_miss():
    core, _ = plant()
    core.count_miss("deadline miss")
    r = core.step(1500.0)
    assert r.flags["held"] and r.flags["miss_count"] == 1 and r.applied == (40.0, 2.0, 85.0)


def test_bad_speed_is_clamped_and_reported():
    core, m = plant()
    core.offer(1, (45.0, 1.0, 80.0))
    r = core.step(99999.0)
    assert m.calls[-1][-1] == 2500.0 and "speed" in r.flags["reason"]


def test_initial_point_is_checked():
    with pytest.raises(ValueError):
        PlantCore(RecordingModel(), (200.0, 2.0, 85.0), 1500.0)
    with pytest.raises(ValueError):
        PlantCore(RecordingModel(), (40.0, 2.0, 85.0), 100.0)


def test_clamp_command_names_every_actuator():
    vals, reason = clamp_command((5.0, 20.0, 101.0))
    assert vals == (10.0, 11.0, 100.0)
    assert all(n in reason for n in ("fq_mg", "soi_cad_atdc", "vgt_pct"))


def test_the_realtime_schedule_steps_on_time_drains_once_before_a_miss_and_restarts_after_a_stall():
    from engine_sim_node.plant import RealtimeSchedule
    s, p = RealtimeSchedule(), 0.08
    s.start(10.0, p)                                       # the first command: clock starts
    assert s.tick(10.05, True, p) == s.tick(10.05, True, p)
    assert s.tick(10.05, True, p).action == "wait" and s.tick(10.05, True, p).at == 10.08
    t = s.tick(10.081, True, p)                            # on time, with its command
    assert (t.action, t.miss, t.overrun) == ("step", False, False)
    assert s.after_step(t, 10.082, p) == 10.16             # the schedule, not now + period
    # due without a command: one executor pass first, then a counted miss
    d = s.tick(10.161, False, p)
    assert d.action == "drain" and d.at == 10.161
    m = s.tick(10.1612, False, p)
    assert (m.action, m.miss) == ("step", True) and s.next_deadline == 10.24
    # the command came in the drain pass: a step, no miss, and the next due cycle drains again
    s.tick(10.2401, False, p)
    ok = s.tick(10.2402, True, p)
    assert (ok.action, ok.miss) == ("step", False)
    # the plant stalled 0.3 s: no back-to-back catch-up; with the command it steps now and the
    # schedule restarts from after the step
    st = s.tick(10.62, True, p)
    assert st.action == "step" and st.overrun and abs(st.behind_s - 0.3) < 1e-9 and not st.miss
    assert s.after_step(st, 10.63, p) == 10.63 + p
    # stalled without the command: the cycle gets a full period from now before it is a miss
    s.tick(11.5, False, p)                                 # the drain pass
    w = s.tick(11.5, False, p)
    assert w.action == "wait" and w.overrun and w.at == 11.5 + p and not w.miss
