"""NMPC settings: the paper's weights and bounds, the cost scales, the solver choice.

Every value is checked; a bad weight or bound is refused with the reason (ConfigError)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from engine_common.limits import FQ_MG, NOX_LIMIT_PPM, SOI_CAD_ATDC, VGT_PCT

SOLVERS = ("sqp", "rti", "ipopt")
# daqp: dual active set for small dense QPs (exact, ~0.07 ms here); qrqp returned 'success' with
# violated rows on 14 % of random test QPs of this shape (bench/qp_check.py); osqp: ADMM
QP_SOLVERS = ("daqp", "qrqp", "osqp")


class ConfigError(ValueError):
    pass


@dataclass(frozen=True)
class NmpcConfig:
    horizon: int = 5                 # prediction horizon P [cycles]
    control_horizon: int = 1         # control moves M (u held after M)
    # the paper's weights
    w_torque: float = 1.0
    w_nox: float = 0.2
    w_fq: float = 0.2
    w_du: float = 0.1
    # soft NOx limit: w_slack_quad s^2 + w_slack_lin s; the linear term makes the softening exact
    # (no violation while the constraint can be met) for multipliers below it
    w_slack_quad: float = 100.0
    w_slack_lin: float = 10.0
    # fixed scales: zero stays zero (no pull toward training means)
    torque_scale_nm: float = 10.0
    nox_scale_ppm: float = NOX_LIMIT_PPM
    fq_scale_mg: float = 12.0
    du_scale_fq_mg: float = FQ_MG.hi - FQ_MG.lo
    du_scale_soi_cad: float = SOI_CAD_ATDC.hi - SOI_CAD_ATDC.lo
    du_scale_vgt_pct: float = VGT_PCT.hi - VGT_PCT.lo
    nox_max_ppm: float = NOX_LIMIT_PPM
    fq_min_mg: float = FQ_MG.lo
    fq_max_mg: float = FQ_MG.hi
    soi_min_cad: float = SOI_CAD_ATDC.lo
    soi_max_cad: float = SOI_CAD_ATDC.hi
    vgt_min_pct: float = VGT_PCT.lo
    vgt_max_pct: float = VGT_PCT.hi
    offset_free: bool = True         # add the estimator's output bias to the predictions
    use_preview: bool = True         # use the reference preview over the horizon when sent
    # the OCP's model: each ReLU of the network as softplus of this sharpness (0: the exact,
    # kinked network). The kinks make the cost non-smooth: Newton-type solvers, IPOPT included,
    # stall or run to their iteration limit there (see docs/nmpc.md)
    relu_smoothing: float = 20.0
    # solver
    solver: str = "sqp"
    qp_solver: str = "daqp"
    hessian: str = "gauss-newton"    # gauss-newton | exact (Lagrangian, convexified): see BENCHMARKS.md
    max_sqp_iter: int = 5            # lockstep cap: results never depend on compute speed
    sqp_tol: float = 1e-3            # on the step, per actuator range (0.07 mg, 0.013 CAD, 0.03 %)
    # C code generation of the model functions: auto | jit | none. Off by default: for the MX
    # problem the CasADi VM's dense kernels beat the generated C (see BENCHMARKS.md)
    compile: str = "none"

    def __post_init__(self):
        problems = []
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                problems.append(f"{f.name} must be finite, got {v}")
        if not 1 <= self.horizon <= 50:
            problems.append(f"horizon must lie in 1..50, got {self.horizon}")
        if not 1 <= self.control_horizon <= self.horizon:
            problems.append(f"control_horizon must lie in 1..horizon ({self.horizon}), "
                            f"got {self.control_horizon}")
        for name in ("w_torque", "w_nox", "w_fq", "w_du", "w_slack_quad", "w_slack_lin"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.w_slack_quad <= 0 and self.w_slack_lin <= 0:
            problems.append("the slack needs a positive penalty (w_slack_quad or w_slack_lin)")
        for name in ("torque_scale_nm", "nox_scale_ppm", "fq_scale_mg", "du_scale_fq_mg",
                     "du_scale_soi_cad", "du_scale_vgt_pct"):
            if getattr(self, name) <= 0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)}")
        for lo, hi, box in (("fq_min_mg", "fq_max_mg", FQ_MG),
                            ("soi_min_cad", "soi_max_cad", SOI_CAD_ATDC),
                            ("vgt_min_pct", "vgt_max_pct", VGT_PCT)):
            a, b = getattr(self, lo), getattr(self, hi)
            if not (box.lo <= a < b <= box.hi):
                problems.append(f"{lo}..{hi} = {a}..{b} must be an interval inside the actuator "
                                f"limits {box.lo:g}..{box.hi:g}")
        if self.nox_max_ppm <= 0:
            problems.append(f"nox_max_ppm must be > 0, got {self.nox_max_ppm}")
        if self.solver not in SOLVERS:
            problems.append(f"solver must be one of {SOLVERS}, got '{self.solver}'")
        if self.hessian not in ("exact", "gauss-newton"):
            problems.append(f"hessian must be exact or gauss-newton, got '{self.hessian}'")
        if self.qp_solver not in QP_SOLVERS:
            problems.append(f"qp_solver must be one of {QP_SOLVERS}, got '{self.qp_solver}'")
        if not 1 <= self.max_sqp_iter <= 100:
            problems.append(f"max_sqp_iter must lie in 1..100, got {self.max_sqp_iter}")
        if not 0 <= self.relu_smoothing <= 1e4 or 0 < self.relu_smoothing < 1:
            problems.append(f"relu_smoothing must be 0 (off) or lie in 1..1e4, got "
                            f"{self.relu_smoothing}")
        if self.sqp_tol <= 0:
            problems.append(f"sqp_tol must be > 0, got {self.sqp_tol}")
        if self.compile not in ("auto", "jit", "none"):
            problems.append(f"compile must be auto, jit or none, got '{self.compile}'")
        if problems:
            raise ConfigError("; ".join(problems))

    @property
    def u_lo(self):
        return (self.fq_min_mg, self.soi_min_cad, self.vgt_min_pct)

    @property
    def u_hi(self):
        return (self.fq_max_mg, self.soi_max_cad, self.vgt_max_pct)

    def replace(self, **changes) -> "NmpcConfig":
        d = asdict(self)
        unknown = set(changes) - set(d)
        if unknown:
            raise ConfigError(f"unknown NMPC setting(s): {sorted(unknown)}")
        d.update(changes)
        return NmpcConfig(**d)

    def to_dict(self) -> dict:
        return asdict(self)
