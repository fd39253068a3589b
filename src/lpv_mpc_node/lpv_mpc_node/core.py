"""The LPV-MPC's pure core (no rclpy): the paper's problem on the LPV model frozen at the current
load, solved as one convex QP per cycle, plus its output-bias estimator and fault policy.

The problem is the NMPC's (docs/nmpc.md): the same horizon, control horizon, cost terms, fixed
scales, bounds, soft NOx limit and reference preview; only the model differs. With the model
frozen, every prediction is affine in the moves z, so the cost (a sum of squares plus the
slack's linear term) is a convex quadratic and the NOx rows are linear: one QP, solved by DAQP
through CasADi's conic interface, its answer checked against its rows.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields

import casadi as ca
import numpy as np

from engine_common.limits import CONTROLLER_SAFE_COMMAND, FQ_MG, SOI_CAD_ATDC, VGT_PCT
from nmpc_node.config import ConfigError, NmpcConfig, Settings, conic_options

from .model import DEFAULT_SPEED_RPM, LpvArx

_N = NmpcConfig()     # the NMPC's problem: every shared setting starts from its value
_NMPC_FIELDS = {f.name for f in fields(NmpcConfig)}

__all__ = ["ConfigError", "LpvConfig", "LpvEstimator", "LpvMpcCore", "LpvController",
           "SCHEDULED"]


def _setting(default, doc: str, range_: tuple | None = None):
    return field(default=default, metadata={"doc": doc, "range": range_})


@dataclass(frozen=True)
class LpvConfig(Settings):
    what = "LPV-MPC"
    horizon: int = _setting(_N.horizon, "prediction horizon P [cycles]", (1, 50))
    control_horizon: int = _setting(_N.control_horizon, "control moves M [cycles]", (1, 50))
    w_torque: float = _setting(_N.w_torque, "weight of torque tracking")
    # the weight at which its average FQ on paper_1500 is the NMPC's (bench/sweep_lpv.py;
    # docs/lpv_mpc.md, "A fair comparison"); the NMPC's own is 0.2
    w_nox: float = _setting(0.0841, "weight of NOx")
    w_fq: float = _setting(_N.w_fq, "weight of fuel (FQ)")
    w_du: float = _setting(_N.w_du, "weight of actuator moves (delta u)")
    w_slack_quad: float = _setting(_N.w_slack_quad, "quadratic weight of the NOx-limit slack")
    w_slack_lin: float = _setting(_N.w_slack_lin, "linear weight of the NOx-limit slack")
    torque_scale_nm: float = _setting(_N.torque_scale_nm, "scale of the torque error [N m]")
    nox_scale_ppm: float = _setting(_N.nox_scale_ppm, "scale of NOx [ppm]")
    fq_scale_mg: float = _setting(_N.fq_scale_mg, "scale of FQ [mg]")
    du_scale_fq_mg: float = _setting(_N.du_scale_fq_mg, "scale of FQ moves [mg]")
    du_scale_soi_cad: float = _setting(_N.du_scale_soi_cad, "scale of SOI moves [CAD]")
    du_scale_vgt_pct: float = _setting(_N.du_scale_vgt_pct, "scale of VGT moves [%]")
    nox_max_ppm: float = _setting(_N.nox_max_ppm, "soft NOx limit [ppm]")
    fq_min_mg: float = _setting(_N.fq_min_mg, "FQ lower bound [mg]", (FQ_MG.lo, FQ_MG.hi))
    fq_max_mg: float = _setting(_N.fq_max_mg, "FQ upper bound [mg]", (FQ_MG.lo, FQ_MG.hi))
    soi_min_cad: float = _setting(_N.soi_min_cad, "SOI lower bound [CAD aTDC]",
                                  (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi))
    soi_max_cad: float = _setting(_N.soi_max_cad, "SOI upper bound [CAD aTDC]",
                                  (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi))
    vgt_min_pct: float = _setting(_N.vgt_min_pct, "VGT lower bound [%]", (VGT_PCT.lo, VGT_PCT.hi))
    vgt_max_pct: float = _setting(_N.vgt_max_pct, "VGT upper bound [%]", (VGT_PCT.lo, VGT_PCT.hi))
    offset_free: bool = _setting(_N.offset_free, "add the filtered output bias to the predictions")
    use_preview: bool = _setting(_N.use_preview, "use the reference preview over the horizon")
    bias_filter: float = _setting(0.9, "output-bias filter a: b = a b + (1 - a)(y - y_hat) "
                                  "(the NMPC estimator's)", (0.0, 0.999))
    qp_solver: str = _setting("daqp", "QP solver: daqp | qrqp | osqp")

    def __post_init__(self):
        # every setting the NMPC also has is checked by the NMPC's own rules, with its reasons
        shared = {f.name: getattr(self, f.name) for f in fields(self) if f.name in _NMPC_FIELDS}
        problems = []
        try:
            NmpcConfig(**shared)
        except ConfigError as exc:
            problems.append(str(exc))
        if not (isinstance(self.bias_filter, (int, float)) and 0.0 <= self.bias_filter < 1.0):
            problems.append(f"bias_filter must lie in [0, 1), got {self.bias_filter}")
        if problems:
            raise ConfigError("; ".join(problems))



# -- the output history and its bias ------------------------------------------------------------
@dataclass
class History:
    cycle: int
    y: np.ndarray        # (na, 3) y_k, y_{k-1}, ...
    u: np.ndarray        # (nb - 1, 3) u_k, ...
    bias: np.ndarray     # filtered y - y_hat (one step)
    speed_rpm: float = DEFAULT_SPEED_RPM   # of cycle k: where a model scheduled on speed is frozen
    refused: bool = False
    initialized: bool = False
    reason: str = ""


# What the controller `lpv` runs (on model.CONTROLLER_MODEL): the default NMPC's moves and torque
# weight (nmpc_node.config.DEFAULT), and the NOx weight at which its average FQ on paper_1500
# is that NMPC's (33.27 mg, bisected in the pure loops): the paper's way of comparing the two.
SCHEDULED = LpvConfig(control_horizon=2, w_torque=0.5, w_nox=0.0856)


class LpvEstimator:
    """Keeps the measured history the ARX model predicts from and the offset-free output bias
    b ← a·b + (1 − a)(y_k − ŷ_k|k−1), as the LSTM estimator does for the NMPC.

    The first measurement, a gap in cycle indices or a cycle going back starts the history
    anew at that measurement held (the engine at a steady state); a measurement with a
    non-finite value is refused (history held)."""

    def __init__(self, model: LpvArx, bias_filter: float = 0.9):
        self.model, self.alpha = model, float(bias_filter)
        s = model.structure
        self.na, self.nu = s.na, max(s.nb - 1, 0)
        self.y: np.ndarray | None = None
        self.u: np.ndarray | None = None
        self.bias = np.zeros(3)
        self.last_cycle: int | None = None
        self.speed = DEFAULT_SPEED_RPM
        self.initializations = self.refusals = 0

    def update(self, cycle: int, u_applied, y_measured,
               speed_rpm: float = DEFAULT_SPEED_RPM) -> History:
        u, y = np.asarray(u_applied, float), np.asarray(y_measured, float)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y)) and math.isfinite(speed_rpm)):
            self.refusals += 1
            held = self._state(cycle)
            held.refused, held.reason = True, (f"non-finite measurement (u {u.tolist()}, "
                                               f"y {y.tolist()}, speed {speed_rpm}): history "
                                               "held")
            return held
        reason = ""
        if self.y is None or self.last_cycle is None:
            reason = "history started at the first measurement"
        elif cycle < self.last_cycle:
            reason = f"reset (cycle {self.last_cycle} -> {cycle}): history restarted"
        elif cycle > self.last_cycle + 1:
            reason = f"gap in cycles ({self.last_cycle} -> {cycle}): history restarted"
        if reason:
            self.y = np.tile(y, (self.na, 1))
            self.u = np.tile(u, (self.nu, 1))
            self.bias = np.zeros(3)
            self.initializations += 1
        else:
            y_hat = self.model.predict_one(self.y, np.vstack([u[None], self.u])[:self.nu + 1],
                                           float(self.y[0, 0]), float(speed_rpm))
            self.bias = self.alpha * self.bias + (1.0 - self.alpha) * (y - y_hat)
            self.y = np.vstack([y[None], self.y])[:self.na]
            self.u = np.vstack([u[None], self.u])[:self.nu]
        self.last_cycle, self.speed = cycle, float(speed_rpm)
        out = self._state(cycle)
        out.initialized, out.reason = bool(reason), reason
        return out

    def _state(self, cycle: int) -> History:
        y = self.y if self.y is not None else np.full((self.na, 3), math.nan)
        u = self.u if self.u is not None else np.full((self.nu, 3), math.nan)
        return History(cycle, y.copy(), u.copy(), self.bias.copy(), self.speed)


# -- the QP ----------------------------------------------------------------------------------------
@dataclass
class LpvResult:
    ok: bool
    u: np.ndarray                 # command k+1 (the first move)
    status: str                   # solved | failed
    reason: str = ""
    cost: float = math.nan
    slack: float = math.nan
    predicted_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    predicted_nox_ppm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solve_time_ms: float = 0.0
    iterations: int = 1


class LpvMpcCore:
    def __init__(self, model: LpvArx, cfg: LpvConfig = LpvConfig()):
        self.model, self.cfg = model, cfg
        M = cfg.control_horizon
        self.n_z = 3 * M + 1
        H = ca.DM.ones(self.n_z, self.n_z).sparsity()
        A = ca.DM.ones(cfg.horizon, self.n_z).sparsity()
        self.qp = ca.conic("lpv_qp", cfg.qp_solver, {"h": H, "a": A},
                           conic_options(cfg.qp_solver))
        self.lbz = np.array(cfg.u_lo * M + (0.0,))
        self.ubz = np.array(cfg.u_hi * M + (math.inf,))
        self.du_scale = np.array([cfg.du_scale_fq_mg, cfg.du_scale_soi_cad, cfg.du_scale_vgt_pct])
        self._build(ca)

    def _build(self, ca) -> None:
        """The QP's data as one CasADi function of the cycle's parameters p = [history, load,
        bias, reference, previous command, move switch]: the cost is quadratic in z and the NOx
        rows affine, so H, the gradient at z = 0, the rows' Jacobian and their offsets are the
        whole QP. The NMPC's terms (docs/nmpc.md, "The problem"), on the frozen LPV model."""
        cfg, m = self.cfg, self.model
        s, P, M = m.structure, cfg.horizon, cfg.control_horizon
        yp = ca.SX.sym("y_past", s.na, 3)
        up = ca.SX.sym("u_past", max(s.nb - 1, 0), 3)
        rho, bias = ca.SX.sym("load"), ca.SX.sym("bias", 3)
        t_ref, u_prev, du_on = ca.SX.sym("t_ref", P), ca.SX.sym("u_prev", 3), ca.SX.sym("du_on")
        speed = ca.SX.sym("speed")
        z = ca.SX.sym("z", self.n_z)
        ys = m.symbolic(yp, up, rho, z[:-1], P, M, speed)
        sl = z[-1]
        du = ca.DM(self.du_scale)
        res, rows, torque, nox = [], [], [], []
        last = u_prev
        for i in range(P):
            u_i = z[3 * min(i, M - 1):3 * min(i, M - 1) + 3]
            t_i, n_i = ys[i][0] + bias[0], ys[i][2] + bias[2]
            torque.append(t_i)
            nox.append(n_i)
            res += [math.sqrt(cfg.w_torque) * (t_i - t_ref[i]) / cfg.torque_scale_nm,
                    math.sqrt(cfg.w_nox) * n_i / cfg.nox_scale_ppm,
                    math.sqrt(cfg.w_fq) * u_i[0] / cfg.fq_scale_mg]
            if i < M:       # no previous command (du_on 0): no move penalty, as the NMPC
                res.append(math.sqrt(cfg.w_du) * du_on * (u_i - last) / du)
                last = u_i
            rows.append(n_i / cfg.nox_max_ppm - 1.0 - sl)
        res.append(math.sqrt(cfg.w_slack_quad) * sl)
        r, gv = ca.vertcat(*res), ca.vertcat(*rows)
        J = ca.sumsqr(r) + cfg.w_slack_lin * sl
        p = ca.vertcat(ca.vec(yp), ca.vec(up), rho, bias, t_ref, u_prev, du_on, speed)
        H, grad = ca.hessian(J, z)
        data = ca.Function("lpv_qp_data", [z, p], [H, grad, ca.jacobian(gv, z), gv])
        evaluate = ca.Function("lpv_eval", [z, p], [J, gv, ca.vertcat(*torque),
                                                    ca.vertcat(*nox)])
        # one call per cycle: QP data, the QP, and the answer's cost, rows and predictions.
        # Each call from Python costs tens of microseconds here, far more than DAQP's solve
        pm = ca.MX.sym("p", p.shape[0])
        Hm, gm, Am, g0 = data(ca.DM.zeros(self.n_z), pm)
        # + 1e-9 I: strictly convex, as the NMPC's Gauss-Newton QP
        sol = self.qp(h=Hm + 1e-9 * ca.DM.eye(self.n_z), g=gm, a=Am, lba=-math.inf, uba=-g0,
                      lbx=self.lbz, ubx=self.ubz)
        Jz, gz, tq, nx = evaluate(sol["x"], pm)
        self.step_fn = ca.Function("lpv_step", [pm], [ca.vertcat(sol["x"], Jz, gz, tq, nx)])
        self._nu = max(s.nb - 1, 0)

    def params(self, hist: History, t_ref, u_prev) -> np.ndarray:
        b = hist.bias if self.cfg.offset_free else np.zeros(3)
        up = np.zeros(3) if u_prev is None else np.asarray(u_prev, float)
        # CasADi's vec is column-major: the history matrices go in as their transposes' rows
        return np.concatenate([np.asarray(hist.y, float).ravel(order="F"),
                               np.asarray(hist.u, float).reshape(self._nu, 3).ravel(order="F"),
                               [float(hist.y[0, 0])], b, t_ref, up,
                               [0.0 if u_prev is None else 1.0, float(hist.speed_rpm)]])

    def solve(self, hist: History, torque_ref, u_prev=None) -> LpvResult:
        """Command k+1 from the history of cycle k and the reference from k+1 on (torque_ref:
        one demand held over the horizon, or the demand and its preview)."""
        t0 = time.perf_counter()
        cfg, P = self.cfg, self.cfg.horizon
        t_ref = list(torque_ref)[:P] if cfg.use_preview else list(torque_ref)[:1]
        t_ref = np.array(t_ref + [t_ref[-1]] * (P - len(t_ref)), float)
        p = self.params(hist, t_ref, u_prev)
        if not np.all(np.isfinite(p)):
            return self._fail("non-finite QP data (history, bias or reference)", t0)
        out = self.step_fn(p).full().ravel()
        nz = self.n_z
        z, J, rows = out[:nz], out[nz], out[nz + 1:nz + 1 + P]
        tq, nx = out[nz + 1 + P:nz + 1 + 2 * P], out[nz + 1 + 2 * P:]
        # the answer is checked, not trusted: finite, inside the box, the NOx rows held
        if not np.all(np.isfinite(out)):
            return self._fail("QP failed: non-finite answer", t0)
        viol = float(np.max(rows))
        if viol > 1e-6 or np.any(z < self.lbz - 1e-6) or np.any(z > self.ubz + 1e-6):
            return self._fail(f"QP failed: its answer violates its rows by {max(viol, 0):.2g}", t0)
        return LpvResult(True, np.clip(z[:3], self.lbz[:3], self.ubz[:3]), "solved", "",
                         float(J), float(z[-1]), tq, nx, 1e3 * (time.perf_counter() - t0))

    @staticmethod
    def _fail(reason: str, t0: float) -> LpvResult:
        return LpvResult(False, np.full(3, math.nan), "failed", reason,
                         solve_time_ms=1e3 * (time.perf_counter() - t0))


@dataclass
class Decision:
    u: np.ndarray
    held: bool
    reason: str
    result: LpvResult | None
    solve_time_ms: float = 0.0

    @property
    def warn(self) -> bool:
        return self.held or bool(self.reason)


class LpvController:
    """The core plus its fault policy (the NMPC's): on a refused history or a failed QP, send
    the last good command (the safe one before any) and say why."""

    def __init__(self, core: LpvMpcCore, safe=CONTROLLER_SAFE_COMMAND, fail_cycles=()):
        self.core = core
        self.safe = np.asarray(safe, float)
        self.fail_cycles = {int(c) for c in fail_cycles}
        self.last_good: np.ndarray | None = None

    def step(self, k1: int, hist: History, t_ref, applied=None) -> Decision:
        reason, result, ms = "", None, 0.0
        if hist.refused or not np.all(np.isfinite(hist.y)):
            reason = f"history {hist.cycle} refused ({hist.reason or 'no measurement'}): holding"
        elif k1 in self.fail_cycles:
            reason = "injected QP failure: holding"
        else:
            u_prev = self.last_good if applied is None else np.asarray(applied, float)
            res = self.core.solve(hist, t_ref, u_prev)
            ms = res.solve_time_ms
            if res.ok:
                result = res
            else:
                reason = f"{res.reason}: holding"
        if result is None:
            u = self.last_good if self.last_good is not None else self.safe
            return Decision(u.copy(), True, reason, None, ms)
        self.last_good = result.u
        return Decision(result.u, False, "", result, ms)

    @staticmethod
    def status_fields(d: Decision) -> dict:
        r = d.result
        return dict(held=d.held, solve_time_ms=d.solve_time_ms, iterations=r.iterations if r else 0,
                    cost=r.cost if r else math.nan, slack=r.slack if r else math.nan,
                    predicted_torque_nm=float(r.predicted_torque_nm[0]) if r else math.nan,
                    predicted_nox_ppm=float(r.predicted_nox_ppm[0]) if r else math.nan)
