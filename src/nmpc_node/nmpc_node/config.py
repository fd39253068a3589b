"""NMPC settings: the paper's weights and bounds, the cost scales, the solver choice.

Every value is checked; a bad weight or bound is refused with the reason (ConfigError)."""
from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from engine_common.limits import FQ_MG, NOX_LIMIT_PPM, SOI_CAD_ATDC, VGT_PCT

SOLVERS = ("sqp_compiled", "sqp", "rti", "ipopt", "acados_sqp", "acados_rti", "acados_param")
# daqp: dual active set for small dense QPs (exact, ~0.07 ms here); qrqp returned 'success' with
# violated rows on 14 % of random test QPs of this shape (bench/qp_check.py); osqp: ADMM
QP_SOLVERS = ("daqp", "qrqp", "osqp")


class ConfigError(ValueError):
    pass


def conic_options(qp_solver: str) -> dict:
    """CasADi conic options of a QP solver of QP_SOLVERS: quiet, failures returned (and checked
    by the caller), osqp at tight tolerances."""
    opts = {"error_on_fail": False}
    if qp_solver == "qrqp":
        opts.update(print_iter=False, print_header=False)
    elif qp_solver == "osqp":
        opts["osqp"] = {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True}
    return opts


def _setting(default, doc: str, range_: tuple | None = None):
    """A field with its description and, where it is a hard limit, its range: the node declares
    its parameter from them (every other check is __post_init__'s, with its own reason)."""
    return field(default=default, metadata={"doc": doc, "range": range_})


def of_kind(value, default) -> bool:
    """`value` can stand where `default` does: a bool for a bool, an int for an int, a number
    for a float, a string for a string."""
    if isinstance(default, bool):
        return isinstance(value, (bool, np.bool_))
    if isinstance(default, int):          # numpy's integers too
        return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if isinstance(default, float):
        return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    return isinstance(value, type(default))


def kind_of(default) -> str:
    return {bool: "true or false", int: "an integer", float: "a number",
            str: "a string"}.get(type(default), type(default).__name__)


class Settings:
    """What the MPC settings share (the NMPC's and the LPV-MPC's): the actuator box of the
    problem and a checked copy with changes."""

    what = "NMPC"

    @property
    def u_lo(self):
        return (self.fq_min_mg, self.soi_min_cad, self.vgt_min_pct)

    @property
    def u_hi(self):
        return (self.fq_max_mg, self.soi_max_cad, self.vgt_max_pct)

    def replace(self, **changes):
        d = asdict(self)
        unknown = set(changes) - set(d)
        if unknown:
            raise ConfigError(f"unknown {self.what} setting(s): {sorted(unknown)}")
        d.update(changes)
        return type(self)(**d)


@dataclass(frozen=True)
class NmpcConfig(Settings):
    horizon: int = _setting(5, "prediction horizon P [cycles]", (1, 50))
    control_horizon: int = _setting(1, "control moves M [cycles] (the command is held after M)",
                                    (1, 50))
    # the paper's weights
    w_torque: float = _setting(1.0, "weight of torque tracking")
    w_nox: float = _setting(0.2, "weight of NOx")
    w_fq: float = _setting(0.2, "weight of fuel (FQ)")
    w_du: float = _setting(0.1, "weight of actuator moves (delta u)")
    # soft NOx limit: w_slack_quad s^2 + w_slack_lin s; the linear term makes the softening exact
    # (no violation while the constraint can be met) for multipliers below it
    w_slack_quad: float = _setting(100.0, "quadratic weight of the NOx-limit slack")
    w_slack_lin: float = _setting(10.0, "linear weight of the NOx-limit slack (exact "
                                  "softening below it)")
    # fixed scales: zero stays zero (no pull toward training means)
    torque_scale_nm: float = _setting(10.0, "scale of the torque error [N m]")
    nox_scale_ppm: float = _setting(NOX_LIMIT_PPM, "scale of NOx [ppm]")
    fq_scale_mg: float = _setting(12.0, "scale of FQ [mg]")
    du_scale_fq_mg: float = _setting(FQ_MG.hi - FQ_MG.lo, "scale of FQ moves [mg]")
    du_scale_soi_cad: float = _setting(SOI_CAD_ATDC.hi - SOI_CAD_ATDC.lo,
                                       "scale of SOI moves [CAD]")
    du_scale_vgt_pct: float = _setting(VGT_PCT.hi - VGT_PCT.lo, "scale of VGT moves [%]")
    nox_max_ppm: float = _setting(NOX_LIMIT_PPM, "soft NOx limit [ppm]")
    fq_min_mg: float = _setting(FQ_MG.lo, "FQ lower bound [mg]", (FQ_MG.lo, FQ_MG.hi))
    fq_max_mg: float = _setting(FQ_MG.hi, "FQ upper bound [mg]", (FQ_MG.lo, FQ_MG.hi))
    soi_min_cad: float = _setting(SOI_CAD_ATDC.lo, "SOI lower bound [CAD aTDC]",
                                  (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi))
    soi_max_cad: float = _setting(SOI_CAD_ATDC.hi, "SOI upper bound [CAD aTDC]",
                                  (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi))
    vgt_min_pct: float = _setting(VGT_PCT.lo, "VGT lower bound [%]", (VGT_PCT.lo, VGT_PCT.hi))
    vgt_max_pct: float = _setting(VGT_PCT.hi, "VGT upper bound [%]", (VGT_PCT.lo, VGT_PCT.hi))
    offset_free: bool = _setting(True, "add the estimator's output bias to the predictions")
    use_preview: bool = _setting(True, "use the reference preview over the horizon when sent")
    # the OCP's model: each ReLU of the network as softplus of this sharpness (0: the exact,
    # kinked network). The kinks make the cost non-smooth: Newton-type solvers, IPOPT included,
    # stall or run to their iteration limit there (see docs/nmpc.md)
    relu_smoothing: float = _setting(20.0, "sharpness of the softplus that replaces each ReLU "
                                     "in the OCP's model (0: the exact network)")
    # solver
    # sqp_compiled: the Gauss-Newton SQP as one compiled C call (csqp.py); sqp: the same algorithm
    # in Python over CasADi calls (any qp_solver, exact Hessian)
    solver: str = _setting("sqp_compiled", "solver: sqp_compiled | sqp | rti | ipopt | "
                           "acados_sqp | acados_rti | acados_param")
    qp_solver: str = _setting("daqp", "QP solver of the SQP: daqp | qrqp | osqp")
    hessian: str = _setting("gauss-newton", "gauss-newton | exact (Lagrangian, convexified)")
    max_sqp_iter: int = _setting(5, "SQP iterations per cycle (the lockstep cap: results never "
                                 "depend on compute speed)", (1, 100))
    sqp_tol: float = _setting(1e-3, "step tolerance, per actuator range")
    # C code generation of the model functions: auto | jit | none. Off by default: for the MX
    # problem the CasADi VM's dense kernels beat the generated C (see BENCHMARKS.md)
    compile: str = _setting("none", "C code generation of the model functions: auto | jit | none")

    def __post_init__(self):
        # a value of the wrong kind (a string from a command line, a weight as true) is refused
        # by name before any comparison could fail on it
        wrong = [f"{f.name} must be {kind_of(f.default)}, got {getattr(self, f.name)!r}"
                 for f in fields(self) if not of_kind(getattr(self, f.name), f.default)]
        if wrong:
            raise ConfigError("; ".join(wrong))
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
        if self.solver.startswith("acados_") and self.control_horizon != 1:
            problems.append(f"solver {self.solver} holds one move: control_horizon must be 1 "
                            f"(this acados has no move blocking), got {self.control_horizon}")
        if self.solver == "sqp_compiled" and self.hessian != "gauss-newton":
            problems.append("hessian exact needs solver sqp (sqp_compiled is Gauss-Newton)")
        if self.solver == "sqp_compiled" and self.qp_solver != "daqp":
            problems.append(f"qp_solver {self.qp_solver} needs solver sqp (sqp_compiled solves "
                            f"its QPs with DAQP)")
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


    def to_dict(self) -> dict:
        return asdict(self)


# The configurations the two NMPC controllers run (docs/nmpc.md, "Configurations").
# The paper's: its horizon (P 5, one move: what its MABX could solve in 12 ms) and weights; the
# controller `nmpc` runs it on the paper's model, for the paper's tables.
PAPER = NmpcConfig()
# The default NMPC, the controller `nmpc_speed` on the speed-aware model: a second move tracks
# the load to about 1 % (one move: 1.3-1.5 %), so the torque weight gives half of itself back to
# NOx and fuel, and a NOx weight a little under the paper's holds the fuel within the ECU's
# + 0.5 % at 1200 rpm, where it binds (at 1500 and 1800 rpm it has room): `engine-mpc bench
# pareto`, docs/results.md, "The default NMPC".
DEFAULT = NmpcConfig(control_horizon=2, w_torque=0.5, w_nox=0.18)
CONFIGS = {"nmpc": PAPER, "nmpc_speed": DEFAULT}


def config_of(controller: str) -> NmpcConfig:
    """The configuration an NMPC controller runs by default (`nmpc`, `nmpc_speed`)."""
    try:
        return CONFIGS[controller]
    except KeyError:
        raise ConfigError(f"no NMPC configuration for controller '{controller}' (known: "
                          f"{', '.join(CONFIGS)})") from None
