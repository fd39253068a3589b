"""Imitation policy: artifact, numpy form vs torch form, the pure core (bounds, NaN hold), the
feature definition and the table export from a bag."""
import json
import math

import numpy as np
import pytest
import torch

from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from imitation_node.core import ImitationCore
from imitation_node.features import FEATURE_NAMES, features
from imitation_node.policy import (NumpyPolicy, PolicyArchitecture, PolicyArtifact, PolicyError,
                                   load_policy)
from imitation_node.torch_policy import TorchPolicy

X_MEAN = np.array([230.0, 0.0, 350.0, 1.8e5, 1500.0])
X_STD = np.array([60.0, 25.0, 120.0, 3e4, 170.0])


def random_policy(seed=0, gain=2.0, y_mean=(45.0, 4.0, 85.0), y_std=(10.0, 3.0, 8.0)):
    torch.manual_seed(seed)
    net = TorchPolicy(PolicyArchitecture()).double()
    with torch.no_grad():   # larger than the default init, so every nonlinearity is exercised
        for p in net.parameters():
            p.mul_(gain)
    return PolicyArtifact(PolicyArchitecture(), X_MEAN.copy(), X_STD.copy(), np.array(y_mean),
                          np.array(y_std), net.export()), net


def inputs(rng, n):
    return rng.normal(X_MEAN, X_STD, (n, 5))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_numpy_form_equals_torch_form_from_random_states(seed):
    art, net = random_policy(seed)
    rng = np.random.default_rng(seed)
    X = inputs(rng, 400)
    h0, c0 = rng.uniform(-1, 1, 32), rng.normal(0, 2, 32)
    y_torch = net.run_physical(art, X, h0, c0)
    y_np = NumpyPolicy(art).simulate(X, h0, c0)
    assert np.max(np.abs(y_np - y_torch)) <= 1e-9 * max(1.0, np.max(np.abs(y_torch)))
    # and from the zero state, as a run starts
    assert np.allclose(NumpyPolicy(art).simulate(X), net.run_physical(art, X), atol=1e-9, rtol=0)


def test_artifact_round_trip_keeps_weights_and_identity(tmp_path):
    art, _ = random_policy()
    art.save(tmp_path / "p")
    back = load_policy(tmp_path / "p")
    assert back.identity == art.identity
    X = inputs(np.random.default_rng(3), 50)
    assert np.array_equal(NumpyPolicy(back).simulate(X), NumpyPolicy(art).simulate(X))
    meta = json.loads((tmp_path / "p" / "policy.json").read_text())
    assert meta["input_names"] == list(FEATURE_NAMES) and meta["kind"] == "imitation_policy"


def _corrupt(folder, how):
    meta_path, npz_path = folder / "policy.json", folder / "weights.npz"
    if how == "no_json":
        meta_path.unlink()
    elif how == "no_npz":
        npz_path.unlink()
    elif how == "bad_json":
        meta_path.write_text("{not json")
    elif how in ("kind", "version", "inputs"):
        meta = json.loads(meta_path.read_text())
        meta.update(kind="engine_lstm") if how == "kind" else None
        meta.update(version=99) if how == "version" else None
        meta.update(input_names=["torque_nm"]) if how == "inputs" else None
        meta_path.write_text(json.dumps(meta))
    elif how in ("hash", "shape", "nan"):
        with np.load(npz_path) as d:
            arrays = dict(d)
        if how == "shape":
            arrays["lstm_Whh"] = arrays["lstm_Whh"][:, :5]
        elif how == "nan":
            arrays["fc_out_b"][0] = np.nan
        else:
            arrays["fc_out_b"][0] += 1.0
        np.savez(npz_path, **arrays)
        if how != "hash":   # keep the hash right, so the deeper check is what refuses
            from engine_lstm.artifact import file_sha256
            meta = json.loads(meta_path.read_text())
            meta["weights_sha256"] = file_sha256(npz_path)
            meta_path.write_text(json.dumps(meta))


@pytest.mark.parametrize("how,needle", [
    ("no_json", "policy.json missing"), ("no_npz", "weights.npz missing"),
    ("bad_json", "not JSON"), ("kind", "not an imitation policy"), ("version", "version 99"),
    ("inputs", "not this code's"), ("hash", "does not match"), ("shape", "has shape"),
    ("nan", "non-finite")])
def test_malformed_policy_folder_is_refused_with_the_reason(tmp_path, how, needle):
    art, _ = random_policy()
    folder = art.save(tmp_path / "p")
    _corrupt(folder, how)
    with pytest.raises(PolicyError, match=needle):
        load_policy(folder)


def test_missing_folder_is_refused(tmp_path):
    with pytest.raises(PolicyError, match="policy.json missing"):
        load_policy(tmp_path / "nothing")


def test_core_output_is_the_policy_output_inside_the_bounds():
    art, _ = random_policy(gain=0.5)
    core, ref = ImitationCore(art), NumpyPolicy(art)
    r = core.step(250.0, 300.0, 1.9e5, 260.0, 1500.0)
    y = ref.step(features(250.0, 300.0, 1.9e5, 260.0, 1500.0))
    assert not r.clipped and not r.held and r.reason == ""
    assert r.u == tuple(y)


def test_core_clips_to_the_actuator_bounds_and_says_so():
    # output means far outside the box: every output is clipped
    art, _ = random_policy(gain=0.1, y_mean=(200.0, -20.0, 10.0), y_std=(1.0, 1.0, 1.0))
    r = ImitationCore(art).step(250.0, 300.0, 1.9e5, 260.0, 1500.0)
    assert r.clipped and not r.held
    assert r.u == (FQ_MG.hi, SOI_CAD_ATDC.lo, VGT_PCT.lo)
    assert "clipped" in r.reason and "fq_mg" in r.reason and "vgt_pct" in r.reason


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", range(5))
def test_non_finite_input_holds_the_last_command_and_keeps_the_state(bad, field):
    art, _ = random_policy()
    rng = np.random.default_rng(field)
    X = inputs(rng, 30)
    core, clean = ImitationCore(art), ImitationCore(art)
    for x in X[:10]:
        last = core.step(*x).u
        clean.step(*x)
    x_bad = X[10].copy()
    x_bad[field] = bad
    r = core.step(*x_bad)
    assert r.held and r.u == last and "non-finite" in r.reason
    assert ("torque_nm", "nox_ppm", "p_man_pa", "torque_ref_nm", "speed_rpm")[field] in r.reason
    # the recurrent state was not touched: the run continues as if the bad cycle never came
    for x in X[11:]:
        assert core.step(*x).u == clean.step(*x).u


def test_non_finite_first_input_sends_the_safe_command():
    art, _ = random_policy()
    r = ImitationCore(art, safe=(30.0, 6.0, 85.0)).step(math.nan, 300.0, 1.9e5, 260.0, 1500.0)
    assert r.held and r.u == (30.0, 6.0, 85.0) and "safe" in r.reason


def test_features_are_measurement_k_and_reference_k_plus_1():
    x = features(200.0, 310.0, 1.7e5, 250.0, 1400.0)
    assert x == (200.0, 50.0, 310.0, 1.7e5, 1400.0)
    cols = np.column_stack(features(np.array([200.0, 210.0]), np.array([1.0, 2.0]),
                                    np.array([3.0, 4.0]), np.array([250.0, 200.0]),
                                    np.array([1500.0, 1600.0])))
    assert cols.shape == (2, 5) and list(cols[:, 1]) == [50.0, -10.0]


def test_profile_for_seconds_matches_the_engine_time():
    from imitation_node.collect import profile_for_seconds
    prof, dur = profile_for_seconds(100.0, seed=3)
    assert abs(dur - 100.0) < 0.2
    assert prof.speed_rpm.min() >= 1200 and prof.speed_rpm.max() <= 1800
    assert prof.torque_ref_nm.min() >= 120 and prof.torque_ref_nm.max() <= 320


def test_node_help_and_refusal_of_a_bad_policy_folder(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    exe = str(Path(sys.executable).parent / "imitation_node")
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "parameters:" in out.stdout and "policy" in out.stdout
    out = subprocess.run([exe, "--ros-args", "-p", f"policy:={tmp_path}"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "policy refused" in out.stdout + out.stderr


def test_the_compiled_policy_is_the_numpy_policy_and_without_a_compiler_numpy_runs(monkeypatch):
    from imitation_node import cpolicy
    if cpolicy.available() is not None:
        pytest.skip(f"compiled policy not buildable here: {cpolicy.available()}")
    art, _ = random_policy(4)
    rng = np.random.default_rng(4)
    X = inputs(rng, 300)
    h0, c0 = rng.uniform(-1, 1, 32), rng.normal(0, 2, 32)
    a = NumpyPolicy(art).simulate(X, h0, c0)
    comp = cpolicy.CompiledPolicy(art)
    b = comp.simulate(X, h0, c0)
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    ref = NumpyPolicy(art)
    ref.simulate(X, h0, c0)
    for got, want in zip(comp.state, ref.state):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    core = ImitationCore(art)
    assert core.backend == "compiled" and core.backend_note == ""
    # no compiler: the numpy form, and the core says why
    cpolicy._load.cache_clear()
    monkeypatch.setattr(cpolicy.cbuild, "compiler", lambda: None)
    monkeypatch.setattr(cpolicy.cbuild, "CACHE", cpolicy.cbuild.CACHE / "none-here")
    fallback = ImitationCore(art)
    assert fallback.backend == "numpy" and "no C compiler" in fallback.backend_note
    with pytest.raises(RuntimeError, match="not available"):
        ImitationCore(art, backend="compiled")
    assert ImitationCore(art, backend="numpy").step(250.0, 400.0, 1.9e5, 255.0, 1500.0).u == \
        fallback.step(250.0, 400.0, 1.9e5, 255.0, 1500.0).u
    cpolicy._load.cache_clear()      # the next test finds the compiled form again


def test_the_teachers_identity_is_what_it_does(monkeypatch):
    """collect-imitation keeps a recorded segment only for the same teacher: its identity is the
    hash of its commands on a fixed loop, the same on every call, another for another model or
    other settings (no list of source files to keep by hand)."""
    from imitation_node import collect
    paper = collect.teacher_identity()
    assert paper == collect.teacher_identity() and len(paper["nmpc_behaviour_sha256"]) == 16
    speed = collect.teacher_identity(teacher="nmpc_speed")
    assert speed["controller"] == "nmpc_speed"
    assert speed["lstm"] != paper["lstm"]
    assert speed["nmpc_behaviour_sha256"] != paper["nmpc_behaviour_sha256"]
    # a retuned configuration is another teacher
    real = collect.config_of
    monkeypatch.setattr(collect, "config_of", lambda c: real(c).replace(w_nox=2 * real(c).w_nox))
    retuned = collect.teacher_identity()
    assert retuned["lstm"] == paper["lstm"]
    assert retuned["nmpc_behaviour_sha256"] != paper["nmpc_behaviour_sha256"]
