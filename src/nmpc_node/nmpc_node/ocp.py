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
from .config import NmpcConfig
from .lstm.artifact import Artifact
from .lstm.casadi_model import lstm_function


@dataclass
class NmpcResult:
    u: np.ndarray                  # command for the next cycle (fq, soi, vgt)
    ok: bool
    status: str                    # converged | max_iter | budget | failed
    reason: str = ""
    iterations: int = 0
    cost: float = math.nan
    slack: float = math.nan
    predicted_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    predicted_nox_ppm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solve_time_ms: float = 0.0
    w: np.ndarray | None = None


class OcpProblem:
    """Symbolic problem: r(w, p), g(w, p), J(w, p) and their Jacobians, compiled once."""

    def __init__(self, art: Artifact, cfg: NmpcConfig):
        self.cfg, self.art = cfg, art
        P, M = cfg.horizon, cfg.control_horizon
        n_x, n_u = art.arch.n_x, 3
        self.n_w = n_u * M + 1
        # MX keeps the LSTM's matrix products as dense kernels: its Jacobian costs a fraction of
        # the scalar (SX) expansion's, with no compile step
        f = lstm_function(art, sym=ca.MX)
        w = ca.MX.sym("w", self.n_w)
        x0 = ca.MX.sym("x0", n_x)
        u_prev = ca.MX.sym("u_prev", n_u)
        t_ref = ca.MX.sym("t_ref", P)
        bias = ca.MX.sym("bias", 3)
        du_on = ca.MX.sym("du_on")          # 0 on the first cycle, when no previous command exists
        speed = ca.MX.sym("speed")
        p = ca.vertcat(x0, u_prev, t_ref, bias, du_on, speed)
        self.n_p = p.shape[0]
        s = w[-1]
        du_scale = ca.DM([cfg.du_scale_fq_mg, cfg.du_scale_soi_cad, cfg.du_scale_vgt_pct])
        res, g, torque, nox = [], [], [], []
        x, last = x0, u_prev
        for i in range(P):
            u_i = w[n_u * min(i, M - 1): n_u * min(i, M - 1) + n_u]
            u_in = ca.vertcat(u_i, speed) if art.arch.speed_input else u_i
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
        gn = ca.Function("nmpc_gn", [w, p], [r, ca.jacobian(r, w), gv, ca.jacobian(gv, w)])
        self.gn, self.compiled_how = compiled(gn, cfg.compile)
        # exact Hessian of the Lagrangian: the NOx and fuel residuals stay large at the optimum
        # ("zero stays zero"), where Gauss-Newton alone converges only linearly
        lam = ca.MX.sym("lam", gv.shape[0])
        H_L, _ = ca.hessian(J + ca.dot(lam, gv), w)
        self.newton = ca.Function("nmpc_newton", [w, p, lam],
                                  [H_L, ca.gradient(J, w), J, gv, ca.jacobian(gv, w)])
        self.predict = ca.Function("nmpc_predict", [w, p], [J, gv, ca.vertcat(*torque),
                                                            ca.vertcat(*nox)])
        self.mu = 10.0 * (cfg.w_slack_lin + 2.0 * cfg.w_slack_quad) + 1.0
        lo = np.array(cfg.u_lo * M + (0.0,))
        hi = np.array(cfg.u_hi * M + (math.inf,))
        self.lbw, self.ubw = lo, hi
        self.c_lin = np.zeros(self.n_w)
        self.c_lin[-1] = cfg.w_slack_lin
        # input scaling for the step-size test
        self.w_scale = np.array([cfg.du_scale_fq_mg, cfg.du_scale_soi_cad,
                                 cfg.du_scale_vgt_pct] * M + [1.0])

    def params(self, x0, u_prev, t_ref, bias, speed_rpm) -> np.ndarray:
        P = self.cfg.horizon
        t = np.resize(np.asarray(t_ref, dtype=float), P) if len(t_ref) else np.zeros(P)
        if len(t_ref) < P and len(t_ref):
            t[len(t_ref):] = t_ref[-1]          # hold the last known demand
        b = np.asarray(bias, dtype=float) if self.cfg.offset_free else np.zeros(3)
        du_on = 0.0 if u_prev is None else 1.0
        up = np.zeros(3) if u_prev is None else np.asarray(u_prev, dtype=float)
        return np.concatenate([np.asarray(x0, float), up, t, b, [du_on, float(speed_rpm)]])

    def merit_from(self, J: float, g: np.ndarray) -> float:
        """l1 exact-penalty merit of the SQP line search."""
        return J + self.mu * max(0.0, float(np.max(g)))

    def evaluate(self, w, p):
        """(true cost, worst violation, predicted torque, predicted NOx, g) at w."""
        J, g, tq, nx = self.predict(w, p)
        g = g.full().ravel()
        return (float(J), float(max(0.0, g.max())), tq.full().ravel(), nx.full().ravel(), g)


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
    """Gauss-Newton SQP, warm-started from the shifted previous solution; a QP per iteration
    through CasADi's conic interface. rti=True: one SQP step per cycle (real-time iteration)."""

    def __init__(self, prob: OcpProblem, rti: bool = False):
        self.prob, self.rti = prob, rti
        self.exact = prob.cfg.hessian == "exact"
        cfg = prob.cfg
        n, m = prob.n_w, cfg.horizon
        H = ca.DM.ones(n, n).sparsity()
        A = ca.DM.ones(m, n).sparsity()
        opts = {}
        if cfg.qp_solver == "qrqp":
            opts = {"print_iter": False, "print_header": False, "error_on_fail": False}
        elif cfg.qp_solver == "osqp":
            opts = {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9,
                             "polish": True}, "error_on_fail": False}
        elif cfg.qp_solver == "hpipm":
            opts = {"error_on_fail": False, "hpipm": {"iter_max": 50}}
        self.qp = ca.conic("nmpc_qp", cfg.qp_solver, {"h": H, "a": A}, opts)
        self.w_prev: np.ndarray | None = None
        self.last_eval = None
        self.max_backtrack = 6

    def reset(self) -> None:
        self.w_prev = None

    def _step(self, w, p, lam, exact: bool):
        """QP step (dw, J(w), g(w), multipliers), or a failure reason."""
        prob = self.prob
        if exact:
            H, grad, J0, g, Jg = (a.full() for a in prob.newton(w, p, lam))
            H, grad, J0, g = convexify(H), grad.ravel(), float(J0.item()), g.ravel()
        else:
            r, Jr, g, Jg = (a.full() for a in prob.gn(w, p))
            r, g = r.ravel(), g.ravel()
            H = 2.0 * Jr.T @ Jr + 1e-8 * np.eye(prob.n_w)
            grad = 2.0 * Jr.T @ r + prob.c_lin
            J0 = float(r @ r) + prob.c_lin @ w
        sol = self.qp(h=H, g=grad, a=Jg, lba=-np.inf, uba=-g, lbx=prob.lbw - w,
                      ubx=prob.ubw - w)
        dw = sol["x"].full().ravel()
        if not self.qp.stats().get("success", True) or not np.all(np.isfinite(dw)):
            return f"QP failed: {self.qp.stats().get('return_status', '?')}"
        return dw, J0, g, np.maximum(sol["lam_a"].full().ravel(), 0.0)

    def solve(self, p: np.ndarray, w0: np.ndarray, max_iter: int, budget_s: float | None = None):
        prob = self.prob
        w = np.clip(w0, prob.lbw, prob.ubw)
        t0 = time.perf_counter()
        iters, status = 0, "max_iter"
        n_iter = 1 if self.rti else max_iter
        self.last_eval = None
        lam = np.zeros(prob.cfg.horizon)
        for it in range(n_iter):
            iters = it + 1
            accepted, alpha, dw, failure = None, 0.0, None, ""
            # the exact-Hessian step first; a Gauss-Newton step where its line search fails
            for exact in ((True, False) if self.exact else (False,)):
                step = self._step(w, p, lam, exact)
                if isinstance(step, str):
                    failure = step
                    continue
                dw, J0, g, lam_new = step
                phi0 = prob.merit_from(J0, g)
                alpha = 1.0
                for _ in range(self.max_backtrack):
                    w_try = np.clip(w + alpha * dw, prob.lbw, prob.ubw)
                    ev = prob.evaluate(w_try, p)
                    if self.rti or prob.merit_from(ev[0], ev[4]) <= phi0:
                        accepted = (w_try, ev)
                        break
                    alpha *= 0.5
                if accepted is not None:
                    lam = lam_new
                    break
            if accepted is None:
                if failure and dw is None:
                    return w, iters, "failed", failure
                status = "stalled"       # no decrease along either step
                break
            w, self.last_eval = accepted
            if np.max(np.abs(alpha * dw) / prob.w_scale) < prob.cfg.sqp_tol:
                status = "converged"
                break
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                status = "budget"
                break
        if self.rti:
            status = "rti"
        return w, iters, status, ""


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

    def __init__(self, art: Artifact, cfg: NmpcConfig | None = None):
        self.cfg = cfg or NmpcConfig()
        self.prob = OcpProblem(art, self.cfg)
        if self.cfg.solver == "ipopt":
            self.solver = IpoptSolver(self.prob)
        else:
            self.solver = SqpSolver(self.prob, rti=self.cfg.solver == "rti")
        self.model_id = art.identity

    def reset_warm_start(self) -> None:
        self.solver.reset()

    def solve(self, x0, u_prev, torque_ref, bias=(0.0, 0.0, 0.0), speed_rpm: float = 1500.0,
              budget_s: float | None = None, w0: np.ndarray | None = None) -> NmpcResult:
        t0 = time.perf_counter()
        x0 = np.asarray(x0, dtype=float)
        if not np.all(np.isfinite(x0)) or not np.all(np.isfinite(torque_ref)) or \
                not np.all(np.isfinite(bias)):
            self.reset_warm_start()
            return NmpcResult(np.full(3, math.nan), False, "failed", "non-finite state or input",
                              solve_time_ms=1e3 * (time.perf_counter() - t0))
        p = self.prob.params(x0, u_prev, torque_ref, bias, speed_rpm)
        guess = initial_guess(self.prob, self.solver.w_prev, u_prev) if w0 is None else w0
        try:
            w, iters, status, reason = self.solver.solve(p, guess, self.cfg.max_sqp_iter, budget_s)
        except RuntimeError as exc:
            w, iters, status, reason = guess, 0, "failed", f"solver error: {exc}"
        ok = status != "failed" and np.all(np.isfinite(w))
        if not ok:
            self.reset_warm_start()
            return NmpcResult(np.full(3, math.nan), False, "failed", reason or "non-finite solution",
                              iters, solve_time_ms=1e3 * (time.perf_counter() - t0))
        # the SQP's last accepted line-search evaluation is at w already
        ev = self.solver.last_eval or self.prob.evaluate(w, p)
        if ev[1] > 0.0:
            # the slack is an auxiliary variable: lift it to the NOx violation left at u, so
            # that the reported cost and slack are those of the soft constraint
            w = w.copy()
            w[-1] += ev[1]
            ev = self.prob.evaluate(w, p)
        self.solver.w_prev = w
        J, _, tq, nx, _ = ev
        return NmpcResult(w[:3].copy(), True, status, reason, iters, J, float(w[-1]), tq, nx,
                          1e3 * (time.perf_counter() - t0), w)
