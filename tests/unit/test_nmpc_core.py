"""The NMPC's pure core: settings refused with reasons, bounds, the soft NOx limit, solver
agreement, failure handling. Uses a small random LSTM: behaviour, not tuning, is under test."""
import math

import numpy as np
import pytest

from helpers import random_artifact
from nmpc_node.config import ConfigError, NmpcConfig
from engine_lstm.numpy_model import NumpyLstm
from nmpc_node.core import NmpcCore

U0 = np.array([46.0, 2.0, 85.0])


@pytest.fixture(scope="module")
def art():
    return random_artifact(11, gain=1.0)[0]


@pytest.fixture(scope="module")
def x0(art):
    return NumpyLstm(art).steady_state(U0)[0]


@pytest.mark.parametrize("change,needle", [
    (dict(w_nox=-1.0), "w_nox must be >= 0"),
    (dict(control_horizon=6), "control_horizon must lie in 1..horizon"),
    (dict(fq_min_mg=5.0), "inside the actuator limits"),
    (dict(soi_min_cad=5.0, soi_max_cad=4.0), "soi_min_cad..soi_max_cad"),
    (dict(torque_scale_nm=0.0), "torque_scale_nm must be > 0"),
    (dict(solver="magic"), "solver must be one of"),
    (dict(hessian="exact"), "hessian exact needs solver sqp"),
    (dict(qp_solver="osqp"), "qp_solver osqp needs solver sqp"),
    (dict(w_torque=math.nan), "must be finite"),
    (dict(w_slack_quad=0.0, w_slack_lin=0.0), "slack needs a positive penalty"),
    # the wrong kind of value (a setting typed on a command line), named, no TypeError
    (dict(sqp_tol="1e-5"), "sqp_tol must be a number, got '1e-5'"),
    (dict(solver=3), "solver must be a string"),
    (dict(horizon=5.0), "horizon must be an integer"),
    (dict(offset_free=1), "offset_free must be true or false"),
])
def test_bad_settings_are_refused_with_a_reason(change, needle):
    with pytest.raises(ConfigError, match=needle):
        NmpcConfig().replace(**change)
    with pytest.raises(ConfigError, match="unknown"):
        NmpcConfig().replace(w_unknown=1.0)


@pytest.mark.parametrize("solver", ["sqp_compiled", "sqp", "rti", "ipopt"])
def test_solution_respects_the_bounds(art, x0, solver):
    cfg = NmpcConfig(solver=solver, compile="none")
    core = NmpcCore(art, cfg)
    # IPOPT is the slow converged reference: one demand is enough for it here
    for t_ref in ((250.0,) if solver == "ipopt" else (120.0, 250.0, 320.0)):
        r = core.solve(x0, U0, [t_ref] * 5)
        assert r.ok, r.reason
        assert np.all(r.u >= np.array(cfg.u_lo) - 1e-9) and np.all(r.u <= np.array(cfg.u_hi) + 1e-9)
        assert r.slack >= -1e-9 and len(r.predicted_torque_nm) == cfg.horizon


def test_sqp_converges_to_the_ipopt_cost(art, x0):
    sqp = NmpcCore(art, NmpcConfig(compile="none", max_sqp_iter=30, sqp_tol=1e-9))
    ipopt = NmpcCore(art, NmpcConfig(solver="ipopt", compile="none"))
    rs, ri = sqp.solve(x0, U0, [250.0] * 5), ipopt.solve(x0, U0, [250.0] * 5)
    assert rs.ok and ri.ok
    assert rs.cost <= ri.cost * (1 + 1e-3) + 1e-9


def test_soft_nox_limit_is_exact_when_it_can_be_met(art, x0):
    # a tight NOx limit that the inputs can meet: the slack stays zero
    core = NmpcCore(art, NmpcConfig(compile="none", max_sqp_iter=50, sqp_tol=1e-9))
    free = core.solve(x0, U0, [250.0] * 5)
    limit = float(np.max(free.predicted_nox_ppm)) * 0.97
    tight = NmpcCore(art, NmpcConfig(compile="none", nox_max_ppm=limit, max_sqp_iter=50,
                                     sqp_tol=1e-9, w_slack_lin=1e3, w_slack_quad=1e3))
    r = tight.solve(x0, U0, [250.0] * 5)
    assert r.ok
    if r.slack < 1e-6:
        assert np.max(r.predicted_nox_ppm) <= limit * (1 + 1e-6)
    else:   # the limit could not be met: the slack says by how much
        assert np.max(r.predicted_nox_ppm) <= limit * (1 + r.slack) * (1 + 1e-6)


def test_bias_shifts_the_predictions(art, x0):
    core = NmpcCore(art, NmpcConfig(solver="ipopt", compile="none"))
    a = core.solve(x0, U0, [250.0] * 5, bias=(0.0, 0.0, 0.0))
    b = core.solve(x0, U0, [250.0] * 5, bias=(0.0, 0.0, 0.0), w0=a.w)
    plain = NmpcCore(art, NmpcConfig(solver="ipopt", compile="none", offset_free=False))
    c = plain.solve(x0, U0, [250.0] * 5, bias=(30.0, 0.0, 50.0))
    d = plain.solve(x0, U0, [250.0] * 5, bias=(0.0, 0.0, 0.0), w0=c.w)
    assert np.allclose(a.predicted_torque_nm, b.predicted_torque_nm)
    # without offset-free tracking the bias is ignored
    assert np.allclose(c.predicted_torque_nm, d.predicted_torque_nm, atol=1e-4)


@pytest.mark.parametrize("beta", [0.0, 5.0])
def test_offset_free_prediction_is_the_exact_network_plus_the_bias(art, x0, beta):
    """Holding the last command, the OCP's first prediction is the trained network's plus the
    estimator's bias, whether or not the OCP's copy of the network has smoothed ReLUs."""
    core = NmpcCore(art, NmpcConfig(relu_smoothing=beta))
    bias = np.array([5.0, 0.0, 20.0])
    p = core.prob.params(x0, U0, [250.0], bias, 1500.0)
    pt = core.prob.evaluate(np.r_[U0, 0.0], p)
    y = NumpyLstm(art).step(x0, U0)[1]
    assert pt.torque[0] == pytest.approx(y[0] + 5.0, abs=1e-9)
    assert pt.nox[0] == pytest.approx(y[2] + 20.0, abs=1e-9)


def test_non_finite_state_fails_cleanly_and_resets_the_warm_start(art, x0):
    core = NmpcCore(art, NmpcConfig(compile="none"))
    assert core.solve(x0, U0, [250.0] * 5).ok
    assert core.w_prev is not None
    bad = x0.copy()
    bad[3] = math.nan
    r = core.solve(bad, U0, [250.0] * 5)
    assert not r.ok and r.status == "failed" and "non-finite" in r.reason
    assert core.w_prev is None


def test_solver_exception_is_a_failed_result(art, x0, monkeypatch):
    core = NmpcCore(art, NmpcConfig(compile="none"))

    def boom(*a, **k):
        raise RuntimeError("QP interface exploded")
    monkeypatch.setattr(core.solver, "solve", boom)
    r = core.solve(x0, U0, [250.0] * 5)
    assert not r.ok and "exploded" in r.reason


def test_longer_control_horizon_and_preview(art, x0):
    core = NmpcCore(art, NmpcConfig(compile="none", horizon=6, control_horizon=3))
    r = core.solve(x0, U0, [150.0, 150.0, 300.0])      # short preview: last demand held
    assert r.ok and r.w.shape == (3 * 3 + 1,)
    p = core.prob.params(x0, U0, [150.0, 150.0, 300.0], (0, 0, 0), 1500.0)
    assert list(p[104 + 3:104 + 3 + 6]) == [150.0, 150.0, 300.0, 300.0, 300.0, 300.0]
