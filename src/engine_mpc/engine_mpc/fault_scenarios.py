"""The fault suite's scenarios, each with the outcome it must have (docs/reliability.md), and
the judge of a run against it: the registry `engine-mpc faults` runs and the tests read
(pure: no rclpy, no process)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from engine_common import outcome
from engine_common.outcome import Outcome

PROFILE = "paper_1500"
CYCLES = 180
# the fault at cycle 125, the torque deviation taken over cycles 120..170: paper_1500 holds its
# demand there (steps at 60, 115 and 246), so what is measured is the fault's, not a step's
FAULT_AT = 125
WINDOW = (-5, 45)
STOP_S = 2.0
ROGUE_COMMAND = (70.0, -2.0, 100.0)   # far above the demand, as a wrong source would send


@dataclass(frozen=True)
class Expect:
    """The outcome a scenario must have; None: not judged."""

    outcome: str                      # an Outcome, or several: DONE_OR_DEGRADED
    fallback: bool | None = None      # some cycles on the fallback (True) or none (False)
    misses: int | None = 0
    lost: int | None = 0              # cycles missing from the bag
    rejected: bool | None = None      # some commands rejected
    reason: str = ""                  # a phrase the final status's reason holds


@dataclass(frozen=True)
class Scenario:
    name: str
    what: str
    expect: Expect
    controller: str = "nmpc"
    mode: str = "lockstep"
    action: str = ""                  # kill:NODE | stop:NODE | rogue | corrupt_model
    supervised: bool = True
    node_params: Callable[[int], dict] | None = None   # fault cycle -> parameters by node
    plant: dict = field(default_factory=dict)
    cycles: int | None = None         # the run's length whatever the suite's (None: the suite's)


def _both(name, what, expect, **kw):
    return [Scenario(name, what, expect, **kw),
            Scenario(name + "_rt", what + " (real time, half speed)", expect, mode="realtime", **kw)]


# an outcome of several allowed
DONE_OR_DEGRADED = f"{Outcome.DONE}|{Outcome.DEGRADED}"
DEGRADED = Expect(Outcome.DEGRADED, fallback=True)
CLEAN = Expect(Outcome.DONE, fallback=False)
SCENARIOS: list[Scenario] = [
    Scenario("nominal", "no fault (the reference)", CLEAN),
    *_both("kill_nmpc", "kill -9 of the NMPC: the ECU takes over", DEGRADED, action="kill:nmpc_node"),
    *_both("stop_nmpc", "SIGSTOP 2 s of the NMPC: the ECU bridges, the NMPC returns", DEGRADED,
           action="stop:nmpc_node"),
    Scenario("kill_estimator", "kill -9 of the state estimator: the NMPC counts dead", DEGRADED,
             action="kill:state_estimator_node"),
    Scenario("stop_estimator", "SIGSTOP 2 s of the state estimator", DEGRADED,
             action="stop:state_estimator_node"),
    Scenario("kill_imitation", "kill -9 of the imitation controller", DEGRADED,
             controller="imitation", action="kill:imitation_node"),
    Scenario("stop_imitation", "SIGSTOP 2 s of the imitation controller", DEGRADED,
             controller="imitation", action="stop:imitation_node"),
    Scenario("kill_ecu_fallback", "kill -9 of the ECU, the NMPC's fallback: the run goes on",
             CLEAN, action="kill:benchmark_ecu_node"),
    Scenario("stop_ecu_fallback", "SIGSTOP 2 s of the ECU, the NMPC's fallback", CLEAN,
             action="stop:benchmark_ecu_node"),
    Scenario("kill_ecu_alone", "kill -9 of the ECU as the only controller: safe state, aborted",
             Expect(Outcome.ABORTED, fallback=False, reason="safe state"), controller="ecu",
             action="kill:benchmark_ecu_node"),
    Scenario("stop_ecu_alone", "SIGSTOP 2 s of the ECU as the only controller: past its 1 s "
             "lease it counts dead, no source is left: safe state, aborted",
             Expect(Outcome.ABORTED, fallback=False, reason="safe state"), controller="ecu",
             action="stop:benchmark_ecu_node"),
    Scenario("solver_failures", "NMPC solver failures injected at 10 cycles", DEGRADED,
             node_params=lambda at: {"nmpc_node": {"fail_cycles": [str(c) for c in
                                                                     range(at, at + 10)]}}),
    Scenario("bad_commands", "NaN, inf, out-of-range, stale, future and conflicting commands "
             "straight to the plant: rejected or clamped, counted, the last valid one held",
             Expect(Outcome.DEGRADED, fallback=False, rejected=True), controller="fixed",
             supervised=False, node_params=lambda at: {"fixed_command_node": {"inject": [
                 f"{at + 2 * i}:{k}" for i, k in enumerate(
                     ("nan", "inf", "out_of_range", "stale", "future", "conflicting"))]}}),
    Scenario("rogue_publisher", "a rogue publisher on /engine/command: none of its commands "
             "applied, each rejected and counted", Expect(Outcome.DEGRADED, fallback=False,
                                                           rejected=True),
             controller="ecu", action="rogue"),
    Scenario("malformed_cdr", "malformed bytes (CDR that does not decode) on /engine/command, "
             "/reference and both controllers' command topics for 30 cycles: every one dropped "
             "and counted by the nodes that read it, none dies; those on /engine/command count "
             "as rejected commands", Expect(Outcome.DEGRADED, fallback=False, rejected=True),
             action="malformed"),
    Scenario("kill_recorder", "kill -9 of the bag recorder, respawned as `engine-mpc run` "
             "respawns it: it continues the bag in a new file and takes what it missed from "
             "the writers' kept history, the plant waiting for it; nothing is lost", CLEAN,
             action="kill:bag_recorder"),
    Scenario("kill_recorder_rt", "kill -9 of the bag recorder (real time, half speed), "
             "respawned: nothing waits for it, and it takes the cycles it missed from the kept "
             "history; nothing is lost (its catch-up may cost the NMPC a late answer, covered)",
             Expect(DONE_OR_DEGRADED, fallback=None, misses=None), mode="realtime",
             action="kill:bag_recorder"),
    Scenario("net_split", "two hosts (plant side a, estimator and NMPC on b), no fault: the "
             "reference of the network scenarios, every measurement equal to the one-host run",
             CLEAN, action="net:split"),
    Scenario("net_link_down", "two hosts (plant side a, estimator and NMPC on b): the link "
             "down 2 s: the ECU bridges, the NMPC takes the engine back and holds the last 100 "
             "cycles, nothing is lost", DEGRADED, action="net:down", cycles=3000),
    Scenario("net_loss", "two hosts, 10 % of the link's packets dropped each way for the "
             "whole run (nftables): lockstep completes, no fallback, every measurement equal to "
             "the one-host run", CLEAN, action="net:loss"),
    Scenario("net_loss_rt", "two hosts, 10 % loss each way, real time at half speed: no "
             "deadline missed, the ECU covers the NMPC's late answers", Expect(
                 DONE_OR_DEGRADED, fallback=None), action="net:loss", mode="realtime"),
    Scenario("net_delay", "two hosts, every packet over the link delayed 10 ms (netem): "
             "lockstep completes, no fallback, equal to the one-host run", CLEAN,
             action="net:delay"),
    Scenario("net_host_gone", "two hosts, host b (estimator and NMPC) taken off the network "
             "for good: the ECU runs to the end, the supervisor's status says the NMPC is gone",
             DEGRADED, action="net:gone"),
    Scenario("corrupt_model", "a truncated LSTM weights file: refused before the graph starts; "
             "launched anyway, its nodes refuse it and the run aborts at start-up",
             Expect(Outcome.ABORTED, misses=None, lost=None, reason="start-up timeout"),
             action="corrupt_model", plant={"startup_timeout_s": 5.0}),
]
# outside the default suite (`--long`): engine_mpc.faults_soak
LONG: list[Scenario] = [
    Scenario("soak", "20 paper_1500 profiles back to back in lockstep (29,520 cycles): every "
             "node's memory flat after warm-up (<= 5 % growth), no file descriptor leaked, the "
             "bag complete", CLEAN, action="soak"),
    Scenario("soak_rt", "10 minutes at 1x real time: at most 0.1 % of the cycles missed, the "
             "ECU covering the NMPC's late answers, memory and file descriptors as in `soak`",
             Expect(DONE_OR_DEGRADED, fallback=None, misses=None), action="soak",
             mode="realtime"),
]


@dataclass
class Result:
    scenario: str
    mode: str
    what: str
    fallback_cycles: int = 0
    misses: int = 0
    overruns: int = 0
    rejected: int = 0
    max_torque_dev_nm: float | None = None
    lost_cycles: int | None = None
    outcome: str = ""
    reason: str = ""
    notes: list[str] = field(default_factory=list)
    verdict: str = ""
    wall_s: float = 0.0
    samples: list = field(default_factory=list)   # the long scenarios' /proc samples


def judge(s: Scenario, r: Result) -> list[str]:
    """What differs from the expected outcome (empty: the scenario passes)."""
    e, bad = s.expect, []
    if r.outcome not in e.outcome.split("|"):
        bad.append(f"outcome {r.outcome}, expected {e.outcome}")
    if e.fallback is not None and (r.fallback_cycles > 0) != e.fallback:
        bad.append(f"{r.fallback_cycles} fallback cycles, expected "
                   f"{'some' if e.fallback else 'none'}")
    if e.misses is not None and r.misses != e.misses:
        bad.append(f"{r.misses} deadline misses, expected {e.misses}")
    if e.lost is not None and r.lost_cycles != e.lost:
        bad.append(f"{r.lost_cycles} cycles lost from the bag, expected {e.lost}")
    if e.rejected is not None and (r.rejected > 0) != e.rejected:
        bad.append(f"{r.rejected} rejected commands, expected {'some' if e.rejected else 'none'}")
    if e.reason and e.reason not in r.reason:
        bad.append(f"reason '{r.reason}' lacks '{e.reason}'")
    return bad + [n for n in r.notes if n.startswith("FAIL")]


def read_status(res: Result, status) -> None:
    """The run's final status (None: none heard) into `res`."""
    res.outcome, res.reason = outcome.of_status(status)
    if status is not None:
        res.outcome, res.reason = getattr(status, "outcome", "") or res.outcome, status.reason
        res.fallback_cycles, res.misses = int(status.fallback_cycles), int(status.misses)
        res.overruns, res.rejected = int(status.overruns), int(status.rejected)
