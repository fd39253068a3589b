"""`engine-mpc launch` of the plant demo graph: a whole run, a node killed mid-run (the run goes
on, and the launch ends naming it, non-zero; the killed recorder's bag reads to its last chunk
and `reindex` repairs it), and Ctrl-C."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from engine_common import topics
from engine_common.bag import BagReader
from procs import child_pid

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
    proc = launch(domain_id, f"bag:={bag}")     # the whole 1476-cycle profile: long enough
    try:
        pid = child_pid(proc.pid, "bag_recorder")
        wait_for_file(bag / "killed_0.mcap", 40_000)   # several chunks written
        os.kill(pid, signal.SIGKILL)
        # as ros2 launch: the run goes on to its end without the recorder, then says so
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "bag_recorder" in err and "SIGKILL" in err, err
    assert "[launch] node 'bag_recorder' died: killed by SIGKILL" in out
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
