"""`engine-mpc launch` of the plant demo graph: a whole run, a node killed mid-run (the run goes
on, and the launch ends naming it, non-zero; the killed recorder's bag reads to its last chunk
and `reindex` repairs it), and Ctrl-C."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.procgraph import child_pid

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "ros_ws" / "launch" / "plant_demo.launch.yaml"
BIN = Path(sys.executable).parent


def launch(domain, *args):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen([str(BIN / "engine-mpc"), "launch", str(DEMO), "--domain-id",
                             str(domain), *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for_file(path: Path, min_size: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= min_size:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {min_size} bytes")


def test_whole_run_ends_cleanly_with_the_bag_closed(domain_id, tmp_path):
    bag = tmp_path / "demo"
    proc = launch(domain_id, "cycles:=60", f"bag:={bag}", "--set", "fixed_command_node.fq_mg=50.0")
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 0, out[-3000:] + err
    assert "[engine_sim_node] " in out and "[bag_recorder] " in out and "[reference_node] " in out
    assert "[launch] node 'engine_sim_node' finished" in out
    r = BagReader(bag)
    assert r.complete
    meas = r.by_cycle(topics.MEASUREMENT)
    assert sorted(meas) == list(range(61))
    assert meas[60].fq_mg == 50.0 and meas[0].fq_mg == 46.0     # --set reached the controller


def test_killed_node_ends_the_launch_naming_it_and_its_bag_is_repaired(domain_id, tmp_path):
    bag = tmp_path / "killed"
    # the whole 1476-cycle profile: long enough; the plant holds the run 2 s for a recorder
    proc = launch(domain_id, f"bag:={bag}", "--set", "engine_sim_node.recorder_wait_s=2.0")
    try:
        pid = child_pid(proc.pid, "bag_recorder")
        wait_for_file(bag / "killed_0.mcap", 40_000)   # several chunks written
        os.kill(pid, signal.SIGKILL)
        # not respawned (the demo's launch file does not ask for it): the lockstep plant holds
        # the run its recorder_wait_s for one, then goes on to its end without it, and the
        # launch says so, as ros2 launch
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "bag_recorder" in err and "SIGKILL" in err, err
    assert "[launch] node 'bag_recorder' died: killed by SIGKILL" in out
    assert "holding the run up to 2 s for a respawned one" in out + err
    assert "no recorder came back within 2 s" in out + err
    r = BagReader(bag)
    assert not r.complete and r.message_count > 0
    cycles = [m.msg.cycle for m in r.messages([topics.MEASUREMENT])]
    assert cycles and cycles == list(range(len(cycles)))
    kept = r.message_count
    rx = subprocess.run([str(BIN / "engine-mpc"), "bag", "reindex", str(bag)], capture_output=True,
                        text=True, timeout=60)
    assert rx.returncode == 0, rx.stderr
    fixed = BagReader(bag)
    assert fixed.complete and fixed.message_count == kept
    assert (bag / "metadata.yaml").exists()
    info = subprocess.run([str(BIN / "engine-mpc"), "bag", "info", str(bag)], capture_output=True,
                          text=True, timeout=60)
    assert f"Messages:          {kept}" in info.stdout


def test_ctrl_c_stops_every_node_and_closes_the_bag(domain_id, tmp_path):
    bag = tmp_path / "interrupted"
    proc = launch(domain_id, f"bag:={bag}")
    wait_for_file(bag / "interrupted_0.mcap", 20_000)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out[-2000:] + err
    assert "[launch] interrupted: stopping all nodes" in out
    r = BagReader(bag)
    assert r.complete and r.message_count > 0       # the recorder closed it on SIGINT
    # the plant said why the run ended, and the recorder (stopped after it) kept that
    last = [m.msg for m in r.messages([topics.RUN_STATUS])][-1]
    assert last.done and last.outcome == "aborted" and "interrupted" in last.reason


def test_a_run_with_a_miss_ends_the_launch_non_zero(domain_id, tmp_path):
    # the controller's reply to cycle 10 is lost and the plant gives up after 0.3 s: one miss
    proc = launch(domain_id, "cycles:=20", "record:=false",
                  "--set", "engine_sim_node.lockstep_timeout_s=0.3",
                  "--set", "engine_sim_node.resend_period_s=5.0",
                  "--set", "engine_sim_node.linger_s=3.0",   # time for the launcher to hear it
                  "--set", "fixed_command_node.drop_cycles=['10']")
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 1, out[-2000:] + err
    assert "the run ended with 1 miss(es), not reproducible" in err
    assert "[launch] run status: 21 measurements, 1 misses" in out


def _stall_recorder_in_real_time(domain, bag, depth):
    """A real-time run at 1x (80 ms cycles) whose recorder is stopped (SIGSTOP) for 2 s from
    cycle 20. Returns (launch rc, stdout, stderr, the plant's last run status)."""
    from engine_common.monitor import Collector
    from engine_interfaces.msg import EngineMeasurement
    proc = launch(domain, "cycles:=100", f"bag:={bag}",
                  "--set", "engine_sim_node.mode=realtime",
                  "--set", "engine_sim_node.real_time_factor=1.0",
                  "--set", f"bag_recorder.depth={depth}")
    col = Collector(domain, "mon", {topics.MEASUREMENT: EngineMeasurement})
    try:
        pid = child_pid(proc.pid, "bag_recorder")
        assert col.spin_until(lambda: len(col.messages[topics.MEASUREMENT]) >= 20, 60), \
            "the run never reached cycle 20"
        os.kill(pid, signal.SIGSTOP)
        stopped_at = time.monotonic()
        col.spin_until(lambda: False, 2.0)
        os.kill(pid, signal.SIGCONT)
        status = col.wait_done(30.0)
        out, err = proc.communicate(timeout=60)
    finally:
        col.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    meas = col.messages[topics.MEASUREMENT]
    during = [m for m, t in zip(meas, col.arrival[topics.MEASUREMENT])
              if stopped_at <= t <= stopped_at + 2.0]
    return proc.returncode, out, err, status, during


def _stalled_run(domain_id, tmp_path, depth):
    """_stall_recorder_in_real_time once; returns (bag, rc, stdout, stderr, status, during, the
    bag's measurement cycles). No second run: the probe heard 0 or 1 measurements during the
    stall, with one plant overrun, while shared memory was in use (rmw_fastrtps adds it under
    LOCALHOST): the recorder, stopped while it held its port's lock, held the plant's writer."""
    bag = tmp_path / "stalled"
    rc, out, err, status, during = _stall_recorder_in_real_time(domain_id, bag, depth)
    got = sorted(BagReader(bag).by_cycle(topics.MEASUREMENT)) if bag.exists() else []
    return bag, rc, out, err, status, during, got


@pytest.mark.wallclock
def test_a_stalled_recorder_never_slows_a_real_time_run_and_what_it_missed_is_said(domain_id,
                                                                                  tmp_path):
    # the recorder's queue holds 3 measurements: a 2 s stall (25 cycles) overflows it, the loop
    # does not wait, and the recorder says which cycles its bag misses
    bag, rc, out, err, status, during, got = _stalled_run(domain_id, tmp_path, depth=3)
    assert rc == 0, out[-2000:] + err
    assert status is not None and status.done and status.misses == 0, status
    assert len(during) >= 20          # the plant went on at its pace while the recorder slept
    r = BagReader(bag)
    assert r.complete
    assert got[0] == 0 and got[-1] == 100, (got[-5:], out[-3000:])
    missing = sorted(set(range(101)) - set(got))
    if missing:
        assert f"{topics.MEASUREMENT} missed: {len(missing)} cycle(s)" in out, out[-2000:]
    else:
        assert "missed:" not in out


@pytest.mark.wallclock
def test_a_stalled_recorder_with_its_default_queue_loses_nothing_in_real_time(domain_id,
                                                                               tmp_path):
    bag, rc, out, err, status, during, got = _stalled_run(domain_id, tmp_path, depth=1000)
    assert rc == 0, out[-2000:] + err
    assert status.done and status.misses == 0 and len(during) >= 20, (status, out[-3000:])
    assert got == list(range(101))
    assert "missed:" not in out
