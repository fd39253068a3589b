"""The fault suite (`engine-mpc faults`): each scenario below runs as `engine-mpc faults
--scenario NAME` does and must keep its expected outcome (docs/reliability.md). The suite's other
scenarios are held by the tests that assert them in more detail:

- kill_nmpc, stop_nmpc_rt, kill_nmpc_rt: test_supervisor.py (the kill with respawn in lockstep;
  the real-time stop then kill, no deadline missed), stop_nmpc here;
- rogue_publisher: test_supervisor.py::test_rogue_publisher_applies_no_command;
- kill_ecu_fallback: test_supervisor.py (a dead fallback is said, the run goes on);
- bad_commands: test_plant_graph.py::test_bad_commands_are_handled_and_the_graph_stays_up;
- corrupt model files (NaN weight, truncated weights): here, and tests/unit/test_artifact_checks.py;
- the aborted run: here (kill_ecu_alone), and test_launch_graph.py (Ctrl-C: the bag says aborted);
- net_split: test_two_hosts.py (the two-host run equals the one-host run, value for value);
- soak, soak_rt (`--long`, outside the default suite): the soak's quick form here; the full
  ones by hand (BENCHMARKS.md).

The network scenarios run on two network namespaces (root and iproute2; the lossy link also
nftables, the delayed one the kernel's netem): where one cannot run, it is skipped with the
reason the suite gives.
"""
import pytest

from engine_mpc import faults, faults_net

HERE = ("stop_nmpc", "kill_estimator", "stop_estimator", "kill_imitation", "stop_imitation",
        "stop_ecu_fallback", "kill_ecu_alone", "stop_ecu_alone", "solver_failures",
        "malformed_cdr", "kill_recorder", "corrupt_model")
# the quick form: 70 cycles, the fault at 30 (the verdict does not judge the torque window)
CYCLES, FAULT_AT = 70, 30
SCENARIOS = {s.name: s for s in faults.SCENARIOS}


NET = ("net_link_down", "net_loss", "net_delay", "net_host_gone")
NET_REALTIME = ("net_loss_rt",)
REALTIME = ("kill_recorder_rt",)


def check(name, domain_id, tmp_path):
    s = SCENARIOS[name]
    if s.action.startswith("net:") and (why := faults_net.why_not(s.action[4:])):
        pytest.skip(why)
    # nothing holds a lockstep plant for the injector: where the run goes on fast after the
    # fault cycle (the ECU alone, about a millisecond a cycle; the recorder's kill, which the
    # controllers do not feel), it is made long enough that it cannot end before the fault
    # lands (a recorder killed after the run has closed its bag continues nothing)
    fast = s.controller == "ecu" or s.action == "kill:bag_recorder"
    cycles = 4 * CYCLES if fast and s.mode == "lockstep" else CYCLES
    r = faults.run_scenario(s, domain_id, tmp_path, cycles=cycles, fault_at=FAULT_AT)
    assert r.verdict == "pass", r
    assert r.outcome in s.expect.outcome.split("|")
    if s.expect.fallback:
        # the fallback took over after the fault and not before it
        assert 0 < r.fallback_cycles <= (s.cycles or CYCLES) - FAULT_AT + 1, r
    return r


@pytest.mark.parametrize("name", HERE + NET)
def test_scenario_keeps_its_expected_outcome(name, domain_id, tmp_path):
    r = check(name, domain_id, tmp_path)
    if name == "kill_recorder":        # continued in a second file, every cycle in the bag
        assert r.lost_cycles == 0 and any("continued in 2 files" in n for n in r.notes), r
    if name == "net_loss":     # the loss crossed the link both ways, and changed nothing
        assert any(n.startswith("packets dropped on the link") for n in r.notes), r.notes
        assert any(n.startswith("every measurement equals the one-host") for n in r.notes)


@pytest.mark.wallclock
@pytest.mark.parametrize("name", NET_REALTIME + REALTIME)
def test_real_time_scenario_keeps_its_expected_outcome(name, domain_id, tmp_path):
    r = check(name, domain_id, tmp_path)
    assert r.lost_cycles == 0, r
    if name in NET_REALTIME:
        assert r.misses == 0, r


def test_every_scenario_is_held_by_a_test():
    documented = __doc__
    for s in faults.SCENARIOS + faults.LONG:
        assert (s.name in HERE + NET + NET_REALTIME + REALTIME or s.name in documented
                or s.name == "nominal"), s.name


def test_the_suite_refuses_an_unknown_scenario(capsys):
    assert faults.main(["--scenario", "nope"]) == 2
    assert "unknown scenario(s) nope" in capsys.readouterr().err


def test_the_soak_samples_every_node_and_reads_its_bag_whole(domain_id, tmp_path):
    """`soak` in its quick form: 3 profiles instead of 20, growth judged over the last (the
    full one: `engine-mpc faults --long`, BENCHMARKS.md)."""
    from engine_mpc.faults_soak import run_soak
    s = next(s for s in faults.LONG if s.name == "soak")
    r = run_soak(s, domain_id, tmp_path, profiles=3)
    assert r.verdict == "pass", r
    assert r.outcome == "done" and r.fallback_cycles == 0 and r.lost_cycles == 0
    assert [x["cycle"] >= m for x, m in zip(r.samples, (100, 1476, 2952, 4378))] == [True] * 4
    assert {"engine_sim_node", "nmpc_node", "bag_recorder"} <= set(r.samples[-1]["rss_kib"])
