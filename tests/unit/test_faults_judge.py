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
