"""The fault suite (`engine-mpc faults`): each scenario of HERE, NET and the real-time lists runs
as `engine-mpc faults --scenario NAME` does and must keep its expected outcome
(docs/reliability.md). The suite's other scenarios are held by the tests of HELD_ELSEWHERE, which
assert them in more detail.

The network scenarios run on two network namespaces (root and iproute2; the lossy link also
nftables, the delayed one the kernel's netem): where one cannot run, it is skipped with the
reason the suite gives.
"""
from pathlib import Path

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
# scenario: the test (file under tests/, name) that holds it in more detail
_SUP = "integration/test_supervisor.py"
_KILL_RT = (_SUP, "test_realtime_stop_is_bridged_and_a_kill_ends_on_the_ecu_missing_no_deadline")
# the soak's quick form; the full ones by hand (`engine-mpc faults --long`, BENCHMARKS.md)
_SOAK = ("integration/test_faults.py", "test_the_soak_samples_every_node_and_reads_its_bag_whole")
HELD_ELSEWHERE = {
    "nominal": ("integration/test_nmpc_graph.py", "test_nmpc_closed_loop_on_paper_1500"),
    "kill_nmpc": (_SUP, "test_kill_nmpc_in_lockstep_the_ecu_takes_over_and_the_respawned_nmpc_"
                        "returns"),
    "stop_nmpc_rt": _KILL_RT,
    "kill_nmpc_rt": _KILL_RT,
    "rogue_publisher": (_SUP, "test_rogue_publisher_applies_no_command"),
    "kill_ecu_fallback": (_SUP, "test_a_dead_fallback_is_said_and_a_dead_supervisor_ends_the_run_"
                                "in_the_safe_state"),
    "bad_commands": ("integration/test_plant_graph.py",
                     "test_bad_commands_are_handled_and_the_graph_stays_up"),
    "net_split": ("integration/test_two_hosts.py",
                  "test_the_closed_loop_across_two_hosts_equals_the_one_host_run"),
    "soak": _SOAK,
    "soak_rt": _SOAK,
}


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
    """Each scenario runs here or is held by a test that exists (by its file and name)."""
    here = set(HERE + NET + NET_REALTIME + REALTIME)
    tests = Path(__file__).resolve().parents[1]
    for s in faults.SCENARIOS + faults.LONG:
        if s.name in here:
            continue
        assert s.name in HELD_ELSEWHERE, f"{s.name}: no test holds it"
        file, name = HELD_ELSEWHERE[s.name]
        assert f"def {name}(" in (tests / file).read_text(), HELD_ELSEWHERE[s.name]
    known = {s.name for s in faults.SCENARIOS + faults.LONG}
    assert here | set(HELD_ELSEWHERE) <= known, sorted(here | set(HELD_ELSEWHERE) - known)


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
