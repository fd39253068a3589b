"""The NMPC's solvers in Python on CasADi: the SQP (`solver: sqp`, `rti`) and IPOPT (`ipopt`,
the converged reference). The default, `sqp_compiled`, is this SQP in C (`csqp`)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .config import conic_options
from .ocp import OcpProblem, Point, SolveStatus
from .solver import Iterate, ParametricSolver


def convexify(H: np.ndarray, rel: float = 1e-4) -> np.ndarray:
    """Symmetric H with negative eigenvalues mirrored and all lifted to a floor (a convex QP
    whose step stays a descent direction of bounded length)."""
    H = 0.5 * (H + H.T)
    lam, V = np.linalg.eigh(H)
    floor = rel * max(1.0, float(np.max(np.abs(lam))))
    return (V * np.maximum(np.abs(lam), floor)) @ V.T



@dataclass
class QpStep:
    """One QP's answer: the step and the rows' multipliers, or why there is none."""
    dw: np.ndarray | None = None
    lam: np.ndarray | None = None
    failure: str = ""


class SqpSolver(ParametricSolver):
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
        super().__init__(prob)
        self.rti = rti
        self.name = "rti" if rti else "sqp"
        self.exact = prob.cfg.hessian == "exact"
        cfg = prob.cfg
        n, m = prob.n_w, cfg.horizon
        H = ca.DM.ones(n, n).sparsity()
        A = ca.DM.ones(m, n).sparsity()
        self.qp = ca.conic("nmpc_qp", cfg.qp_solver, {"h": H, "a": A},
                           conic_options(cfg.qp_solver))
        # trust-region radius in units of each actuator's range (the slack is not limited)
        self.radius = self.RADIUS_MAX
        self.tr_scale = prob.w_scale.copy()
        self.tr_scale[-1] = math.inf

    def reset(self) -> None:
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
        the step, or why there is none."""
        prob = self.prob
        tr = radius * self.tr_scale
        sol = self.qp(h=H, g=grad, a=pt.Jg, lba=-np.inf, uba=-pt.g,
                      lbx=np.maximum(prob.lbw - pt.w, -tr), ubx=np.minimum(prob.ubw - pt.w, tr))
        dw = sol["x"].full().ravel()
        stats = self.qp.stats()
        if not stats.get("success", True):
            return QpStep(failure=f"QP failed: {stats.get('return_status', '?')}")
        if not np.all(np.isfinite(dw)):   # DAQP can report success with a NaN step
            return QpStep(failure=f"QP failed: non-finite step (the QP solver reported success, "
                                  f"status {stats.get('return_status', '?')})")
        # a QP solver's 'success' is checked, not trusted (qrqp's was wrong on such QPs)
        viol = float(np.max(pt.g + pt.Jg @ dw))
        if viol > 1e-6:
            return QpStep(failure=f"QP failed: its step violates the linearised NOx limit by "
                                  f"{viol:.2g}")
        return QpStep(dw, np.maximum(sol["lam_a"].full().ravel(), 0.0))

    def iterate(self, p: np.ndarray, w0: np.ndarray, max_iter: int,
                budget_s: float | None = None) -> Iterate:
        prob, tol = self.prob, self.prob.cfg.sqp_tol
        t0 = time.perf_counter()
        pt = prob.linearize(np.clip(w0, prob.lbw, prob.ubw), p)
        status = SolveStatus.MAX_ITER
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
            if step.failure:
                if self.exact:        # an exact-Hessian QP that fails: Gauss-Newton's instead
                    H, grad = self._model(pt, p, lam, False)
                    step = self._qp(pt, H, grad, radius)
                if step.failure:
                    if it == 0:
                        return Iterate(pt.w, iters, SolveStatus.FAILED, step.failure, pt)
                    # the point reached is feasible and better than the warm start: keep it
                    return Iterate(pt.w, iters, SolveStatus.QP_FAILED,
                                   f"stopped at iteration {iters}: {step.failure}", pt)
            dw, lam_new = step.dw, step.lam
            size = float(np.max(np.abs(dw[:-1]) / prob.w_scale[:-1]))
            # a short step is convergence only where the trust region did not cut it short
            free = size < 0.5 * radius
            if size < tol and free:
                status = SolveStatus.CONVERGED  # a KKT point of the model: nothing left to take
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
                pt = trial
                lam, H = lam_new, None
            elif radius <= self.RADIUS_MIN:
                status = SolveStatus.STALLED    # no decrease even in the smallest region
                break
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                status = SolveStatus.BUDGET
                break
        self.radius = radius
        if self.rti:
            status = SolveStatus.RTI
        return Iterate(pt.w, iters, status, "", pt)


class IpoptSolver(ParametricSolver):
    """IPOPT on the same problem (exact Hessian): the converged reference."""

    name = "ipopt"

    def __init__(self, prob: OcpProblem, tol: float = 1e-9):
        super().__init__(prob)
        s = prob.sym
        nlp = {"x": s["w"], "p": s["p"], "f": s["J"], "g": s["g"]}
        self.nlp = ca.nlpsol("nmpc_ipopt", "ipopt", nlp, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.tol": tol,
            "ipopt.acceptable_tol": 1e-7, "ipopt.acceptable_iter": 5, "ipopt.max_iter": 200,
            "error_on_fail": False,
            "ipopt.mu_strategy": "adaptive", "ipopt.sb": "yes"})

    def iterate(self, p: np.ndarray, w0: np.ndarray, max_iter: int = 0,
                budget_s=None) -> Iterate:
        prob = self.prob
        sol = self.nlp(x0=np.clip(w0, prob.lbw, prob.ubw), p=p, lbx=prob.lbw, ubx=prob.ubw,
                       lbg=-np.inf, ubg=0.0)
        st = self.nlp.stats()
        # IPOPT relaxes bounds by ~1e-8: clip so that commands lie in the box exactly
        w = np.clip(sol["x"].full().ravel(), prob.lbw, prob.ubw)
        ok = st.get("success", False) or st.get("return_status") == "Solved_To_Acceptable_Level"
        return Iterate(w, int(st.get("iter_count", 0)), SolveStatus.CONVERGED if ok else SolveStatus.FAILED,
                       "" if ok else f"IPOPT: {st.get('return_status')}")
