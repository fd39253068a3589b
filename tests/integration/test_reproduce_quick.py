"""`engine-mpc reproduce --quick`: the whole pipeline at tiny sizes into a scratch folder, end to
end; a second call finds every step current; a changed input reruns only what depends on it."""
import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

from engine_common.procgraph import isolated_env
from engine_mpc.reproduce import REPO

BIN = Path(sys.executable).parent
MARK = "ENGINE_MPC_TEST_REPRODUCE"


def _kill_marked(token: str) -> None:
    """Every process that inherited this call's token: the nodes run in sessions of their own."""
    mark = f"{MARK}={token}".encode()
    for env in Path("/proc").glob("[0-9]*/environ"):
        try:
            if mark in env.read_bytes().split(b"\0"):
                os.kill(int(env.parent.name), signal.SIGKILL)
        except (OSError, ValueError):
            pass


def reproduce(domain, *args, timeout=600):
    # its own session, so that a hang is killed with every process it started, and the failure
    # says at which step it hung instead of only that it timed out
    token = uuid.uuid4().hex
    proc = subprocess.Popen([str(BIN / "engine-mpc"), "reproduce", *args],
                            env=dict(isolated_env(domain), **{MARK: token}),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _kill_marked(token)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            out, err = "", "(its output could not be read)"
        raise AssertionError(f"reproduce {' '.join(args)} ran past {timeout} s; the end of its "
                             f"stderr:\n{err[-4000:]}") from None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_quick_pipeline_end_to_end_and_resumable(tmp_path, domain_id):
    out = tmp_path / "quick"
    committed = {p: p.stat().st_mtime_ns for p in
                 (REPO / "src/benchmark_ecu_node/benchmark_ecu_node/maps/ecu_maps.yaml",)}
    res = reproduce(domain_id, "--quick", "--out", str(out))
    assert res.returncode == 0, res.stderr[-4000:]
    for f in ("esm_dataset.npz", "lstm/model.json", "ecu_maps.yaml", "lpv/model.json",
              "bags/comparison/results.md"):
        assert (out / f).exists(), f
    rows = json.loads((out / "bags/comparison/results.json").read_text())
    assert {r["profile"] for r in rows} == {"paper_1500", "paper_1200", "unseen_sweep"}
    assert {"ecu", "lpv", "nmpc_speed", "nmpc", "imitation_speed"} <= \
        {r["controller"] for r in rows}
    assert all(p.stat().st_mtime_ns == t for p, t in committed.items())   # committed untouched

    again = reproduce(domain_id, "--quick", "--out", str(out))
    assert again.returncode == 0, again.stderr[-2000:]
    steps = [line for line in again.stderr.splitlines() if line.startswith("[reproduce] ")
             and "/" in line.split()[1]]
    assert steps and all("current, skipped" in line for line in steps), steps

    (out / "ecu_maps.yaml").unlink()        # a lost output: that step and what follows it rerun
    dry = reproduce(domain_id, "--quick", "--out", str(out), "--dry-run")
    state = dict(line.split()[:2] for line in dry.stdout.splitlines())
    assert state["datagen"] == "current" and state["train-model"] == "current"
    assert state["calibrate-ecu"] == "to" and state["run"] == "to"
    assert state["identify-lpv"] == "current"       # it does not depend on the maps


def test_quick_refuses_to_write_over_committed_artifacts(domain_id):
    res = reproduce(domain_id, "--quick", "--out", str(REPO / "src" / "x"), timeout=60)
    assert res.returncode == 2 and "scratch folder" in res.stderr
