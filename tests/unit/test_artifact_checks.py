"""Every artifact is verified at load: a damaged or edited file is refused with one line that
names it, never a traceback, and the closed-loop runner refuses it before any graph starts."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine_lstm.artifact import DEFAULT_ARTIFACT, ArtifactError, file_sha256, load_artifact

BIN = Path(sys.executable).parent


def _copy(tmp_path) -> Path:
    art = tmp_path / "lstm"
    shutil.copytree(DEFAULT_ARTIFACT, art)
    return art


def _rehash(art: Path) -> None:
    """What an editor of the weights would do to get past the hash check."""
    meta = json.loads((art / "model.json").read_text())
    meta["weights_sha256"] = file_sha256(art / "weights.npz")
    (art / "model.json").write_text(json.dumps(meta))


def _with_nan(art: Path) -> None:
    with np.load(art / "weights.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["a.lstm_Whh"] = arrays["a.lstm_Whh"].copy()
    arrays["a.lstm_Whh"][3, 4] = np.nan
    np.savez(art / "weights.npz", **arrays)


def _truncate(art: Path) -> None:
    data = (art / "weights.npz").read_bytes()
    (art / "weights.npz").write_bytes(data[: len(data) // 2])


def test_the_committed_artifact_verifies():
    assert load_artifact(DEFAULT_ARTIFACT).arch.n_lstm == 26


@pytest.mark.parametrize("damage, rehash, expected", [
    (_with_nan, False, "does not match the SHA-256"),
    (_with_nan, True, "'a.lstm_Whh' holds non-finite values"),
    (_truncate, False, "does not match the SHA-256"),
    (_truncate, True, "unreadable weights file"),
])
def test_a_damaged_lstm_artifact_is_refused_with_one_line(tmp_path, damage, rehash, expected):
    art = _copy(tmp_path)
    damage(art)
    if rehash:
        _rehash(art)
    with pytest.raises(ArtifactError, match=expected) as info:
        load_artifact(art)
    assert "\n" not in str(info.value) and str(art) in str(info.value)


def test_a_wrong_shape_is_refused(tmp_path):
    art = _copy(tmp_path)
    meta = json.loads((art / "model.json").read_text())
    meta["architecture"]["n_lstm"] = 25
    (art / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ArtifactError, match="has shape"):
        load_artifact(art)


def test_the_runner_refuses_a_nan_weight_model_before_starting(tmp_path):
    art = _copy(tmp_path)
    _with_nan(art)
    _rehash(art)
    r = subprocess.run([str(BIN / "engine-mpc"), "run", "--controllers", "nmpc", "--artifact",
                        str(art), "--out", str(tmp_path / "bags"), "--cycles", "5"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "cannot run 'nmpc'" in r.stderr and "non-finite" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "bags" / "paper_1500_nmpc").exists()


@pytest.mark.parametrize("node", ["state_estimator_node", "nmpc_node"])
def test_the_lstm_nodes_refuse_a_truncated_weights_file(tmp_path, node, domain_id):
    art = _copy(tmp_path)
    _truncate(art)
    r = subprocess.run([str(BIN / node), "--ros-args", "-p", f"artifact:={art}"],
                       capture_output=True, text=True, timeout=60,
                       env={**__import__("os").environ, "ROS_DOMAIN_ID": str(domain_id)})
    assert r.returncode != 0
    out = r.stdout + r.stderr
    assert "does not match the SHA-256" in out
    assert "Traceback" not in out and "BadZipFile" not in out
