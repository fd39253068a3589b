"""The LSTM-NMPC's optimal control problem (pure, no rclpy): what every solver of the NMPC
solves (`solver.Solver`), and the types they answer with.

Decision w = [u_0 .. u_{M-1}, s]: M control moves (held to the end of the horizon P) and one
non-negative slack that softens NOx <= nox_max over the whole horizon (the paper's worst-case s).
Single shooting through the LSTM from the estimated state; the cost is a sum of squares of
residuals r(w) plus a linear slack term, so Gauss-Newton gives the Hessian 2 J_r^T J_r.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import casadi as ca
import numpy as np

from .codegen import compiled
from .config import NmpcConfig
from engine_lstm.artifact import Artifact
from engine_lstm.casadi_model import lstm_function


class SolveStatus(StrEnum):
    """How a solve ended (NmpcResult.status; csqp.c's codes are their order in STATUS there)."""
    MAX_ITER = "max_iter"          # at max_sqp_iter (the fixed cap of lockstep runs)
    CONVERGED = "converged"        # the step is below sqp_tol and the trust region did not cut it
    STALLED = "stalled"            # no decrease even in the smallest trust region
    BUDGET = "budget"              # the wall-clock budget ran out (real time)
    QP_FAILED = "qp_failed"        # a later QP failed: the point reached is kept, with a WARN
    FAILED = "failed"              # no usable command
    RTI = "rti"                    # one real-time iteration, always taken


@dataclass
class NmpcResult:
    u: np.ndarray                  # command for the next cycle (fq, soi, vgt)
    ok: bool
    status: str                    # a SolveStatus
    reason: str = ""
    iterations: int = 0
    cost: float = math.nan
    slack: float = math.nan
    predicted_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    predicted_nox_ppm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solve_time_ms: float = 0.0
    w: np.ndarray | None = None
    cpu_ms: float = 0.0            # the solve's thread CPU time (bench: max_cpu_ms)


@dataclass(frozen=True)
class OperatingPoint:
    """What one solve is asked at: the estimated LSTM state, the command applied last (None:
    none yet), the torque reference over the horizon (shorter: its last value held), the
    estimator's bias (torque, P_man, NOx) and the speed (a scalar or a preview)."""
    x0: np.ndarray
    u_prev: np.ndarray | None
    t_ref: np.ndarray
    bias: np.ndarray
    speed_rpm: np.ndarray | float = 1500.0

    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.x0)) and np.all(np.isfinite(self.t_ref))
                    and np.all(np.isfinite(self.bias)) and np.all(np.isfinite(self.speed_rpm)))


class Layout:
    """Named parts of a parameter vector, in order: one definition of its offsets for the
    symbolic problem and for everyone who reads a vector of it back."""

    def __init__(self, parts: list[tuple[str, int]]):
        self.slices: dict[str, slice] = {}
        k = 0
        for name, n in parts:
            self.slices[name] = slice(k, k + n)
            k += n
        self.size = k

    def split(self, v) -> dict:
        """{name: v's part} (views)."""
        return {name: v[s] for name, s in self.slices.items()}

    def pack(self, **parts) -> np.ndarray:
        """The vector of these parts (each a number or an array of its length)."""
        if set(parts) != set(self.slices):
            raise ValueError(f"parts {sorted(parts)}, the layout has {sorted(self.slices)}")
        out = np.concatenate([np.atleast_1d(np.asarray(parts[n], float)) for n in self.slices])
        if out.size != self.size:
            raise ValueError(f"{out.size} values for a layout of {self.size}")
        return out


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
        self.layout = Layout([("x0", n_x), ("u_prev", n_u), ("t_ref", P), ("bias", 3),
                              ("du_on", 1), ("speed", P)])
        p = ca.vertcat(x0, u_prev, t_ref, bias, du_on, speed)
        self.n_p = p.shape[0]
        assert self.n_p == self.layout.size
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

    def params_at(self, point: OperatingPoint, with_gap: bool = True) -> np.ndarray:
        return self.params(point.x0, point.u_prev, point.t_ref, point.bias, point.speed_rpm,
                           with_gap)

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
