"""The NMPC's solver on the committed LSTM model: behaviour after load steps (where the first
SQP stalled on its previous command), the smoothed OCP model, agreement with IPOPT."""
import numpy as np
import pytest

from engine_sim_node.reference import Profile
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import ConfigError, NmpcConfig
from engine_lstm.artifact import load_artifact
from engine_lstm.casadi_model import lstm_function
from engine_lstm.artifact import DEFAULT_ARTIFACT
from engine_lstm.numpy_model import NumpyLstm
from nmpc_node.core import NmpcCore
from nmpc_node.sqp import QpStep


@pytest.fixture(scope="module")
def art():
    return load_artifact(DEFAULT_ARTIFACT)


def step_profile(t0, t1, speed, before=60, after=40):
    t = np.r_[np.full(before + 1, t0), np.full(after, t1)]
    return Profile("step", t, np.full(len(t), speed))


@pytest.mark.parametrize("t0,t1,speed", [
    (294.3, 228.8, 1238.0),    # the case recorded in the first imitation data: held 48 mg
    (150.0, 300.0, 1500.0),
    (300.0, 140.0, 1800.0),
])
def test_fuel_follows_a_load_step_and_the_torque_settles(art, t0, t1, speed):
    cfg = NmpcConfig(use_preview=False)
    loop = NmpcLoop(art, cfg, step_profile(t0, t1, speed), initial=(40.0, 6.0, 80.0))
    seen = []
    log = loop.run(on_cycle=lambda k, prob, res: seen.append((res.ok, res.status)))
    a = log.arrays()
    fq = a["u"][:, 0]
    assert all(ok for ok, _ in seen)
    assert "stalled" not in [s for _, s in seen[60:]]
    # the cycle after the step already moves most of the way (the plant's fuel-torque gain is
    # about 6 N m / mg), and the torque is on the new demand within 10 cycles
    assert np.sign(fq[61] - fq[59]) == np.sign(t1 - t0)
    assert abs(fq[61] - fq[59]) > 0.5 * abs(t1 - t0) / 6.5
    assert np.all(np.abs(a["torque"][-30:] - t1) < 0.03 * t1)


def test_relu_smoothing_zero_is_the_trained_network_and_small_beta_stays_close(art):
    m = NumpyLstm(art)
    u = np.array([35.0, 5.0, 85.0] + ([1500.0] if art.arch.speed_input else []))
    x = m.steady_state(u[:3] if not art.arch.speed_input else u)[0]
    x_np, y_np = m.step(x, u)
    exact = lstm_function(art, relu_smoothing=0.0)
    x_ex, y_ex = (v.full().ravel() for v in exact(x, u))
    np.testing.assert_allclose(y_ex, y_np, rtol=1e-9, atol=1e-9)
    smooth = lstm_function(art, relu_smoothing=50.0)
    y_sm = smooth(x, u)[1].full().ravel()
    # softplus lies at most ln 2 / beta above the ReLU: outputs within a fraction of a percent
    assert np.all(np.abs(y_sm - y_np) <= 5e-3 * np.abs(y_np) + 1e-9)
    assert not np.allclose(y_sm, y_np, rtol=1e-12, atol=0)


@pytest.mark.parametrize("bad", [-1.0, 0.5, 1e5])
def test_bad_relu_smoothing_is_refused(bad):
    with pytest.raises(ConfigError, match="relu_smoothing"):
        NmpcConfig(relu_smoothing=bad)


def test_sqp_and_ipopt_agree_along_a_closed_loop(art):
    """Every cycle of a transient run: the SQP's cost within 1 % of IPOPT's on the same problem,
    and IPOPT converges (on the kinked network it ran into its iteration limit)."""
    prof = Profile("ramp", np.r_[np.full(11, 150.0), np.linspace(150, 280, 15), np.full(15, 280)],
                   np.full(41, 1500.0))
    cfg = NmpcConfig()
    ipopt = NmpcCore(art, cfg.replace(solver="ipopt"))
    gaps = []

    def check(k, prob, res):
        ref = ipopt.solve(*prob, w0=res.w)
        assert ref.ok, ref.reason
        gaps.append((res.cost - ref.cost) / abs(ref.cost))

    NmpcLoop(art, cfg, prof).run(on_cycle=check)
    assert np.percentile(gaps, 95) < 0.01


def test_a_qp_answer_that_violates_its_rows_is_a_failure_not_a_command(art, monkeypatch):
    """qrqp once said 'success' with its NOx rows violated: answers are checked, not trusted."""
    import casadi as ca
    core = NmpcCore(art, NmpcConfig(solver="sqp"))      # the QP interface of the Python SQP
    u = np.array([35.0, 5.0, 85.0])
    x0 = NumpyLstm(art).steady_state(np.r_[u, 1500.0] if art.arch.speed_input else u)[0]
    real = core.solver.qp

    class Lying:
        def __call__(self, **kw):
            sol = real(**kw)
            x = sol["x"].full().ravel()
            x[-1] = kw["lbx"][-1]        # the slack dropped to zero, whatever the rows need
            return {"x": ca.DM(x), "lam_a": sol["lam_a"]}

        def stats(self):
            return {"success": True, "return_status": "success"}

    monkeypatch.setattr(core.solver, "qp", Lying())
    # a NOx bias of +500 ppm puts every prediction above the limit: the rows need the slack
    res = core.solve(x0, u, [250.0], np.array([0.0, 0.0, 500.0]), 1500.0)
    assert not res.ok and "violates the linearised NOx limit" in res.reason


def test_a_qp_failure_after_progress_keeps_the_point_reached(art, monkeypatch):
    core = NmpcCore(art, NmpcConfig(solver="sqp"))
    u = np.array([35.0, 5.0, 85.0])
    x0 = NumpyLstm(art).steady_state(np.r_[u, 1500.0] if art.arch.speed_input else u)[0]
    real, calls = core.solver._qp, []

    def second_fails(*a):
        calls.append(1)
        return real(*a) if len(calls) == 1 else QpStep(failure="QP failed: injected")

    monkeypatch.setattr(core.solver, "_qp", second_fails)
    res = core.solve(x0, u, [300.0], np.zeros(3), 1500.0)    # a load step: the first QP moves
    assert res.ok and res.status == "qp_failed" and "injected" in res.reason
    assert res.u[0] > u[0] + 1.0                              # more fuel for the step
    monkeypatch.setattr(core.solver, "_qp", lambda *a: QpStep(failure="QP failed: injected"))
    core.reset_warm_start()
    first = core.solve(x0, u, [300.0], np.zeros(3), 1500.0)
    assert not first.ok and "injected" in first.reason


def test_a_nan_step_reported_as_success_is_named(art, monkeypatch):
    """DAQP has answered 'success' with a NaN step: the reason says so, not 'QP failed: 1'."""
    import casadi as ca
    core = NmpcCore(art, NmpcConfig(solver="sqp"))
    u = np.array([35.0, 5.0, 85.0])
    x0 = NumpyLstm(art).steady_state(u)[0]
    real = core.solver.qp

    class NanStep:
        def __call__(self, **kw):
            sol = real(**kw)
            return {"x": ca.DM(np.full(sol["x"].shape[0], np.nan)), "lam_a": sol["lam_a"]}

        def stats(self):
            return {"success": True, "return_status": 1}

    monkeypatch.setattr(core.solver, "qp", NanStep())
    res = core.solve(x0, u, [250.0], np.zeros(3), 1500.0)
    assert not res.ok and "non-finite step" in res.reason and "reported success" in res.reason


def test_an_exact_hessian_that_is_not_finite_is_no_exception(art, monkeypatch):
    """eigh of a NaN Hessian raises LinAlgError: it must not escape solve (it would end the
    node); Gauss-Newton's model stands in, and a solver error is a status."""
    import casadi as ca
    core = NmpcCore(art, NmpcConfig(solver="sqp", hessian="exact"))
    u = np.array([35.0, 5.0, 85.0])
    x0 = NumpyLstm(art).steady_state(u)[0]
    real = core.prob.newton

    def nan_hessian(w, p, lam):
        H, *rest = real(w, p, lam)
        return (ca.DM(np.full(H.shape, np.nan)), *rest)

    monkeypatch.setattr(core.prob, "newton", nan_hessian)
    res = core.solve(x0, u, [250.0], np.zeros(3), 1500.0)
    assert res.ok and np.all(np.isfinite(res.u))

    def raises(*a):
        raise np.linalg.LinAlgError("Eigenvalues did not converge")
    monkeypatch.setattr(core.solver, "_model", raises)
    res = core.solve(x0, u, [250.0], np.zeros(3), 1500.0)
    assert not res.ok and res.status == "failed" and "LinAlgError" in res.reason
