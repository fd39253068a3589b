"""A lockstep graph that hangs mid-run (the plant stopped, as a deadlocked node would be) fails
its run after --stall-timeout, with the cycle it stalled at, instead of holding the job for the
run's 30 min timeout; what was recorded stays in the bag."""
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.procgraph import child_pid, isolated_env

BIN = Path(sys.executable).parent


def test_a_run_whose_graph_stops_advancing_fails_after_the_stall_timeout(tmp_path, domain_id):
    proc = subprocess.Popen(
        [str(BIN / "engine-mpc"), "run", "--profiles", "paper_1500", "--controllers", "ecu",
         "--out", str(tmp_path), "--no-compare", "--domain-id", str(domain_id),
         "--stall-timeout", "3"],
        env=isolated_env(domain_id), stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines: queue.Queue = queue.Queue()     # read on a thread: no read here can hang the test
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stderr], daemon=True).start()
    plant, seen = [], []
    try:
        deadline = time.monotonic() + 120
        while not plant and time.monotonic() < deadline:   # the first progress line: it runs
            try:
                seen.append(lines.get(timeout=1.0))
            except queue.Empty:
                continue
            if " cycle " in seen[-1] and "/1476" in seen[-1]:
                plant = [child_pid(proc.pid, "engine_sim_node", timeout=10)]
        assert len(plant) == 1, (plant, "".join(seen))
        os.kill(plant[0], signal.SIGSTOP)
        t_stop = time.monotonic()
        rc = proc.wait(120)
        waited = time.monotonic() - t_stop
        time.sleep(0.5)
        while not lines.empty():
            seen.append(lines.get())
        err = "".join(seen)
    finally:
        for pid in plant:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 1, err
    assert "paper_1500_ecu: no new cycle for 3 s (the graph stalled after cycle" in err, err
    assert "0 of 1 run(s) done" in err
    assert waited < 60, waited     # the stall (3 s) and the graph's stop, not the 30 min timeout
    # what was recorded before the stall is kept
    assert len(BagReader(tmp_path / "paper_1500_ecu").by_cycle(topics.MEASUREMENT)) > 10
