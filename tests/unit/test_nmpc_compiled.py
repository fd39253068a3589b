"""solver sqp_compiled: the C problem is the CasADi problem, the compiled SQP takes the Python
SQP's steps, its failures are statuses, and where it cannot be built the NMPC says why and runs
the Python SQP."""
import numpy as np
import pytest

from engine_lstm.artifact import Architecture, DEFAULT_ARTIFACT, load_artifact
from engine_lstm.numpy_model import NumpyLstm
from engine_sim_node.reference import Profile
from helpers import random_artifact
from nmpc_node import csqp
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import NmpcConfig
from nmpc_node.core import NmpcCore
from nmpc_node.ocp import OcpProblem

U0 = np.array([40.0, 3.0, 85.0])
pytestmark = pytest.mark.skipif(csqp.available() is not None,
                                reason=f"compiled solver not buildable here: {csqp.available()}")


@pytest.fixture(scope="module")
def paper():
    return load_artifact(DEFAULT_ARTIFACT)


def _state(art, u, speed=1500.0):
    m = NumpyLstm(art)
    return m.steady_state(np.r_[u, speed] if art.arch.speed_input else u)[0]


@pytest.mark.parametrize("which,horizon,control,beta", [
    ("paper", 5, 1, 20.0),
    ("paper", 6, 3, 20.0),            # several moves: 9 tangent directions, padded to 12 columns
    ("paper", 5, 1, 0.0),             # the exact, kinked network
    ("speed", 5, 1, 20.0),            # a speed-aware (4-input) model
    ("relu_out", 4, 2, 5.0),
])
def test_the_c_problem_is_the_casadi_problem(paper, which, horizon, control, beta):
    if which == "paper":
        art = paper
    else:
        arch = Architecture(n_fc=6, n_lstm=5, speed_input=which == "speed",
                            relu_output=which == "relu_out")
        art = random_artifact(3, arch, gain=1.0)[0]
    cfg = NmpcConfig(horizon=horizon, control_horizon=control, relu_smoothing=beta)
    prob = OcpProblem(art, cfg)
    c = csqp.CompiledSqp(prob)
    rng = np.random.default_rng(1)
    x0 = _state(art, U0)
    for _ in range(4):
        u_prev = U0 + rng.normal(size=3)
        # a speed preview that moves over the horizon (a dyno ramp): one speed per stage
        speeds = 1700.0 + np.cumsum(rng.uniform(-40, 40, horizon))
        p = prob.params(x0, u_prev, 250 + 50 * rng.random(horizon), [5.0, 0.0, 20.0], speeds,
                        with_gap=False)
        w = np.r_[np.tile(u_prev, control) + rng.normal(size=3 * control), 0.1 * rng.random()]
        a, b = prob.linearize(w, p), c.linearize(w, p)
        for k in ("w", "r", "g", "Jr", "Jg", "torque", "nox"):
            np.testing.assert_allclose(getattr(b, k), getattr(a, k), rtol=1e-9, atol=1e-9,
                                       err_msg=k)
        assert b.J == pytest.approx(a.J, rel=1e-12)
        # each stage runs at its own speed: a ramp from stage 1 on leaves stage 0 alone
        ramp = speeds.copy()
        ramp[1:] += 150.0
        q = prob.params(x0, u_prev, 250 + 0 * speeds, [5.0, 0.0, 20.0], ramp, with_gap=False)
        q0 = prob.params(x0, u_prev, 250 + 0 * speeds, [5.0, 0.0, 20.0], speeds, with_gap=False)
        t_ramp, t_flat = c.linearize(w, q).torque, c.linearize(w, q0).torque
        assert t_ramp[0] == t_flat[0]
        assert (np.abs(t_ramp[1:] - t_flat[1:]).max() > 1e-6) == art.arch.speed_input
    # the smoothing gap of the bias: exact minus smoothed network, one step with the last command
    if prob.smoothing_gap is not None:
        u_in = np.r_[U0, 1700.0] if art.arch.speed_input else U0
        gap = prob.smoothing_gap(x0, u_in).full().ravel()
        np.testing.assert_allclose(c.output(x0, U0, 1700.0, 0.0) - c.output(x0, U0, 1700.0), gap,
                                   rtol=1e-9, atol=1e-9)
        # the gap is taken at the first stage's speed: the preview's head
        with_gap = prob.params(x0, U0, [250.0], [0.0, 0.0, 0.0], [1700.0, 1900.0])
        without = prob.params(x0, U0, [250.0], [0.0, 0.0, 0.0], [1700.0, 1900.0], with_gap=False)
        n_x = art.arch.n_x
        np.testing.assert_allclose(with_gap[n_x + 3 + horizon:n_x + 6 + horizon] -
                                   without[n_x + 3 + horizon:n_x + 6 + horizon], gap, atol=1e-12)


def test_the_compiled_sqp_takes_the_python_sqps_steps_along_a_closed_loop(paper):
    """A load step and back: same statuses and iterations every cycle, commands equal to
    rounding (the two differ only in the order of the Jacobian's sums)."""
    prof = Profile("steps", np.r_[np.full(21, 150.0), np.full(20, 300.0), np.full(20, 180.0)],
                   np.full(61, 1500.0))
    runs = {}
    for solver in ("sqp", "sqp_compiled"):
        seen = []
        log = NmpcLoop(paper, NmpcConfig(solver=solver), prof).run(
            on_cycle=lambda k, prob, res: seen.append((res.status, res.iterations)))
        runs[solver] = (log.arrays(), seen)
    (a, sa), (b, sb) = runs["sqp"], runs["sqp_compiled"]
    assert sa == sb
    np.testing.assert_allclose(b["u"], a["u"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(b["nox"], a["nox"], rtol=1e-9, atol=1e-6)


def test_a_qp_failure_is_a_status_and_after_progress_keeps_the_point(paper):
    core = NmpcCore(paper, NmpcConfig())
    assert isinstance(core.solver, csqp.CompiledSqp) and core.solver_note == ""
    x0 = _state(paper, U0)
    core.solver.inject_qp_failure_at = 2
    res = core.solve(x0, U0, [300.0], np.zeros(3), 1500.0)      # a load step: QP 1 moves
    assert res.ok and res.status == "qp_failed" and "stopped at iteration 2" in res.reason
    assert res.u[0] > U0[0] + 1.0
    core.reset_warm_start()
    core.solver.inject_qp_failure_at = 1
    first = core.solve(x0, U0, [300.0], np.zeros(3), 1500.0)
    assert not first.ok and first.status == "failed" and "QP failed" in first.reason
    assert core.w_prev is None and np.all(np.isnan(first.u))


def test_budget_stops_the_iterations(paper):
    core = NmpcCore(paper, NmpcConfig(max_sqp_iter=50, sqp_tol=1e-12))
    x0 = _state(paper, U0)
    res = core.solve(x0, U0, [320.0], np.zeros(3), 1500.0, budget_s=0.0)
    assert res.ok and res.status == "budget" and res.iterations == 1


def test_without_a_compiler_the_python_sqp_runs_and_says_why(paper, monkeypatch):
    monkeypatch.setattr(csqp, "_lib", None)
    monkeypatch.setattr(csqp, "_why_not", None)
    monkeypatch.setattr(csqp.cbuild, "compiler", lambda: None)
    core = NmpcCore(paper, NmpcConfig())
    assert core.solver_used == "sqp" and "no C compiler" in core.solver_note
    assert "using the Python SQP" in core.solver_note
    assert core.solve(_state(paper, U0), U0, [250.0], np.zeros(3), 1500.0).ok


def test_a_missing_cache_is_rebuilt_once_and_then_found(tmp_path, monkeypatch):
    monkeypatch.setattr(csqp.cbuild, "CACHE", tmp_path)
    said = []
    so = csqp.shared_object(said.append)
    assert so.exists() and so.parent == tmp_path and len(said) == 1
    assert csqp.shared_object(said.append) == so and len(said) == 1


def test_a_warm_start_of_another_shape_or_not_finite_is_a_failure_not_an_overrun(paper):
    core = NmpcCore(paper, NmpcConfig())
    x0 = _state(paper, U0)
    for w0 in (np.r_[U0, U0, 0.0], np.r_[np.nan, U0[1:], 0.0]):   # another M; a NaN
        res = core.solve(x0, U0, [250.0], np.zeros(3), 1500.0, w0=w0)
        assert not res.ok and res.status == "failed" and "compiled SQP" in res.reason
    assert core.solve(x0, U0, [250.0], np.zeros(3), 1500.0).ok


def test_a_negative_budget_is_a_deadline_as_in_the_python_sqp(paper):
    x0 = _state(paper, U0)
    for solver in ("sqp", "sqp_compiled"):
        res = NmpcCore(paper, NmpcConfig(solver=solver, max_sqp_iter=50, sqp_tol=1e-12)).solve(
            x0, U0, [320.0], np.zeros(3), 1500.0, budget_s=-1.0)
        assert res.status == "budget" and res.iterations == 1, solver
