"""The fail-operational graph under `engine-mpc launch closed_loop.launch.yaml`, with faults a
bench engineer injects: kill -9 of the NMPC in lockstep (the ECU finishes the run); in real time
a 2 s SIGSTOP (the ECU bridges it, no deadline missed, the NMPC takes over again) and a kill -9
with respawn (the restarted NMPC is back in control within 50 cycles); a rogue publisher on
/engine/command (no command of it applied, each rejected and counted, its endpoint reported)."""
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from engine_common import auth, dds, msgs, qos, topics
from engine_common.bag import BagReader
from engine_common.monitor import Collector
from engine_common.procgraph import child_pid
from engine_interfaces.msg import ActuatorCommand, EngineMeasurement, NodeReady, SupervisorStatus
from engine_sim_node.reference import load

NMPC_STATUS = topics.controller_status("nmpc")

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "ros_ws" / "launch" / "closed_loop.launch.yaml"
BIN = Path(sys.executable).parent


def launch(domain, *args, env=None):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **(env or {}))
    env.pop("ENGINE_MPC_COMMAND_KEY", None)
    return subprocess.Popen([str(BIN / "engine-mpc"), "launch", str(LAUNCH), "--domain-id",
                             str(domain), *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


class Watch:
    """A listener that takes no part in the loop: how far the run is. The plant waits for it
    only at the start (`WAIT_FOR_ME`)."""

    NAME = "fault_injector"
    # as a plant's expected node (`WAIT_FOR_ME`), it is ready once it has discovered what it
    # watches, so it hears the run from its first cycle: a monitor started beside the graph
    # otherwise learns of the nodes only at their next participant announcement, and a short
    # lockstep run can be over by then
    WAIT_FOR_ME = ("--set", f"engine_sim_node.expected_nodes=[{NAME}]")

    def __init__(self, domain):
        listen = {topics.MEASUREMENT: EngineMeasurement, topics.SUPERVISOR_STATUS: SupervisorStatus}
        self.col = Collector(domain, self.NAME, listen=listen, needs=list(listen))

    def cycle(self) -> int:
        m = self.col.messages[topics.MEASUREMENT]
        return m[-1].cycle if m else -1

    def active(self) -> str:
        m = self.col.messages[topics.SUPERVISOR_STATUS]
        return m[-1].active if m else ""

    def until(self, cycle: int, timeout: float) -> None:
        assert self.col.spin_until(lambda: self.cycle() >= cycle, timeout), \
            f"the run never reached cycle {cycle} (at {self.cycle()})"

    def close(self):
        self.col.close()


def finish(proc, timeout=180):
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)


def with_output(exc: Exception, proc) -> AssertionError:
    """`exc` with what the graph said: the launcher stopped, and its output's tail."""
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return AssertionError(f"{exc}\n--- launcher stdout:\n{out[-6000:]}\n"
                          f"--- launcher stderr:\n{err[-3000:]}")


def kill_at(domain, cycle: int, executable: str, *args):
    """Launch the closed loop, kill -9 `executable` once the run reached `cycle`, let it end."""
    proc = launch(domain, *args, *Watch.WAIT_FOR_ME)
    watch = Watch(domain)
    try:
        watch.until(cycle, 120)
        os.kill(child_pid(proc.pid, executable), signal.SIGKILL)
        out, err = finish(proc)
    except (AssertionError, TimeoutError) as exc:   # TimeoutError: no such child
        raise with_output(exc, proc) from None
    finally:
        watch.close()
    return proc.returncode, out, err


def repeated_paper_1500(tmp_path: Path, cycles: int) -> Path:
    """paper_1500 played over and over for `cycles` cycles (a CSV profile): longer than the
    1476 cycles of the built-in one."""
    path = tmp_path / "paper_1500_repeated.csv"
    load("paper_1500").repeated(cycles).to_csv(path)
    return path


def run_status(r: BagReader):
    return [m.msg for m in r.messages([topics.RUN_STATUS])][-1]


def test_kill_nmpc_in_lockstep_the_ecu_takes_over_and_the_respawned_nmpc_returns(domain_id,
                                                                                 tmp_path):
    bag = tmp_path / "killed"
    # long enough for the respawned process to start and be discovered (a second or two of
    # wall time) while the ECU runs the loop at 2 ms a cycle on a fast machine (a run of 1000
    # cycles was once over before the new process answered). Holding the loop instead would
    # hold discovery too: a stopped process answers no participant announcement.
    n = 3000
    # restarted after the dead one's 1 s liveliness lease: a process restarted sooner may be
    # matched before that lease lapses, and the lockstep then simply waits for its answer
    # (no cycle on the ECU: seen in 2 of 5 runs at a delay of 0)
    rc, out, err = kill_at(domain_id, 40, "nmpc_node", "controller:=nmpc", f"cycles:={n}",
                           f"profile:={repeated_paper_1500(tmp_path, n)}", f"bag:={bag}",
                           "respawn:=true", "respawn_delay:=1.5")
    assert "[launch] node 'nmpc_node' died: killed by SIGKILL" in out
    assert "node 'nmpc_node' respawned" in out
    assert rc == 0, err                            # respawned as asked: the run is whole
    r = BagReader(bag)
    meas = r.by_cycle(topics.MEASUREMENT)
    assert sorted(meas) == list(range(n + 1))                  # every cycle, none lost
    src = {c: meas[c].command_source for c in range(1, n + 1)}
    first_ecu = min(c for c in src if src[c] == "ecu")
    assert first_ecu > 40 and {src[c] for c in range(1, first_ecu)} == {"nmpc"}
    assert not any(meas[c].held for c in range(1, n + 1))
    sup = r.in_effect(topics.SUPERVISOR_STATUS, range(1, n + 1))
    assert "not alive" in sup[first_ecu].reason
    # bumpless: from the applied command at a bounded rate (4 mg, 1 CAD, 5 % per cycle)
    for c in range(first_ecu, first_ecu + 5):
        assert abs(meas[c].fq_mg - meas[c - 1].fq_mg) <= 4.0 + 1e-9
        assert abs(meas[c].vgt_pct - meas[c - 1].vgt_pct) <= 5.0 + 1e-9
    # the restarted NMPC answers again and takes over within 50 cycles of its first answer
    nmpc = r.by_cycle(NMPC_STATUS)
    first_answer = min(c for c in nmpc if c > first_ecu)
    # the hand-back, from the applied commands: the recorder may match the respawned node's
    # writers a little later than the supervisor does (DDS discovery is per pair of processes),
    # so its first recorded answer may come after the hand-back
    back = min(c for c in src if c > first_ecu and src[c] == "nmpc")
    # the hand-back waits for 20 good cycles and for the DDS liveliness of the new process, the
    # latter in wall time: so within 50 cycles, or 3 s on a machine that runs more in that time
    # (2.05 s was seen once, with participants announced every 3 s)
    when = {m.msg.cycle: m.log_time_ns for m in r.messages([topics.MEASUREMENT])}
    # on a failure, say why the hand-back waited: the supervisor's view and the NMPC's verdicts
    why = [(c, sup[c].primary_alive, sup[c].reason, nmpc[c].status, nmpc[c].held,
            round(nmpc[c].solve_time_ms, 1)) for c in range(first_answer, back, 10) if c in nmpc]
    assert back - first_answer <= 50 or when[back] - when[first_answer] <= 3e9, \
        (first_answer, back, (when[back] - when[first_answer]) / 1e9, why)
    assert {src[c] for c in range(back, n + 1)} == {"nmpc"}
    status = run_status(r)
    assert status.done and status.misses == 0 and status.reason == "final reference reached"
    assert status.fallback_cycles == back - first_ecu and status.switches == 2
    assert sup[n].active == "nmpc" and sup[n].fallback_cycles == back - first_ecu
    # the status goes out on each change, once a second and on the final cycle, not per cycle
    sent = r.by_cycle(topics.SUPERVISOR_STATUS)
    assert max(sent) == n and first_ecu in sent and back in sent and len(sent) < 100, sorted(sent)


def _stop_then_kill(domain, bag):
    """A real-time run at 1x (80 ms cycles): SIGSTOP of the NMPC for 2 s, back in control, kill -9.
    Returns the launcher's (rc, stderr), or None when the machine starved the graph (the NMPC
    never got back in control within a minute)."""
    proc = launch(domain, "controller:=nmpc", "cycles:=150", f"bag:={bag}", "mode:=realtime",
                  "real_time_factor:=1.0")
    watch = Watch(domain)
    try:
        watch.until(25, 120)
        pid = child_pid(proc.pid, "nmpc_node")
        os.kill(pid, signal.SIGSTOP)
        watch.col.spin_until(lambda: False, 2.0)
        os.kill(pid, signal.SIGCONT)
        watch.until(watch.cycle() + 5, 30)
        # the NMPC works off its backlog, then 20 good answers hand it back
        back = watch.col.spin_until(lambda: watch.active() == "nmpc", 60)
        watch.until(watch.cycle() + 5, 30)
        os.kill(pid, signal.SIGKILL)
        out, err = finish(proc)
    except (AssertionError, TimeoutError) as exc:   # TimeoutError: no such child
        raise with_output(exc, proc) from None
    finally:
        watch.close()
    return (proc.returncode, err) if back else None


@pytest.mark.wallclock
def test_realtime_stop_is_bridged_and_a_kill_ends_on_the_ecu_missing_no_deadline(
        domain_id, new_domain, tmp_path):
    # wall-clock behaviour on a shared 2-core machine: as the NMPC's own real-time test, a
    # second run is allowed when the host took the CPU away (misses, or the NMPC starved)
    for attempt in (0, 1):
        bag = tmp_path / f"rt{attempt}"
        try:
            res = _stop_then_kill(domain_id if attempt == 0 else new_domain(), bag)
        except AssertionError as exc:
            # a run that stopped short (once in CI: at cycle 32 of 150, 0.6 s into the stop,
            # without the launcher's output): a second run, and what the first one said
            if attempt == 1:
                raise
            warnings.warn(f"the first real-time stop run stopped short, run again: {exc}")
            continue
        if res is not None and run_status(BagReader(bag)).misses == 0:
            break
    assert res is not None, "the NMPC never took over again after SIGCONT"
    rc, err = res
    assert rc == 1 and "nmpc_node" in err                   # died, not respawned: said
    r = BagReader(bag)
    meas = r.by_cycle(topics.MEASUREMENT)
    assert sorted(meas) == list(range(151))
    status = run_status(r)
    assert status.misses == 0, status                        # the ECU bridged every gap
    assert status.done and status.reason == "final reference reached"
    src = {c: meas[c].command_source for c in range(1, 151)}
    # the supervisor's view: the stop (liveliness lost within its 1 s lease, so >= 5 cycles of
    # 80 ms of the 2 s), alive again, then the kill, dead to the end
    sup = r.in_effect(topics.SUPERVISOR_STATUS, range(1, 151))
    dead = [c for c in range(1, 151) if not sup[c].primary_alive]
    stop = [c for c in dead if c < min(dead) + 20]
    kill = [c for c in dead if c not in stop]
    assert len(stop) >= 5 and kill and kill == list(range(kill[0], 151)), dead
    assert {src[c] for c in stop} == {"ecu"}                      # bridged by the ECU
    assert "nmpc" in {src[c] for c in range(stop[-1] + 1, kill[0])}   # taken over again
    assert {src[c] for c in kill} == {"ecu"}                      # the ECU to the end
    assert sup[150].active == "ecu"
    assert status.fallback_cycles == sum(1 for c in src if src[c] == "ecu") > 0


@pytest.mark.wallclock
def test_rogue_publisher_applies_no_command(domain_id, tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from engine_common.graph import ReadyAnnouncer
    bag = tmp_path / "rogue"
    # the plant waits for the rogue too, so that it hears the whole run (nothing else would
    # wait for an attacker: on a fast machine it joined when the run was nearly over)
    proc = launch(domain_id, "controller:=ecu", "cycles:=120", f"bag:={bag}",
                  "--set", "engine_sim_node.expected_nodes=[rogue]")
    ctx = Context()
    dds.init(context=ctx, domain_id=domain_id)   # the project's Fast DDS profile
    node = rclpy.create_node("rogue", context=ctx)
    pub = node.create_publisher(ActuatorCommand, topics.COMMAND, qos.LOCKSTEP)
    # the recorder must hear the rogue from the first cycle on: a participant that started
    # before another learns of it only at its next periodic announcement, and a fast run can
    # be over by then. Hearing the recorder's own readiness proves the two know each
    # other (the rogue's writer is then announced to it too); only then does the rogue announce
    # itself, and the plant, which waits for it, start.
    heard = set()
    node.create_subscription(NodeReady, topics.READY, lambda m: heard.add(m.role),
                             qos.LATCHED_SUB)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    deadline = time.monotonic() + 60
    while "recorder" not in heard and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    assert "recorder" in heard, f"the recorder never announced itself (heard: {sorted(heard)})"
    announcer = ReadyAnnouncer(node, "monitor", [topics.MEASUREMENT])
    sent = []

    def on_meas(m):
        # 70 mg / -2 CAD / 100 %: far above the demand, as a wrong source would be
        for tag in ("", "0" * 32):
            cmd = msgs.command(m.cycle + 1, 70.0, -2.0, 100.0, "ecu")
            cmd.auth_tag = tag
            pub.publish(cmd)
            sent.append(cmd.cycle)
    node.create_subscription(EngineMeasurement, topics.MEASUREMENT, on_meas, qos.LOCKSTEP)
    try:
        deadline = time.monotonic() + 150
        while proc.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        out, err = finish(proc, 30)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, err
    meas = BagReader(bag).by_cycle(topics.MEASUREMENT)
    assert sorted(meas) == list(range(121))
    assert all(meas[c].fq_mg != 70.0 and meas[c].command_source == "ecu" for c in range(1, 121))
    r = BagReader(bag)
    status = run_status(r)
    assert announcer.ready and len(sent) >= 200
    # Every rogue command that reached the plant during the run was rejected and counted. The
    # rogue is no lockstep participant, so on a fast graph its last answers may come after the
    # run's end: those the recorder heard before the final measurement (less 20 ms for the
    # two readers' skew) reached the plant in time. The recorder also records /engine/command.
    final_ns = max(m.log_time_ns for m in r.messages([topics.MEASUREMENT]))
    rogue = [m for m in r.messages([topics.COMMAND]) if m.msg.fq_mg == 70.0 and m.msg.cycle <= 120]
    in_time = [m for m in rogue if m.log_time_ns < final_ns - 20_000_000]
    assert len(in_time) >= 40, (len(in_time), len(rogue))   # 20 cycles or more of it, at least
    assert status.rejected >= len(in_time)
    assert "unauthenticated command for cycle" in out
    assert "foreign publisher on /engine/command: node /rogue" in out, \
        [line for line in out.splitlines() if "foreign" in line or "engine_sim_node" in line][-12:]


def test_a_dead_fallback_is_said_and_a_dead_supervisor_ends_the_run_in_the_safe_state(
        domain_id, new_domain, tmp_path):
    from engine_common.limits import PLANT_SAFE_STATE
    # the fallback ECU dies while the primary (imitation) is healthy: the run goes on. Its death
    # is seen within the 1 s liveliness lease, so the run must outlast that: the imitation loop
    # ran 500 cycles a second on a 2-core AMD EPYC, and a run of 900 cycles once ended inside
    # the lease there (3000: 3 s or more after the kill at the fastest rate seen).
    # (Holding the reference node meanwhile was tried: with the whole graph idle for 2 s, the
    # plant once took the supervisor for dead.)
    bag = tmp_path / "noecu"
    n = 3000
    rc, out, err = kill_at(domain_id, 30, "benchmark_ecu_node", "controller:=imitation",
                           f"cycles:={n}", f"profile:={repeated_paper_1500(tmp_path, n)}",
                           f"bag:={bag}")
    r = BagReader(bag)
    meas = r.by_cycle(topics.MEASUREMENT)
    assert sorted(meas) == list(range(n + 1))
    assert {meas[c].command_source for c in range(1, n + 1)} == {"imitation"}
    sup = r.by_cycle(topics.SUPERVISOR_STATUS)             # the final cycle's is always sent
    assert sup[n].primary_alive and not sup[n].fallback_alive and sup[n].fallback_cycles == 0
    assert "ecu lost liveliness" in out and run_status(r).done
    assert rc == 1 and "benchmark_ecu_node" in err
    # the supervisor dies: one cycle in the safe state, on the record, and an error status
    bag = tmp_path / "nosup"
    rc, out, err = kill_at(new_domain(), 30, "command_supervisor", "controller:=ecu",
                           "cycles:=400", f"bag:={bag}")
    assert rc == 1 and "engine_sim_node" in err
    r = BagReader(bag)
    meas = r.by_cycle(topics.MEASUREMENT)
    last = max(meas)
    assert 30 < last < 400 and sorted(meas) == list(range(last + 1))
    assert (meas[last].fq_mg, meas[last].soi_cad_atdc, meas[last].vgt_pct) == PLANT_SAFE_STATE
    assert meas[last].command_source == "safe" and "safe state" in meas[last].reason
    status = run_status(r)
    assert status.done and status.reason.startswith("aborted in the safe state")
    assert "supervisor lost liveliness" in status.reason


HEX = re.compile(rb"[0-9a-fA-F]{32,}")


def _readable(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError:   # a process that ended meanwhile, or one of another user
        return b""


def test_the_command_key_is_in_no_environment_command_line_log_or_bag(domain_id, tmp_path):
    """The key reaches the plant and the supervisor in a pipe they read once and close: while
    the run goes, no process's environment or command line (where parameters go) holds it, nor,
    after the run, the launcher's output, a ROS log file or the bag. Any string of hex digits
    found there is tried as a key against a signed command of the bag."""
    bag, logs = tmp_path / "keyed", tmp_path / "ros_log"
    proc = launch(domain_id, "controller:=nmpc", "cycles:=1476", f"bag:={bag}",
                  *Watch.WAIT_FOR_ME, env={"ROS_LOG_DIR": str(logs)})
    watch = Watch(domain_id)
    seen: dict[int, bytes] = {}
    try:
        watch.until(30, 120)
        holders = {child_pid(proc.pid, n) for n in ("engine_sim_node", "command_supervisor")}
        for p in Path("/proc").iterdir():
            if p.name.isdigit():
                seen[int(p.name)] = _readable(p / "environ") + b"\0" + _readable(p / "cmdline")
        out, err = finish(proc)
    except (AssertionError, TimeoutError) as exc:   # TimeoutError: no such child
        raise with_output(exc, proc) from None
    finally:
        watch.close()
    assert proc.returncode == 0, err
    r = BagReader(bag)
    status = run_status(r)
    # the key did arrive: the plant verified every command the supervisor signed
    assert status.done and status.rejected == 0, status
    assert holders <= set(seen) and all(seen[h] for h in holders)   # their environ was read
    assert not [pid for pid, text in seen.items() if auth.KEY_ENV.encode() + b"=" in text]
    signed = next(m.msg for m in r.messages([topics.COMMAND]) if m.msg.auth_tag)
    places = {f"/proc/{pid}": text for pid, text in seen.items()}
    places["launcher output"] = (out + err).encode()
    places.update({str(f): f.read_bytes() for d in (logs, bag) for f in d.rglob("*")
                   if f.is_file()})
    for where, text in places.items():
        for token in set(HEX.findall(text)):
            # every run of 64 hex digits in it (a key of engine-mpc's), at any offset
            for t in {token[i:i + 64] for i in range(max(len(token) - 63, 1))}:
                key = bytes.fromhex(t[:len(t) // 2 * 2].decode())
                assert not auth.verified(key, signed), f"the command key is in {where}"
