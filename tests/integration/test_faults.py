"""The fault suite (`engine-mpc faults`): each scenario below runs as `engine-mpc faults
--scenario NAME` does and must keep its expected outcome (docs/reliability.md). The suite's other
scenarios are held by the tests that assert them in more detail:

- kill_nmpc, stop_nmpc_rt, kill_nmpc_rt: test_supervisor.py (the kill with respawn in lockstep;
  the real-time stop then kill, no deadline missed), stop_nmpc here;
- rogue_publisher: test_supervisor.py::test_rogue_publisher_applies_no_command;
- kill_ecu_fallback: test_supervisor.py (a dead fallback is said, the run goes on);
- bad_commands: test_plant_graph.py::test_bad_commands_are_handled_and_the_graph_stays_up;
- corrupt model files (NaN weight, truncated weights): here, and tests/unit/test_artifact_checks.py;
- the aborted run: here (kill_ecu_alone), and test_launch_graph.py (Ctrl-C: the bag says aborted).
"""
import pytest

from engine_mpc import faults

HERE = ("stop_nmpc", "kill_estimator", "stop_estimator", "kill_imitation", "stop_imitation",
        "stop_ecu_fallback", "kill_ecu_alone", "stop_ecu_alone", "solver_failures",
        "malformed_cdr", "kill_recorder", "corrupt_model")
# the quick form: 70 cycles, the fault at 30 (the verdict does not judge the torque window)
CYCLES, FAULT_AT = 70, 30
SCENARIOS = {s.name: s for s in faults.SCENARIOS}


@pytest.mark.parametrize("name", HERE)
def test_scenario_keeps_its_expected_outcome(name, domain_id, tmp_path):
    s = SCENARIOS[name]
    r = faults.run_scenario(s, domain_id, tmp_path, cycles=CYCLES, fault_at=FAULT_AT)
    assert r.verdict == "pass", r
    assert r.outcome == s.expect.outcome
    if s.expect.fallback:
        # the fallback took over after the fault and not before it
        assert 0 < r.fallback_cycles <= CYCLES - FAULT_AT + 1, r


def test_every_scenario_is_held_by_a_test():
    documented = __doc__
    for s in faults.SCENARIOS:
        assert s.name in HERE or s.name in documented or s.name == "nominal", s.name


def test_the_suite_refuses_an_unknown_scenario(capsys):
    assert faults.main(["--scenario", "nope"]) == 2
    assert "unknown scenario(s) nope" in capsys.readouterr().err
