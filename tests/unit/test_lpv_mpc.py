"""The LPV-MPC's pure parts: the LPV-ARX fit recovers a known load-varying system, its horizon
predictions are the model's own recursion, bad identification data and damaged model files are
refused with the reason, the QP is the NMPC's problem (its optimum checked against a brute-force
search), and a failed QP holds the last good command."""
import json
import math
from dataclasses import fields

import numpy as np
import pytest

from engine_lstm.artifact import DEFAULT_ARTIFACT as LSTM, load_artifact
from lpv_mpc_node.core import (ConfigError, LpvConfig, LpvController, LpvEstimator, LpvMpcCore)
from lpv_mpc_node.identify import lstm_multistep, validate
from lpv_mpc_node.model import (DEFAULT_MODEL, SPEED_MODEL, LpvModelError, Structure, identify, load_model,
                                multistep_predictions)


def known_system(n=6000, seed=0, segments=4):
    """A load-varying ARX plant (na 1, nb 2) whose gains depend on the previous torque, driven by
    held random inputs in the actuator box."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([10.0, -2.0, 70.0]), np.array([80.0, 11.0, 100.0])
    U = np.empty((n, 3))
    k = 0
    while k < n:
        hold = rng.integers(2, 30)
        U[k:k + hold] = lo + (hi - lo) * rng.random(3)
        k += hold
    Y = np.zeros((n, 3))
    seg = np.repeat(np.arange(segments), n // segments)
    Y[0] = [300.0, 1.5e5, 400.0]
    for k in range(1, n):
        if seg[k] != seg[k - 1]:
            Y[k] = Y[k - 1]
            continue
        load = (Y[k - 1, 0] - 300.0) / 150.0
        Y[k, 0] = 0.6 * Y[k - 1, 0] + (6.0 + 1.0 * load) * U[k, 0] - 2.0 * U[k, 1] + 20.0
        Y[k, 1] = 0.8 * Y[k - 1, 1] + 400.0 * U[k, 0] + 300.0 * U[k, 2] + 5e3
        Y[k, 2] = 0.5 * Y[k - 1, 2] + 4.0 * U[k, 0] + (20.0 + 5.0 * load) * U[k, 1] \
            - 1.0 * U[k - 1, 2] + 50.0
    return U, Y, seg


@pytest.fixture(scope="module")
def fitted():
    U, Y, seg = known_system()
    train = np.arange(len(U)) < 4500
    return identify(U, Y, seg, train, Structure(na=1, nb=2, degree=1, ridge=0.0)), U, Y, seg


def test_the_fit_recovers_a_known_load_varying_system(fitted):
    m, U, Y, seg = fitted
    ks, Yh = multistep_predictions(m, U, Y, seg, np.arange(len(U)) >= 4500, steps=1)
    assert np.max(np.abs(Yh[:, 0] - Y[ks + 1])) < 1e-6 * np.ptp(Y, axis=0).max()
    assert max(m.metrics["train_one_step_nrmse_pct"].values()) < 1e-6


def test_horizon_predictions_are_the_models_recursion(fitted):
    m, U, Y, seg = fitted
    k, P, M = 3000, 5, 2
    z = np.r_[U[k + 1], U[k + 2]]
    g, G = m.horizon(Y[[k]], U[[k]], float(Y[k, 0]), P, M)
    # the same predictions, step by step with predict_one (the model frozen at the load of k)
    y_hist, u_hist = [Y[k]], [U[k]]
    for i in range(P):
        u = z[3 * min(i, M - 1):3 * min(i, M - 1) + 3]
        y = m.predict_one(y_hist, [u, u_hist[0]], float(Y[k, 0]))
        assert np.allclose(g[i] + G[i] @ z, y, rtol=1e-12, atol=1e-9)
        y_hist, u_hist = [y], [u]


def test_bad_identification_data_are_refused():
    U, Y, seg = known_system(n=2000)
    train = np.ones(len(U), bool)
    s = Structure()
    bad = U.copy()
    bad[123, 1] = np.nan
    with pytest.raises(LpvModelError, match=r"1 non-finite row\(s\) \(first: row 123\)"):
        identify(bad, Y, seg, train, s)
    const = U.copy()
    const[:, 2] = 85.0
    with pytest.raises(LpvModelError, match="input vgt_pct is constant"):
        identify(const, Y, seg, train, s)
    with pytest.raises(LpvModelError, match="too short: .* usable training rows"):
        identify(U[:200], Y[:200], seg[:200], train[:200], s)
    with pytest.raises(LpvModelError, match="N x 3"):
        identify(U[:, :2], Y, seg, train, s)
    with pytest.raises(LpvModelError):
        Structure(na=0)


def test_the_model_file_is_versioned_and_verified(fitted, tmp_path):
    m = fitted[0]
    path = m.save(tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert again.identity() == m.identity() and np.array_equal(again.theta, m.theta)
    d = json.loads(path.read_text())
    d["theta"][3][1] += 1e-9
    path.write_text(json.dumps(d))
    with pytest.raises(LpvModelError, match="do not match their recorded SHA-256"):
        load_model(tmp_path / "m")
    d["version"] = 99
    path.write_text(json.dumps(d))
    with pytest.raises(LpvModelError, match="version 99"):
        load_model(tmp_path / "m")
    d["version"], d["theta"][0][0] = 1, "nan"
    path.write_text(json.dumps(d).replace('"nan"', "NaN"))
    with pytest.raises(LpvModelError, match="non-finite"):
        load_model(tmp_path / "m")
    path.write_text('{"kind": "lpv_arx", ')
    with pytest.raises(LpvModelError, match="not an LPV model file"):
        load_model(tmp_path / "m")
    with pytest.raises(LpvModelError, match="no LPV model"):
        load_model(tmp_path / "none")


def test_the_committed_models_load():
    for path in (DEFAULT_MODEL, SPEED_MODEL):
        m = load_model(path)
        assert m.metrics["validation"]["lpv"]["step_5"]["torque"] < \
            m.metrics["validation"]["persistence"]["step_5"]["torque"]
    assert load_model(SPEED_MODEL).structure.speed_degree == 1
    assert "speed_degree" not in json.loads((DEFAULT_MODEL / "model.json").read_text())["structure"]


def speed_system(n=8000, seed=1, segments=4):
    """known_system's inputs, its torque gain varying with a ramped speed as well as the load."""
    U, _, seg = known_system(n, seed, segments)
    speed = 1500.0 + 400.0 * np.sin(np.arange(n) / 300.0)
    Y = np.zeros((n, 3))
    Y[0] = [300.0, 1.5e5, 400.0]
    for k in range(1, n):
        if seg[k] != seg[k - 1]:
            Y[k] = Y[k - 1]
            continue
        load, s = (Y[k - 1, 0] - 300.0) / 150.0, (speed[k] - 1500.0) / 400.0
        Y[k, 0] = 0.6 * Y[k - 1, 0] + (6.0 + 1.0 * load + 2.0 * s) * U[k, 0] - 2.0 * U[k, 1] + 20.0
        Y[k, 1] = 0.8 * Y[k - 1, 1] + 400.0 * U[k, 0] + 300.0 * U[k, 2] + 5e3 * (1.0 + 0.2 * s)
        Y[k, 2] = 0.5 * Y[k - 1, 2] + 4.0 * U[k, 0] + 20.0 * U[k, 1] - 1.0 * U[k - 1, 2] + 50.0
    return U, Y, seg, speed


def test_a_model_scheduled_on_speed_recovers_a_speed_varying_system(tmp_path):
    U, Y, seg, speed = speed_system()
    train = np.arange(len(U)) < 6000
    s1 = Structure(na=1, nb=2, degree=1, ridge=0.0, speed_degree=1)
    m = identify(U, Y, seg, train, s1, speed_rpm=speed)
    load_only = identify(U, Y, seg, train, Structure(na=1, nb=2, degree=1, ridge=0.0))
    val = np.arange(len(U)) >= 6000
    ks, Yh = multistep_predictions(m, U, Y, seg, val, steps=1, speed_rpm=speed)
    assert np.max(np.abs(Yh[:, 0] - Y[ks + 1])) < 1e-6 * np.ptp(Y, axis=0).max()
    _, Yl = multistep_predictions(load_only, U, Y, seg, val, steps=1)
    assert np.max(np.abs(Yl[:, 0, 0] - Y[ks + 1, 0])) > 1.0          # it misses the speed term
    # the estimator's one-step prediction and the horizon's are the same model, at the speed
    k = 7000
    y1 = m.predict_one(Y[[k]], U[[k + 1, k]], float(Y[k, 0]), float(speed[k + 1]))
    assert np.allclose(y1, Y[k + 1], rtol=1e-9)
    g, G = m.horizon(Y[[k]], U[[k]], float(Y[k, 0]), 1, 1, float(speed[k + 1]))
    assert np.allclose(g[0] + G[0] @ U[k + 1], Y[k + 1], rtol=1e-9)
    # the file keeps the speed's normalisation, under the hash
    path = m.save(tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert again.identity() == m.identity() and again.speed_std == m.speed_std
    d = json.loads(path.read_text())
    d["speed_std"] *= 1.01
    path.write_text(json.dumps(d))
    with pytest.raises(LpvModelError, match="SHA-256"):
        load_model(tmp_path / "m")
    del d["speed_std"]
    path.write_text(json.dumps(d))
    with pytest.raises(LpvModelError, match="speed normalisation"):
        load_model(tmp_path / "m")
    with pytest.raises(LpvModelError, match="speed is .*constant"):
        identify(U, Y, seg, train, s1, speed_rpm=np.full(len(U), 1500.0))
    with pytest.raises(LpvModelError, match="the speed of every row"):
        identify(U, Y, seg, train, s1)


def test_config_shares_the_nmpcs_problem_and_refuses_bad_values():
    from nmpc_node.config import NmpcConfig
    n, c = NmpcConfig(), LpvConfig()
    for f in ("horizon", "control_horizon", "w_torque", "w_fq", "w_du", "nox_max_ppm",
              "torque_scale_nm", "nox_scale_ppm", "fq_scale_mg", "w_slack_quad", "w_slack_lin"):
        assert getattr(c, f) == getattr(n, f), f
    assert c.u_lo == n.u_lo and c.u_hi == n.u_hi
    for bad in (dict(w_nox=-1.0), dict(horizon=0), dict(fq_min_mg=50.0, fq_max_mg=40.0),
                dict(qp_solver="nope"), dict(bias_filter=1.0), dict(w_torque=math.nan)):
        with pytest.raises(ConfigError):
            LpvConfig(**bad)
    with pytest.raises(ConfigError, match="unknown"):
        c.replace(w_noxx=1.0)


def _cost(core, hist, t_ref, u_prev, u):
    """The NMPC's cost of holding u over the horizon, the slack at its least feasible value."""
    cfg = core.cfg
    g, G = core.model.horizon(hist.y, hist.u, float(hist.y[0, 0]), cfg.horizon, 1)
    t = g[:, 0] + G[:, 0] @ u + hist.bias[0]
    nx = g[:, 2] + G[:, 2] @ u + hist.bias[2]
    s = max(0.0, float(np.max(nx / cfg.nox_max_ppm - 1.0)))
    du = (u - u_prev) / core.du_scale
    return (cfg.w_torque * np.sum(((t - t_ref) / cfg.torque_scale_nm) ** 2)
            + cfg.w_nox * np.sum((nx / cfg.nox_scale_ppm) ** 2)
            + cfg.w_fq * cfg.horizon * (u[0] / cfg.fq_scale_mg) ** 2
            + cfg.w_du * du @ du + cfg.w_slack_quad * s * s + cfg.w_slack_lin * s)


@pytest.mark.parametrize("t_ref,nox_max", [(350.0, 500.0), (520.0, 500.0), (420.0, 250.0)])
def test_the_qp_finds_the_optimum_of_the_nmpcs_problem(fitted, t_ref, nox_max):
    m, U, Y, seg = fitted
    core = LpvMpcCore(m, LpvConfig(nox_max_ppm=nox_max))
    est = LpvEstimator(m)
    for k in range(2000, 2010):
        hist = est.update(k, U[k], Y[k])
    u_prev = U[2009]
    res = core.solve(hist, [t_ref] * 5, u_prev)
    assert res.ok and res.status == "solved"
    best = _cost(core, hist, t_ref, u_prev, res.u)
    rng = np.random.default_rng(1)
    lo, hi = np.array(core.cfg.u_lo), np.array(core.cfg.u_hi)
    for _ in range(3000):            # no point of the box (near the answer or anywhere) is better
        cand = np.clip(res.u + rng.normal(0, 0.02, 3) * (hi - lo), lo, hi) if _ % 2 else \
            lo + (hi - lo) * rng.random(3)
        assert _cost(core, hist, t_ref, u_prev, cand) >= best - 1e-7 * max(1.0, best)
    assert np.all(res.u >= lo - 1e-9) and np.all(res.u <= hi + 1e-9)


def test_a_failed_qp_or_a_refused_measurement_holds_the_last_good_command(fitted):
    m, U, Y, seg = fitted
    ctrl = LpvController(LpvMpcCore(m), safe=(30.0, 6.0, 85.0), fail_cycles=[5])
    est = LpvEstimator(m)
    first = est.update(0, [float("nan"), 0, 80], Y[0])
    assert first.refused
    d = ctrl.step(1, first, [300.0] * 5)
    assert d.held and list(d.u) == [30.0, 6.0, 85.0] and "refused" in d.reason
    h = est.update(1, U[1], Y[1])
    assert h.initialized
    good = ctrl.step(2, h, [300.0] * 5, applied=U[1])
    assert not good.held
    held = ctrl.step(5, est.update(2, U[2], Y[2]), [300.0] * 5, applied=U[2])
    assert held.held and np.array_equal(held.u, good.u) and "injected" in held.reason
    gap = est.update(9, U[9], Y[9])
    assert gap.initialized and "gap" in gap.reason


def test_the_lstms_horizon_predictions_run_on_from_the_estimators_state_with_its_bias(fitted):
    """eval-lpv --steps N: the LSTM predicts from the state its estimator holds at k, so its
    step-2 prediction from k is its step-1 prediction from k+1, and with the bias (as the NMPC
    predicts) every step is moved by the estimator's bias at k."""
    m, U, Y, seg = fitted
    art = load_artifact(LSTM)
    U, Y, seg = U[:400], Y[:400], seg[:400]
    ks = np.array([100, 101, 250])
    P, bias = lstm_multistep(art, U, Y, ks, 10, seg)
    assert P.shape == (3, 10, 3) and bias.shape == (3, 3)
    assert np.array_equal(P[0, 1:], P[1, :-1])
    assert np.any(bias != 0.0)
    res = validate(m, U, Y, seg, np.arange(len(U)) >= 200, art, steps=10)
    assert res["steps"] == 10 and set(res["lstm_bias"]) == {"step_10", "steps_1_10"}
    assert res["lstm_bias"]["step_10"] != res["lstm"]["step_10"]


def test_the_controller_runs_the_scheduled_model_and_configuration():
    from lpv_mpc_node import lpv_mpc_node
    from lpv_mpc_node.core import SCHEDULED
    from lpv_mpc_node.model import CONTROLLER_MODEL
    from nmpc_node.config import DEFAULT
    assert load_model(CONTROLLER_MODEL).structure.speed_degree == 1
    declared = {p.name: p.default for p in lpv_mpc_node.PARAMS}
    assert all(declared[f.name] == getattr(SCHEDULED, f.name) for f in fields(SCHEDULED))
    # the default NMPC's moves and torque weight: the two differ in their model alone
    assert (SCHEDULED.control_horizon, SCHEDULED.w_torque) == (DEFAULT.control_horizon,
                                                               DEFAULT.w_torque)
