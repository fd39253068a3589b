"""The fault suite's verdicts: a scenario passes only when every judged column is as expected."""
from engine_mpc.faults import SCENARIOS, Expect, Result, Scenario, judge, markdown


def test_a_changed_outcome_fails_its_scenario_naming_the_column():
    s = Scenario("x", "x", Expect("degraded", fallback=True, rejected=False, reason="safe"))
    ok = Result("x", "lockstep", "x", fallback_cycles=5, lost_cycles=0, outcome="degraded",
                reason="in the safe state")
    assert judge(s, ok) == []
    bad = Result("x", "lockstep", "x", fallback_cycles=0, misses=2, lost_cycles=3,
                 rejected=1, outcome="done", reason="final reference reached",
                 notes=["FAIL: rogue commands applied at cycles [4]"])
    why = judge(s, bad)
    assert why == ["outcome done, expected degraded", "0 fallback cycles, expected some",
                   "2 deadline misses, expected 0", "3 cycles lost from the bag, expected 0",
                   "1 rejected commands, expected none",
                   "reason 'final reference reached' lacks 'safe'",
                   "FAIL: rogue commands applied at cycles [4]"]
    bad.verdict = "FAIL: " + "; ".join(why)
    assert "| x | lockstep | 0 | 2 | – | 3 | done | FAIL: outcome done" in markdown([bad])


def test_scenarios_are_unique_short_and_at_1500_rpm():
    names = [s.name for s in SCENARIOS]
    assert len(names) == len(set(names)) >= 15
    from engine_mpc import faults
    assert faults.PROFILE == "paper_1500" and faults.CYCLES <= 200


def test_the_soak_fails_on_memory_growth_a_leaked_descriptor_or_a_lost_node():
    from engine_mpc.faults_soak import Sample, growth_verdicts
    warm = Sample(1476, 5.0, {"plant": 80_000, "nmpc": 100_000}, {"plant": 22, "nmpc": 22})
    flat = Sample(29_000, 90.0, {"plant": 83_900, "nmpc": 100_500}, {"plant": 22, "nmpc": 21})
    assert growth_verdicts(warm, flat) == []          # 4.9 % is within the 5 %
    grown = Sample(29_000, 90.0, {"plant": 84_100, "nmpc": 100_000}, {"plant": 23, "nmpc": 22})
    assert growth_verdicts(warm, grown) == [
        "plant's memory grew 5.1 % (80000 -> 84100 KiB, cycles 1476..29000)",
        "plant holds 1 more file descriptors (22 -> 23)"]
    gone = Sample(29_000, 90.0, {"plant": 80_000}, {"plant": 22})
    assert growth_verdicts(warm, gone) == ["nmpc was gone by cycle 29000"]


def test_the_soak_samples_at_start_every_profile_end_and_before_the_end():
    from engine_mpc.faults_soak import marks, soak_cycles, warmed_up
    assert soak_cycles("lockstep", 1476, 1500.0, 20) == 29_520
    assert soak_cycles("realtime", 1476, 1500.0, 20) == 7500     # 600 s of 80 ms cycles
    m = marks(29_520, 1476)
    assert m[:3] == [100, 1476, 2952] and m[-1] == 29_470 and len(m) == 21
    assert warmed_up(1476) == 2952        # the kept history (2000 samples) full by then
    from engine_mpc.faults import LONG      # the long ones stay outside the default suite
    assert {s.name for s in LONG}.isdisjoint(s.name for s in SCENARIOS)
