"""`engine-mpc faults`: the fault suite. Each scenario runs the supervised closed loop of
engine_common.loopgraph at 1500 rpm (lockstep, or real time where it applies), injects one fault
as a bench engineer would (kill -9 or a 2 s SIGSTOP of a node, solver failures, bad or rogue
commands, a killed recorder, a corrupt model file), and judges the outcome against the one
expected (docs/reliability.md): how many cycles ran on the fallback, deadline misses, the largest
torque deviation from the demand around the fault, cycles lost from the bag, the final status.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
import time
import warnings
from dataclasses import asdict
from pathlib import Path

from rclpy.duration import Duration
from rclpy.serialization import serialize_message

from engine_common import msgs, qos, topics
from engine_common.bag import BagReader
from ros_tools.bag_tools import reindex
from engine_common.loopgraph import (FALLBACK, PLANT, RECORDER, RECORDER_RESPAWN_DELAY_S,
                                     closed_loop_graph)
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph, default_domain
from engine_interfaces.msg import ActuatorCommand, EngineMeasurement, RunStatus, TorqueReference
from engine_lstm.artifact import DEFAULT_ARTIFACT

# the registry and the judge are their own module (fault_scenarios); the names stay here too
from .fault_scenarios import (CYCLES, FAULT_AT, LONG, PROFILE, ROGUE_COMMAND,  # noqa: F401
                              SCENARIOS, STOP_S, WINDOW, Expect, Result, Scenario,  # noqa: F401
                              judge, read_status)
from .faults_net import run_net_scenario
from .faults_soak import run_soak
from .runner import start_point, unavailable


# -- running one scenario --------------------------------------------------------------------
def _corrupt_copy(folder: Path) -> Path:
    art = folder / "corrupt_lstm"
    shutil.rmtree(art, ignore_errors=True)
    shutil.copytree(DEFAULT_ARTIFACT, art)
    data = (art / "weights.npz").read_bytes()
    (art / "weights.npz").write_bytes(data[: len(data) // 2])
    return art


def run_scenario(s: Scenario, domain: int, work: Path, cycles: int = CYCLES,
                 fault_at: int = FAULT_AT) -> Result:
    """Run one scenario; `cycles` and `fault_at` shorten it (the tests' quick form; the
    torque window is then not the suite's)."""
    if s.action == "soak":
        return run_soak(s, domain, work)
    if s.action.startswith("net:"):
        return run_net_scenario(s, domain, work, cycles, fault_at)

    t0 = time.monotonic()
    res = Result(s.name, s.mode, s.what)
    bag = work / s.name
    shutil.rmtree(bag, ignore_errors=True)
    options = {}
    if s.action == "corrupt_model":
        art = _corrupt_copy(work)
        why = unavailable("nmpc", {"artifact": str(art)})
        res.notes.append(f"engine-mpc run refuses it: {why}" if why else
                         "FAIL: engine-mpc run would start it")
        options["artifact"] = str(art)
    plant = dict(s.plant, mode=s.mode)
    if s.mode == "realtime":
        plant["real_time_factor"] = 0.5   # a 2-core machine keeps up with the whole graph
    graph = closed_loop_graph(s.controller, PROFILE, start_point(PROFILE, cycles), cycles=cycles,
                              bag=str(bag), options=options,
                              node_params=s.node_params(fault_at) if s.node_params else None,
                              plant=plant, supervised=s.supervised,
                              # the plant waits for the injector: on a fast machine a short run
                              # could otherwise end before the injector hears cycle `fault_at`
                              monitors=["fault_injector"])
    mon = Collector(domain, "fault_injector", listen={topics.MEASUREMENT: EngineMeasurement,
                                                      topics.REFERENCE: TorqueReference})
    final: list[RunStatus] = []
    mon.node.create_subscription(RunStatus, topics.RUN_STATUS,
                                 lambda m: final.append(m) if m.done else None, qos.LATCHED)
    pg = ProcessGraph(graph.nodes, domain, log_dir=work / "logs" / s.name)
    killed = False
    kind, _, target = s.action.partition(":")
    try:
        pg.start()
        plant_proc = pg.procs[PLANT]

        def cycle() -> int:
            m = mon.messages[topics.MEASUREMENT]
            return m[-1].cycle if m else -1
        ended = lambda: plant_proc.poll() is not None   # noqa: E731
        mon.spin_until(lambda: cycle() >= fault_at or ended(), 120)
        if kind in ("kill", "stop") and not ended():
            pid = pg.procs[target].pid
            if kind == "kill":
                killed = True
                os.kill(pid, signal.SIGKILL)
                if target == RECORDER:     # respawned, as the launch of `engine-mpc run` does
                    pg.procs[target].wait()
                    mon.spin_until(lambda: False, RECORDER_RESPAWN_DELAY_S)
                    pg.start_node(target)
            else:
                os.kill(pid, signal.SIGSTOP)
                mon.spin_until(lambda: False, STOP_S)
                os.kill(pid, signal.SIGCONT)
        elif kind == "rogue":
            _rogue(mon, cycle, ended)
        elif kind == "malformed":
            sent = _malformed(mon, s.controller, cycle, ended)
            # none may have died of it (after the run, the graph's stop ends the rest)
            died = {n: rc for n, rc in pg.poll().items() if rc not in (0, None)}
        mon.spin_until(ended, 180 if s.mode == "lockstep" else 240)
        mon.spin_until(lambda: bool(final), 2.0)
    finally:
        pg.stop()
        mon.close()
    status = final[-1] if final else None
    read_status(res, status)
    # the bag: repaired first where no recorder closed it (a killed one is respawned and
    # must close it itself)
    if not (bag / "metadata.yaml").exists() and bag.exists():
        try:
            reindex(bag)
            res.notes.append("FAIL: no recorder closed the bag: reindexed"
                             if target == RECORDER else "bag reindexed")
        except Exception as exc:  # noqa: BLE001 (reported as a failure of the scenario)
            res.notes.append(f"FAIL: bag reindex: {exc}")
    try:
        r = BagReader(bag)
        with warnings.catch_warnings():   # malformed bytes the bag keeps: said in a note below
            warnings.simplefilter("ignore", UserWarning)
            meas, refs = r.by_cycle(topics.MEASUREMENT), r.by_cycle(topics.REFERENCE)
        if r.undecodable:
            res.notes.append("the bag keeps, as recorded, malformed messages that reading "
                             "skips: " + ", ".join(f"{n} on {t}"
                                                   for t, n in sorted(r.undecodable.items())))
        ran = status.cycles if status is not None else len(mon.by_cycle(topics.MEASUREMENT))
        res.lost_cycles = ran - len([c for c in meas if c < ran])
        lo, hi = fault_at + WINDOW[0], fault_at + WINDOW[1]
        devs = [abs(meas[c].torque_nm - refs[c].torque_ref_nm) for c in range(lo, hi + 1)
                if c in meas and c in refs]
        res.max_torque_dev_nm = round(max(devs), 1) if devs else None
        if s.action == "rogue":
            applied = [c for c, m in meas.items()
                       if (m.fq_mg, m.soi_cad_atdc, m.vgt_pct) == ROGUE_COMMAND]
            res.notes.append(f"rogue commands applied: {len(applied)}" if not applied else
                             f"FAIL: rogue commands applied at cycles {applied[:5]}")
        if killed and target == RECORDER:
            res.notes.append(f"the bag continued in {len(r.files)} files: "
                             + ", ".join(f.name for f in r.files) if len(r.files) > 1 else
                             "FAIL: the respawned recorder did not continue the bag")
    except Exception as exc:  # noqa: BLE001
        if s.expect.lost is not None:
            res.notes.append(f"FAIL: bag unreadable: {exc}")
    if s.action == "malformed":
        res.notes += _malformed_verdicts(pg, sent, died)
    if s.action == "corrupt_model":
        log = "\n".join(pg.output.get("nmpc_node", []))
        res.notes.append("the NMPC's log names the damage" if "does not match the SHA-256" in log
                         else "FAIL: the NMPC's log does not say why it refused the model")
    bad = judge(s, res)
    res.verdict = "pass" if not bad else "FAIL: " + "; ".join(bad)
    res.wall_s = round(time.monotonic() - t0, 1)
    return res


def _rogue(mon, cycle, ended) -> None:
    """Publish unsigned commands, claiming to be the ECU, for every measurement of 30 cycles."""
    pub = mon.node.create_publisher(ActuatorCommand, topics.COMMAND, qos.LOCKSTEP)
    sent = set()
    end = cycle() + 30

    def poll():
        k = cycle()
        if k not in sent:
            sent.add(k)
            pub.publish(msgs.command(k + 1, *ROGUE_COMMAND, "ecu"))
    mon.spin_until(lambda: cycle() >= end or ended(), 60, poll)
    mon.node.destroy_publisher(pub)


# a few kinds of bytes that do not decode: a header alone, a string length past the end, a
# message cut in half, a header of no CDR kind
def _malformed_payloads(good: bytes) -> list[bytes]:
    return [b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\xff\xff\xff\x7f",
            good[: len(good) // 2], b"\xff\xff\x00\x00" + good[4:]]


def _malformed(mon, controller: str, cycle, ended) -> dict[str, int]:
    """Publish malformed bytes, for every measurement of 30 cycles, on /engine/command,
    /reference and both controllers' command topics; returns how many went out per topic."""

    targets = {topics.COMMAND: ActuatorCommand, topics.REFERENCE: TorqueReference}
    for c in {controller, FALLBACK}:
        targets[topics.controller_command(c)] = ActuatorCommand
    # the controllers' command topics are read with a liveliness lease: offer one to match
    pubs = {t: mon.node.create_publisher(typ, t, qos.LOCKSTEP if t in (topics.COMMAND,
                                                                      topics.REFERENCE)
                                         else qos.LOCKSTEP_WATCHED)
            for t, typ in targets.items()}
    good = {t: serialize_message(msgs.command(1, 40.0, 2.0, 85.0, "x") if typ is ActuatorCommand
                                 else TorqueReference(cycle=1, profile="x"))
            for t, typ in targets.items()}
    count = {t: 0 for t in targets}
    seen: set[int] = set()
    end = cycle() + 30

    def poll():
        k = cycle()
        if k in seen:
            return
        seen.add(k)
        for t, pub in pubs.items():
            data = _malformed_payloads(good[t])[k % 4]
            pub.publish(data)
            count[t] += 1
    mon.spin_until(lambda: cycle() >= end or ended(), 60, poll)
    for pub in pubs.values():   # what went out must reach its readers before the writer goes
        pub.wait_for_all_acked(Duration(seconds=2.0))
        mon.node.destroy_publisher(pub)
    return count


def _malformed_verdicts(pg, sent: dict[str, int], died: dict[str, int]) -> list[str]:
    """The plant's final line counts every malformed message it was sent, the supervisor names
    those on the controllers' topics, and no node had died when the last went out (`died`)."""
    notes = []
    final = [line for line in pg.output.get("engine_sim_node", [])
             if "malformed messages dropped" in line]
    for t in (topics.COMMAND, topics.REFERENCE):
        said = f"{sent[t]} on {t}"
        notes.append(f"the plant counted {said}" if final and said in final[-1] else
                     f"FAIL: the plant's final line does not count {said}: {final[-1:]}")
    sup = "\n".join(pg.output.get("command_supervisor", []))
    for t in [t for t in sent if t not in (topics.COMMAND, topics.REFERENCE)]:
        notes.append(f"the supervisor dropped those on {t}"
                     if f"malformed message on {t} dropped" in sup else
                     f"FAIL: the supervisor's log does not name those on {t}")
    notes += [f"FAIL: {n} exited {rc} while malformed bytes came" for n, rc in died.items()]
    return notes


# -- the table -------------------------------------------------------------------------------
COLUMNS = ("scenario", "mode", "fallback_cycles", "misses", "max_torque_dev_nm", "lost_cycles",
           "outcome", "verdict")


def markdown(results: list[Result]) -> str:
    head = ("| scenario | mode | cycles on fallback | deadline misses | max torque deviation "
            "[N m] | cycles lost from bag | final status | verdict |")
    lines = [head, "|---|---|---:|---:|---:|---:|---|---|"]
    for r in results:
        dev = "–" if r.max_torque_dev_nm is None else f"{r.max_torque_dev_nm:.1f}"
        lost = "–" if r.lost_cycles is None else str(r.lost_cycles)
        lines.append(f"| {r.scenario} | {r.mode} | {r.fallback_cycles} | {r.misses} | {dev} | "
                     f"{lost} | {r.outcome} | {r.verdict} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """the fault suite: inject each fault into the closed loop and judge the outcome"""
    ap = argparse.ArgumentParser(prog="engine-mpc faults", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", action="append", default=[], metavar="NAME",
                    help="run only this scenario (repeatable; default: all). Known: "
                         + ", ".join(s.name for s in SCENARIOS + LONG))
    ap.add_argument("--long", action="store_true",
                    help="also run the long scenarios (" + ", ".join(s.name for s in LONG)
                         + "): about 12 min more")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--out", default=None, help="keep the bags and logs here (default: a "
                    "temporary folder, removed)")
    ap.add_argument("--cycles", type=int, default=CYCLES,
                    help=f"cycles of each run (default {CYCLES}; a scenario that needs a "
                         "longer run keeps its own)")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the runs (default: one from the pid)")
    args = ap.parse_args(argv)
    known = {s.name: s for s in SCENARIOS + LONG}
    unknown = [n for n in args.scenario if n not in known]
    if unknown:
        print(f"engine-mpc faults: error: unknown scenario(s) {', '.join(unknown)} (known: "
              f"{', '.join(known)})", file=sys.stderr)
        return 2
    if args.cycles <= FAULT_AT + WINDOW[1]:
        print(f"engine-mpc faults: error: --cycles {args.cycles}: the fault comes at cycle "
              f"{FAULT_AT} and is judged until {FAULT_AT + WINDOW[1]}: give more",
              file=sys.stderr)
        return 2
    chosen = [known[n] for n in args.scenario] or SCENARIOS
    if args.long:
        chosen = chosen + [s for s in LONG if s not in chosen]
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = args.domain_id if args.domain_id is not None else default_domain()
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="engine_mpc_faults_"))
    work.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        for i, s in enumerate(chosen, start=1):
            print(f"[faults] {i}/{len(chosen)} {s.name}: {s.what}", file=sys.stderr, flush=True)
            r = run_scenario(s, domain, work, cycles=args.cycles)
            print(f"[faults] {s.name}: {r.outcome}, {r.fallback_cycles} fallback cycles, "
                  f"{r.misses} misses, {r.rejected} rejected, lost {r.lost_cycles} "
                  f"({r.wall_s:.0f} s): {r.verdict}", file=sys.stderr, flush=True)
            results.append(r)
    finally:
        if not args.out:
            shutil.rmtree(work, ignore_errors=True)
    if args.json:
        print(json.dumps([asdict(r) for r in results], indent=1))
    else:
        print(markdown(results))
    # a scenario this machine cannot run (no netem, no nftables) is skipped, with the reason
    return 0 if all(r.verdict == "pass" or r.verdict.startswith("skipped")
                    for r in results) else 1
