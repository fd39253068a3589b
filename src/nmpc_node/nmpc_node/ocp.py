"""The LSTM-NMPC's optimal control problem (pure, no rclpy) and its solvers behind one interface.

Decision w = [u_0 .. u_{M-1}, s]: M control moves (held to the end of the horizon P) and one
non-negative slack that softens NOx <= nox_max over the whole horizon (the paper's worst-case s).
Single shooting through the LSTM from the estimated state; the cost is a sum of squares of
residuals r(w) plus a linear slack term, so Gauss-Newton gives the Hessian 2 J_r^T J_r.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .codegen import compiled
from .config import NmpcConfig, conic_options
from engine_lstm.artifact import Artifact
from engine_lstm.casadi_model import lstm_function


@dataclass
class NmpcResult:
    u: np.ndarray                  # command for the next cycle (fq, soi, vgt)
    ok: bool
    status: str                    # converged | max_iter | budget | stalled | qp_failed | rti | failed
    reason: str = ""
    iterations: int = 0
    cost: float = math.nan
    slack: float = math.nan
    predicted_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    predicted_nox_ppm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solve_time_ms: float = 0.0
    w: np.ndarray | None = None
    cpu_ms: float = 0.0            # the solve's thread CPU time (bench: max_cpu_ms)


class OcpProblem:
    """Symbolic problem: r(w, p), g(w, p), J(w, p) and their Jacobians, compiled once."""

    def __init__(self, art: Artifact, cfg: NmpcConfig):
        self.cfg, self.art = cfg, art
        P, M = cfg.horizon, cfg.control_horizon
        n_x, n_u = art.arch.n_x, 3
        self.n_w = n_u * M + 1
        # MX keeps the LSTM's matrix products as dense kernels: its Jacobian costs a fraction of
        # the scalar (SX) expansion's, with no compile step
        f = lstm_function(art, sym=ca.MX, relu_smoothing=cfg.relu_smoothing)
        # the estimator's bias is measured minus the exact network's prediction; the OCP predicts
        # with the smoothed one, so the gap between the two (one step from x0 with the last
        # command) joins the bias: at steady state the OCP's prediction is then the exact
        # network's plus the bias, and offset-free tracking holds for the smoothed model too
        self.smoothing_gap = None
        if cfg.relu_smoothing > 0 and cfg.offset_free:
            f_exact = lstm_function(art, sym=ca.MX)
            xs = ca.MX.sym("x", art.arch.n_x)
            us = ca.MX.sym("u", art.arch.n_u)
            self.smoothing_gap = ca.Function("nmpc_smoothing_gap", [xs, us],
                                             [f_exact(xs, us)[1] - f(xs, us)[1]])
        w = ca.MX.sym("w", self.n_w)
        x0 = ca.MX.sym("x0", n_x)
        u_prev = ca.MX.sym("u_prev", n_u)
        t_ref = ca.MX.sym("t_ref", P)
        bias = ca.MX.sym("bias", 3)
        du_on = ca.MX.sym("du_on")          # 0 on the first cycle, when no previous command exists
        # the dyno speed of each predicted cycle: the reference's speed preview (held at its
        # last value beyond it); a model without a speed input ignores it
        speed = ca.MX.sym("speed", P)
        p = ca.vertcat(x0, u_prev, t_ref, bias, du_on, speed)
        self.n_p = p.shape[0]
        s = w[-1]
        du_scale = ca.DM([cfg.du_scale_fq_mg, cfg.du_scale_soi_cad, cfg.du_scale_vgt_pct])
        res, g, torque, nox = [], [], [], []
        x, last = x0, u_prev
        for i in range(P):
            u_i = w[n_u * min(i, M - 1): n_u * min(i, M - 1) + n_u]
            u_in = ca.vertcat(u_i, speed[i]) if art.arch.speed_input else u_i
            x, y = f(x, u_in)
            t_i = y[0] + bias[0]
            n_i = y[2] + bias[2]
            torque.append(t_i)
            nox.append(n_i)
            res += [math.sqrt(cfg.w_torque) * (t_i - t_ref[i]) / cfg.torque_scale_nm,
                    math.sqrt(cfg.w_nox) * n_i / cfg.nox_scale_ppm,
                    math.sqrt(cfg.w_fq) * u_i[0] / cfg.fq_scale_mg]
            if i < M:
                res.append(math.sqrt(cfg.w_du) * du_on * (u_i - last) / du_scale)
                last = u_i
            g.append(n_i / cfg.nox_max_ppm - 1.0 - s)
        res.append(math.sqrt(cfg.w_slack_quad) * s)
        r = ca.vertcat(*res)
        gv = ca.vertcat(*g)
        J = ca.sumsqr(r) + cfg.w_slack_lin * s
        self.sym = dict(w=w, p=p, r=r, g=gv, J=J)
        tq, nx = ca.vertcat(*torque), ca.vertcat(*nox)
        # one call gives what an SQP iteration needs at a point: the merit (from r and g), the
        # next QP's data (one Jacobian of [r; g]: two separate ones cost two sweeps through the
        # LSTM) and the predictions the status reports
        rg = ca.vertcat(r, gv)
        gn = ca.Function("nmpc_gn", [w, p], [rg, ca.jacobian(rg, w), tq, nx])
        self.n_r = r.shape[0]
        self.gn, self.compiled_how = compiled(gn, cfg.compile)
        # exact Hessian of the Lagrangian: the NOx and fuel residuals stay large at the optimum
        # ("zero stays zero"), where Gauss-Newton alone converges only linearly
        lam = ca.MX.sym("lam", gv.shape[0])
        H_L, _ = ca.hessian(J + ca.dot(lam, gv), w)
        self.newton = ca.Function("nmpc_newton", [w, p, lam],
                                  [H_L, ca.gradient(J, w), J, gv, ca.jacobian(gv, w)])
        self.predict = ca.Function("nmpc_predict", [w, p], [J, gv, tq, nx])
        lo = np.array(cfg.u_lo * M + (0.0,))
        hi = np.array(cfg.u_hi * M + (math.inf,))
        self.lbw, self.ubw = lo, hi
        self.c_lin = np.zeros(self.n_w)
        self.c_lin[-1] = cfg.w_slack_lin
        # input scaling for the step-size test
        self.w_scale = np.array([cfg.du_scale_fq_mg, cfg.du_scale_soi_cad,
                                 cfg.du_scale_vgt_pct] * M + [1.0])

    def speeds(self, speed_rpm) -> np.ndarray:
        """(P,) speed per predicted cycle from a scalar or a preview [k+1, k+2, ...] (the last
        known speed held beyond it)."""
        return _held(np.atleast_1d(np.asarray(speed_rpm, dtype=float)), self.cfg.horizon, 1500.0)

    def params(self, x0, u_prev, t_ref, bias, speed_rpm, with_gap: bool = True) -> np.ndarray:
        """The parameter vector p; speed_rpm: a scalar or a preview (speeds()); with_gap=False
        leaves the smoothing gap out of the bias (the compiled solver adds it itself)."""
        P = self.cfg.horizon
        t = _held(np.asarray(t_ref, dtype=float), P, 0.0)
        n = self.speeds(speed_rpm)
        b = np.asarray(bias, dtype=float) if self.cfg.offset_free else np.zeros(3)
        if with_gap and self.smoothing_gap is not None and u_prev is not None:
            u_in = np.r_[np.asarray(u_prev, float), [n[0]]] \
                if self.art.arch.speed_input else np.asarray(u_prev, float)
            b = b + self.smoothing_gap(np.asarray(x0, float), u_in).full().ravel()
        du_on = 0.0 if u_prev is None else 1.0
        up = np.zeros(3) if u_prev is None else np.asarray(u_prev, dtype=float)
        return np.concatenate([np.asarray(x0, float), up, t, b, [du_on], n])

    def lifted(self, w: np.ndarray, J: float, g: np.ndarray) -> tuple[np.ndarray, float]:
        """(w with its slack set to the NOx violation left at w, the cost there).

        The slack is an auxiliary variable: for any moves u, the soft problem's best s is the
        violation max(0, max_i N_i / N_max - 1), so the cost with s set there is the soft
        problem's own objective as a function of u. The SQP judges its steps on it: exact for
        this problem and free of a penalty parameter (a line search on an l1 merit with a large
        penalty refused every step that crossed the linearised NOx limit, and the solver stalled
        on the previous command after load steps)."""
        s = float(w[-1])
        s_new = max(0.0, s + float(np.max(g)))
        if s_new == s:
            return w, J
        cfg = self.cfg
        w = w.copy()
        w[-1] = s_new
        return w, J + cfg.w_slack_quad * (s_new ** 2 - s ** 2) + cfg.w_slack_lin * (s_new - s)

    def evaluate(self, w, p) -> "Point":
        """The point w (slack lifted) with its cost and predictions: no derivatives."""
        J, g, tq, nx = self.predict(w, p)
        g = g.full().ravel()
        w, J = self.lifted(np.asarray(w, float), float(J), g)
        return Point(w, J, tq.full().ravel(), nx.full().ravel())

    def linearize(self, w, p) -> "Point":
        """The point w with the Gauss-Newton data of the next QP (one fused call)."""
        rg, J_rg, tq, nx = (a.full() for a in self.gn(w, p))
        n = self.n_r
        r, g, Jr, Jg = rg[:n, 0], rg[n:, 0], J_rg[:n], J_rg[n:]
        w = np.asarray(w, float)
        J = float(r @ r) + float(self.c_lin @ w)
        w_l, J_l = self.lifted(w, J, g)
        if w_l is not w:
            # the lift moves only the slack: its residual and the constraints follow exactly
            r = r.copy()
            r[-1] = math.sqrt(self.cfg.w_slack_quad) * w_l[-1]
            g = g - (w_l[-1] - w[-1])
        return Point(w_l, J_l, tq.ravel(), nx.ravel(), r, Jr, g, Jg)


@dataclass
class Point:
    """An evaluated decision vector (slack at the violation: g <= 0) and, when linearised,
    its QP data (r, Jr, g, Jg; None after `evaluate`)."""
    w: np.ndarray
    J: float
    torque: np.ndarray
    nox: np.ndarray
    r: np.ndarray | None = None
    Jr: np.ndarray | None = None
    g: np.ndarray | None = None
    Jg: np.ndarray | None = None

    @property
    def slack(self) -> float:
        return float(self.w[-1])


def _held(v: np.ndarray, n: int, empty: float) -> np.ndarray:
    """The first n values of v, its last value held beyond its end (`empty` if v is empty)."""
    if not len(v):
        return np.full(n, float(empty))
    out = np.full(n, float(v[min(len(v), n) - 1]))
    out[:min(len(v), n)] = v[:n]
    return out


def convexify(H: np.ndarray, rel: float = 1e-4) -> np.ndarray:
    """Symmetric H with negative eigenvalues mirrored and all lifted to a floor (a convex QP
    whose step stays a descent direction of bounded length)."""
    H = 0.5 * (H + H.T)
    lam, V = np.linalg.eigh(H)
    floor = rel * max(1.0, float(np.max(np.abs(lam))))
    return (V * np.maximum(np.abs(lam), floor)) @ V.T


def initial_guess(prob: OcpProblem, w_prev: np.ndarray | None, u_prev) -> np.ndarray:
    """The previous solution shifted by one cycle (last move repeated), or the previous command
    held over the horizon, or the middle of the box."""
    M = prob.cfg.control_horizon
    if w_prev is not None:
        u = w_prev[:-1].reshape(M, 3)
        return np.concatenate([np.vstack([u[1:], u[-1:]]).ravel(), [0.0]])
    u0 = np.asarray(u_prev if u_prev is not None else
                    [(a + b) / 2 for a, b in zip(prob.cfg.u_lo, prob.cfg.u_hi)], float)
    return np.concatenate([np.tile(u0, M), [0.0]])


class SqpSolver:
    """SQP with a Gauss-Newton (or exact, convexified) Hessian, warm-started from the shifted
    previous solution; a QP per iteration through CasADi's conic interface.

    Globalised by a box trust region on the scaled moves (free in the QP: it only tightens the
    bounds), judged on the soft problem's own cost (slack lifted, see `OcpProblem.lifted`): a
    step is taken when the cost falls, and the radius follows the ratio of actual to predicted
    decrease and is carried to the next cycle. After a load step the Gauss-Newton model
    overshoots (NOx is strongly nonlinear in SOI); the radius learns that within one rejected
    step, where a line search would re-learn it every iteration at the price of extra
    evaluations. rti=True: one SQP step per cycle (real-time iteration), always taken."""

    RADIUS_MAX = 1.0          # a whole actuator range: the box is then the only limit
    RADIUS_MIN = 1e-6
    RADIUS_START = 0.1

    def __init__(self, prob: OcpProblem, rti: bool = False):
        self.prob, self.rti = prob, rti
        self.exact = prob.cfg.hessian == "exact"
        cfg = prob.cfg
        n, m = prob.n_w, cfg.horizon
        H = ca.DM.ones(n, n).sparsity()
        A = ca.DM.ones(m, n).sparsity()
        self.qp = ca.conic("nmpc_qp", cfg.qp_solver, {"h": H, "a": A},
                           conic_options(cfg.qp_solver))
        self.w_prev: np.ndarray | None = None
        self.last_eval: Point | None = None
        # trust-region radius in units of each actuator's range (the slack is not limited)
        self.radius = self.RADIUS_MAX
        self.tr_scale = prob.w_scale.copy()
        self.tr_scale[-1] = math.inf

    def reset(self) -> None:
        self.w_prev = None
        self.radius = self.RADIUS_MAX

    def _model(self, pt: Point, p, lam, exact: bool):
        """(H, gradient) of the QP at pt."""
        prob = self.prob
        if exact:
            H, grad, _, _, _ = (a.full() for a in prob.newton(pt.w, p, lam))
            # a non-finite exact Hessian (the network saturated in float64) cannot be
            # convexified (eigh raises): Gauss-Newton's model is always defined
            if np.all(np.isfinite(H)) and np.all(np.isfinite(grad)):
                return convexify(H), grad.ravel()
        H = 2.0 * pt.Jr.T @ pt.Jr + 1e-8 * np.eye(prob.n_w)
        return H, 2.0 * pt.Jr.T @ pt.r + prob.c_lin

    def _qp(self, pt: Point, H, grad, radius: float):
        """QP step from the linearised point inside the box and the trust region:
        (dw, multipliers) or a failure reason."""
        prob = self.prob
        tr = radius * self.tr_scale
        sol = self.qp(h=H, g=grad, a=pt.Jg, lba=-np.inf, uba=-pt.g,
                      lbx=np.maximum(prob.lbw - pt.w, -tr), ubx=np.minimum(prob.ubw - pt.w, tr))
        dw = sol["x"].full().ravel()
        stats = self.qp.stats()
        if not stats.get("success", True):
            return f"QP failed: {stats.get('return_status', '?')}"
        if not np.all(np.isfinite(dw)):   # DAQP can report success with a NaN step
            return (f"QP failed: non-finite step (the QP solver reported success, status "
                    f"{stats.get('return_status', '?')})")
        # a QP solver's 'success' is checked, not trusted (qrqp's was wrong on such QPs)
        viol = float(np.max(pt.g + pt.Jg @ dw))
        if viol > 1e-6:
            return f"QP failed: its step violates the linearised NOx limit by {viol:.2g}"
        return dw, np.maximum(sol["lam_a"].full().ravel(), 0.0)

    def solve(self, p: np.ndarray, w0: np.ndarray, max_iter: int, budget_s: float | None = None):
        prob, tol = self.prob, self.prob.cfg.sqp_tol
        t0 = time.perf_counter()
        pt = prob.linearize(np.clip(w0, prob.lbw, prob.ubw), p)
        self.last_eval = pt
        status = "max_iter"
        lam = np.zeros(prob.cfg.horizon)
        # a new cycle may need longer steps than the last one ended with: never start below a
        # tenth of each range (a radius shrunk in one transient would stall the next cycles)
        radius = min(self.RADIUS_MAX, max(self.RADIUS_START, 4.0 * self.radius))
        H = grad = None
        iters = 0
        for it in range(1 if self.rti else max_iter):
            iters = it + 1
            if H is None:
                H, grad = self._model(pt, p, lam, self.exact)
            step = self._qp(pt, H, grad, radius)
            if isinstance(step, str):
                if self.exact:        # an exact-Hessian QP that fails: Gauss-Newton's instead
                    H, grad = self._model(pt, p, lam, False)
                    step = self._qp(pt, H, grad, radius)
                if isinstance(step, str):
                    if it == 0:
                        return pt.w, iters, "failed", step
                    # the point reached is feasible and better than the warm start: keep it
                    return pt.w, iters, "qp_failed", f"stopped at iteration {iters}: {step}"
            dw, lam_new = step
            size = float(np.max(np.abs(dw[:-1]) / prob.w_scale[:-1]))
            # a short step is convergence only where the trust region did not cut it short
            free = size < 0.5 * radius
            if size < tol and free:
                status = "converged"          # a KKT point of the model: nothing left to take
                break
            trial = prob.linearize(np.clip(pt.w + dw, prob.lbw, prob.ubw), p)
            predicted = -float(grad @ dw + 0.5 * dw @ H @ dw)
            actual = pt.J - trial.J
            if not math.isfinite(actual):
                actual, rho = -math.inf, -1.0     # a non-finite trial: reject, shrink
            else:
                rho = actual / predicted if predicted > 0 else (1.0 if actual > 0 else -1.0)
            if rho < 0.25:
                radius = max(self.RADIUS_MIN, 0.25 * size)
            elif rho > 0.75 and size > 0.9 * radius:
                radius = min(self.RADIUS_MAX, 2.0 * radius)
            if self.rti or actual > 0:
                pt = self.last_eval = trial
                lam, H = lam_new, None
            elif radius <= self.RADIUS_MIN:
                status = "stalled"            # no decrease even in the smallest region
                break
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                status = "budget"
                break
        self.radius = radius
        if self.rti:
            status = "rti"
        return pt.w, iters, status, ""


class IpoptSolver:
    """IPOPT on the same problem (exact Hessian): the converged reference."""

    def __init__(self, prob: OcpProblem, tol: float = 1e-9):
        s = prob.sym
        nlp = {"x": s["w"], "p": s["p"], "f": s["J"], "g": s["g"]}
        self.prob = prob
        self.solver = ca.nlpsol("nmpc_ipopt", "ipopt", nlp, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.tol": tol,
            "ipopt.acceptable_tol": 1e-7, "ipopt.acceptable_iter": 5, "ipopt.max_iter": 200,
            "error_on_fail": False,
            "ipopt.mu_strategy": "adaptive", "ipopt.sb": "yes"})
        self.w_prev = None
        self.last_eval = None

    def reset(self) -> None:
        self.w_prev = None

    def solve(self, p: np.ndarray, w0: np.ndarray, max_iter: int = 0, budget_s=None):
        prob = self.prob
        sol = self.solver(x0=np.clip(w0, prob.lbw, prob.ubw), p=p, lbx=prob.lbw, ubx=prob.ubw,
                          lbg=-np.inf, ubg=0.0)
        st = self.solver.stats()
        # IPOPT relaxes bounds by ~1e-8: clip so that commands lie in the box exactly
        w = np.clip(sol["x"].full().ravel(), prob.lbw, prob.ubw)
        ok = st.get("success", False) or st.get("return_status") == "Solved_To_Acceptable_Level"
        return w, int(st.get("iter_count", 0)), "converged" if ok else "failed", \
            "" if ok else f"IPOPT: {st.get('return_status')}"


class NmpcCore:
    """The controller: one solve per cycle from the estimated LSTM state."""

    def __init__(self, art: Artifact, cfg: NmpcConfig | None = None, progress=None):
        self.cfg = cfg or NmpcConfig()
        # what the node should say once (WARN): a solver that fell back, and why
        self.solver_note = ""
        self.solver_used = self.cfg.solver
        self.acados = None
        solver = self.cfg.solver
        if solver.startswith("acados_"):
            from .acados_solver import AcadosCore
            try:
                self.acados = AcadosCore(art, self.cfg, solver[len("acados_"):], "mx", progress)
            except (RuntimeError, ValueError) as exc:
                solver = NmpcConfig().solver
                self.cfg = self.cfg.replace(solver=solver)
                self.solver_note = f"solver {self.solver_used} refused: {exc}; using {solver}"
                self.solver_used = solver
        self.prob = OcpProblem(art, self.cfg) if self.acados is None else self.acados.prob
        if self.acados is not None:
            self.solver = self.acados
        elif solver == "ipopt":
            self.solver = IpoptSolver(self.prob)
        elif solver == "sqp_compiled":
            from .csqp import CompiledSqp, available
            why = available(progress)
            if why is None:
                self.solver = CompiledSqp(self.prob, progress=progress)
            else:
                self.solver = SqpSolver(self.prob)
                self.solver_used = "sqp"
                self.solver_note = ((self.solver_note + "; ") if self.solver_note else "") + (
                    f"solver sqp_compiled is not available here ({why}); using the Python SQP "
                    f"(solver sqp)")
        else:
            self.solver = SqpSolver(self.prob, rti=solver == "rti")
        self.model_id = art.identity

    def reset_warm_start(self) -> None:
        if self.acados is not None:
            self.acados.reset_warm_start()
        else:
            self.solver.reset()

    def solve(self, x0, u_prev, torque_ref, bias=(0.0, 0.0, 0.0), speed_rpm: float = 1500.0,
              budget_s: float | None = None, w0: np.ndarray | None = None) -> NmpcResult:
        if self.acados is not None:      # acados keeps its own iterate (multiple shooting)
            try:
                return self.acados.solve(x0, u_prev, torque_ref, bias, speed_rpm, budget_s, w0)
            except Exception as exc:    # acados raises plain Exceptions: a status, not an end
                self.acados.reset_warm_start()
                return NmpcResult(np.full(3, math.nan), False, "failed",
                                  f"acados error: {type(exc).__name__}: {exc}")
        t0, c0 = time.perf_counter(), time.thread_time()
        x0 = np.asarray(x0, dtype=float)
        if not np.all(np.isfinite(x0)) or not np.all(np.isfinite(torque_ref)) or \
                not np.all(np.isfinite(bias)) or not np.all(np.isfinite(speed_rpm)):
            self.reset_warm_start()
            return NmpcResult(np.full(3, math.nan), False, "failed", "non-finite state or input",
                              solve_time_ms=1e3 * (time.perf_counter() - t0))
        p = self.prob.params(x0, u_prev, torque_ref, bias, speed_rpm,
                             with_gap=getattr(self.solver, "params_with_gap", True))
        guess = initial_guess(self.prob, self.solver.w_prev, u_prev) if w0 is None else w0
        try:
            w, iters, status, reason = self.solver.solve(p, guess, self.cfg.max_sqp_iter, budget_s)
        except (RuntimeError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            # a failed solve is a status and a reason, never an exception that ends the node
            w, iters, status, reason = guess, 0, "failed", \
                f"solver error: {type(exc).__name__}: {exc}"
        ok = status != "failed" and np.all(np.isfinite(w))
        if not ok:
            self.reset_warm_start()
            return NmpcResult(np.full(3, math.nan), False, "failed", reason or "non-finite solution",
                              iters, solve_time_ms=1e3 * (time.perf_counter() - t0))
        # the SQP's last accepted point is at w already (slack lifted)
        ev = self.solver.last_eval
        if ev is None or ev.w is not w:
            ev = self.prob.evaluate(w, p)
        self.solver.w_prev = ev.w
        return NmpcResult(ev.w[:3].copy(), True, status, reason, iters, ev.J, ev.slack, ev.torque,
                          ev.nox, 1e3 * (time.perf_counter() - t0), ev.w,
                          1e3 * (time.thread_time() - c0))
