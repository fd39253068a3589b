"""`engine-mpc reproduce --quick`: the whole pipeline at tiny sizes into a scratch folder, end to
end; a second call finds every step current; a changed input reruns only what depends on it."""
import json
import subprocess
import sys
from pathlib import Path

from engine_common.procgraph import isolated_env
from engine_mpc.reproduce import REPO

BIN = Path(sys.executable).parent


def reproduce(domain, *args, timeout=600):
    return subprocess.run([str(BIN / "engine-mpc"), "reproduce", *args], env=isolated_env(domain),
                          capture_output=True, text=True, timeout=timeout)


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
