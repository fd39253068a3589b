"""Network faults of the fault suite: the closed loop split over two hosts (two network
namespaces joined by a veth pair, engine_common.netns), the plant, reference, supervisor, ECU
and recorder on host a, the state estimator and the NMPC on host b, and the link between them
left alone (`net_split`, the others' reference), cut for 2 s, made to drop 10 % of its packets
each way, delayed, or host b taken off the network for good.

The fault is injected from outside the graph, as a bench engineer would, at the cycle a small
watcher process on host a reports (`python -m engine_mpc.faults_net watch`): the runner itself
sits outside both namespaces and cannot hear the graph. Everything else is read from the bag.
"""
from __future__ import annotations

import argparse
import queue
import shutil
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

from engine_common import netns, topics
from engine_common.bag import BagReader
from engine_common.loopgraph import FALLBACK, PLANT, closed_loop_graph
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph
from engine_interfaces.msg import EngineMeasurement
from engine_sim_node.reference import load

from . import fault_scenarios
from .runner import start_point

ON_B = {"state_estimator_node", "nmpc_node"}
WATCHER = "fault_injector"
LOSS_PCT = 10
DELAY_MS = 10.0
LAST_ON_PRIMARY = 100        # after a link cut, the NMPC must hold at least the last 100 cycles


def why_not(kind: str) -> str:
    """Why a network scenario of this kind cannot run here ('' when it can)."""
    return (netns.unavailable() or (netns.loss_unavailable() if kind == "loss" else "")
            or (netns.delay_unavailable() if kind == "delay" else ""))


class _Watcher:
    """The watcher process on host a and the lines it prints, read in a thread."""

    def __init__(self, link, env: dict, domain: int, at: int):
        cmd = link.prefix("a") + [sys.executable, "-m", "engine_mpc.faults_net", "watch",
                                  "--domain-id", str(domain), "--at", str(at)]
        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line.rstrip())
            self.lines.put(line.strip())
        self.lines.put("")

    def wait_for(self, word: str, timeout: float) -> str | None:
        """The first line starting with `word` within `timeout` s (None: none came)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                return None
            if line.startswith(word):
                return line
            if line == "" and self.proc.poll() is not None:
                return None
        return None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()      # the watcher leaves when its input closes
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _same_measurements(a, b, cycles: int) -> list[str]:
    """Where two runs' measurements of cycles 0..cycles-1 differ, wall-clock header aside."""
    ma, mb = a.by_cycle(topics.MEASUREMENT), b.by_cycle(topics.MEASUREMENT)
    bad = []
    for c in range(cycles):
        if c not in ma or c not in mb:
            bad.append(f"cycle {c} missing")
            continue
        for f in ma[c].get_fields_and_field_types():
            va, vb = getattr(ma[c], f), getattr(mb[c], f)
            if f != "header" and (list(va) != list(vb) if hasattr(va, "__len__")
                                  and not isinstance(va, str) else va != vb):
                bad.append(f"cycle {c} {f}: {va} against {vb}")
    return bad


def run_net_scenario(s, domain: int, work: Path, cycles: int, fault_at: int):
    """Run one network scenario (`s.action` is `net:KIND`) and judge it (fault_scenarios.judge)."""

    t0 = time.monotonic()
    res = fault_scenarios.Result(s.name, s.mode, s.what)
    kind = s.action.partition(":")[2]
    why = why_not(kind)
    if why:
        res.outcome, res.verdict = "skipped", f"skipped: {why}"
        return res
    cycles = s.cycles or cycles
    profile = fault_scenarios.PROFILE
    if cycles > load(profile).cycles:
        profile = str(work / f"{s.name}_profile.csv")
        load(fault_scenarios.PROFILE).repeated(cycles).to_csv(profile)
    bag = work / s.name
    shutil.rmtree(bag, ignore_errors=True)
    plant = {"mode": s.mode}
    if s.mode == "realtime":
        plant["real_time_factor"] = 0.5

    def graph(path, monitors=()):
        return closed_loop_graph(s.controller, profile, start_point(profile, cycles),
                                 cycles=cycles, bag=str(path), plant=plant,
                                 monitors=list(monitors))
    one_host = None
    if kind in ("split", "loss", "delay") and s.mode == "lockstep":
        # the same run on one host, to compare with value for value
        one_host = work / f"{s.name}_one_host"
        shutil.rmtree(one_host, ignore_errors=True)
        t1 = time.monotonic()
        with ProcessGraph(graph(one_host).nodes, domain, log_dir=work / "logs" / s.name / "one"
                          ) as g:
            deadline = time.monotonic() + 300
            while g.procs[PLANT].poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
        res.notes.append(f"the one-host run took {time.monotonic() - t1:.1f} s")
    # the watcher is a monitor the plant waits for: it hears the run from cycle 0
    nodes = graph(bag, [WATCHER]).nodes
    injected: dict = {}
    watcher: list[_Watcher] = []

    def during(graphs, env):
        w = _Watcher(link, env, domain, fault_at if kind in ("down", "gone") else 0)
        watcher.append(w)
        if kind not in ("down", "gone"):
            return
        line = w.wait_for("at", 120)
        if line is None:
            res.notes.append("FAIL: the watcher never heard the fault's cycle: "
                             + " | ".join(w.output[-5:]))
            return
        injected["cycle"] = int(line.split()[1])
        if kind == "down":
            link.set_up(False)
            time.sleep(fault_scenarios.STOP_S)
            link.set_up(True)
        else:
            link.remove_host("b")

    with netns.Link() as link:
        if kind == "loss":
            link.drop_randomly(LOSS_PCT)
        elif kind == "delay":
            link.delay(DELAY_MS)
        t1 = time.monotonic()
        try:
            codes = netns.run_split(link, nodes, ON_B, domain, log_dir=work / "logs" / s.name,
                                    timeout_s=300 if s.mode == "lockstep" else 400,
                                    during=during)
        finally:
            for w in watcher:
                w.close()
        wall = time.monotonic() - t1
        dropped = link.dropped() if kind == "loss" else None
    res.notes.append(f"the two-host run took {wall:.1f} s")
    if codes.get(PLANT) != 0:
        res.notes.append(f"FAIL: the plant exited {codes.get(PLANT)}")
    if dropped is not None:
        res.notes.append(f"packets dropped on the link: {dropped['a']} into host a, "
                         f"{dropped['b']} into host b")
        if min(dropped.values()) == 0:
            res.notes.append("FAIL: the loss did not cross the link both ways")
    if "cycle" in injected:
        what = f"link down {fault_scenarios.STOP_S} s" if kind == "down" else "host b removed"
        res.notes.append(f"{what} at cycle {injected['cycle']}")
    try:
        r = BagReader(bag)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            statuses = [m.msg for m in r.messages([topics.RUN_STATUS])]
            meas = r.by_cycle(topics.MEASUREMENT)
            sup = r.by_cycle(topics.SUPERVISOR_STATUS)
            refs = r.by_cycle(topics.REFERENCE)
    except Exception as exc:  # noqa: BLE001 (reported as a failure of the scenario)
        res.notes.append(f"FAIL: bag unreadable: {exc}")
        res.verdict = "FAIL: " + "; ".join(fault_scenarios.judge(s, res))
        return res
    fault_scenarios.read_status(res, statuses[-1] if statuses and statuses[-1].done else None)
    ran = statuses[-1].cycles if statuses else 0
    res.lost_cycles = ran - len([c for c in meas if c < ran])
    at = injected.get("cycle", fault_at)
    devs = [abs(meas[c].torque_nm - refs[c].torque_ref_nm)
            for c in range(at + fault_scenarios.WINDOW[0], at + fault_scenarios.WINDOW[1] + 1)
            if c in meas and c in refs]
    res.max_torque_dev_nm = round(max(devs), 1) if devs else None
    if kind == "down":
        last = [meas[c].command_source for c in range(max(1, ran - LAST_ON_PRIMARY), ran)
                if c in meas]
        res.notes.append(f"the NMPC held the last {LAST_ON_PRIMARY} cycles"
                         if last and set(last) == {s.controller} else
                         f"FAIL: the last {LAST_ON_PRIMARY} cycles were not all the NMPC's "
                         f"({sorted(set(last))})")
    if kind == "gone" and "cycle" in injected:
        after = {meas[c].command_source for c in meas if c > injected["cycle"] + 50 and c < ran}
        end = sup[max(sup)] if sup else None
        said = (end is not None and end.active != s.controller and not end.primary_alive)
        res.notes.append(f"the supervisor's last status: {end.active} active, primary alive "
                         f"{end.primary_alive}, '{end.reason}'" if end is not None else
                         "FAIL: no supervisor status in the bag")
        if after - {FALLBACK}:
            res.notes.append(f"FAIL: sources after the host left: {sorted(after)}")
        if not said:
            res.notes.append("FAIL: the supervisor's last status does not say the NMPC is gone")
    if one_host is not None:
        bad = _same_measurements(BagReader(one_host), r, ran)
        res.notes.append(f"every measurement equals the one-host run's ({ran} cycles)" if not bad
                         else f"FAIL: {len(bad)} fields differ from the one-host run: {bad[:3]}")
    bad = fault_scenarios.judge(s, res)
    res.verdict = "pass" if not bad else "FAIL: " + "; ".join(bad)
    res.wall_s = round(time.monotonic() - t0, 1)
    return res


def _watch(domain: int, at: int) -> int:
    """The watcher: a monitor node on host a. Prints `at K` once it hears cycle K >= `at`,
    `done K` when the run ends; leaves when the run is done or its input closes."""
    mon = Collector(domain, WATCHER, listen={topics.MEASUREMENT: EngineMeasurement})
    closed = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
    said = False

    def poll():
        nonlocal said
        m = mon.messages[topics.MEASUREMENT]
        if not said and m and m[-1].cycle >= at:
            print(f"at {m[-1].cycle}", flush=True)
            said = True
    try:
        mon.spin_until(lambda: mon.run_status is not None or closed.is_set(), 3600, poll)
        if mon.run_status is not None:
            print(f"done {mon.run_status.cycles}", flush=True)
    finally:
        mon.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m engine_mpc.faults_net")
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("watch", help="the fault suite's watcher on host a")
    w.add_argument("--domain-id", type=int, required=True)
    w.add_argument("--at", type=int, default=0)
    args = ap.parse_args(argv)
    return _watch(args.domain_id, args.at)


if __name__ == "__main__":
    sys.exit(main())
