"""`solver: sqp_compiled`: the Gauss-Newton SQP of `sqp.SqpSolver` as one compiled C call.

The C source (`csrc/csqp.c`, with the model's step from engine_lstm's csrc/lstm_model.h) is built
once per (source and headers, compiler flags, CasADi) with the machine's C compiler, for the
baseline ISA with the portable flags (engine_common.cbuild: its solves are the same bits on every
CPU), and DAQP from the CasADi wheel; the shared object is cached beside the CasADi code
generation's (`ENGINE_MPC_CACHE`, default ~/.cache/engine_mpc/casadi); a process that finds it
loads it in milliseconds. Where it cannot be built (no compiler, no DAQP in the CasADi
wheel, a compile error) `available()` says why and the NMPC falls back to the Python SQP.
"""
from __future__ import annotations

import ctypes
import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np

from engine_common import cbuild
from engine_lstm.clstm import CSRC as LSTM_CSRC, pack_model

from .ocp import Point, SolveStatus
from .solver import Iterate, ParametricSolver

SOURCE = Path(__file__).parent / "csrc" / "csqp.c"
# --exclude-libs: DAQP's symbols stay private to this object (CasADi's own DAQP plugin may be
# loaded in the same process)
LINK = ("-Wl,--exclude-libs,ALL", "-Wl,-Bsymbolic", "-lm")
STATUS = tuple(SolveStatus)     # csqp_solve's status codes, in their order

_lib: ctypes.CDLL | None = None
_why_not: str | None = None


def _casadi_dir() -> Path:
    return Path(ca.__file__).parent


def shared_object(progress=None) -> Path:
    """The cached shared object, built first where missing. Raises RuntimeError with the reason."""
    cas = _casadi_dir()
    daqp = cas / "libdaqpstat.a"
    if cbuild.compiler() is None:
        raise RuntimeError("no C compiler found (gcc, cc or clang; or set CC)")
    if not daqp.exists() or not (cas / "include" / "daqp" / "api.h").exists():
        raise RuntimeError(f"the CasADi wheel at {cas} has no DAQP library and headers")
    return cbuild.shared_object(SOURCE, "csqp", cbuild.portable_flags(),
                                [f"-I{cas / 'include'}", str(daqp), *LINK], (ca.__version__,),
                                progress, "the compiled NMPC solver", includes=(LSTM_CSRC,))


def build_seconds() -> float:
    """How long the cached shared object took to build (0 where unknown)."""
    try:
        return float(shared_object().with_suffix(".build_s").read_text())
    except (RuntimeError, OSError, ValueError):
        return 0.0


def library(progress=None) -> ctypes.CDLL:
    global _lib, _why_not
    if _lib is not None:
        return _lib
    if _why_not is not None:
        raise RuntimeError(_why_not)
    try:
        lib = ctypes.CDLL(str(shared_object(progress)))
    except (RuntimeError, OSError) as exc:
        _why_not = str(exc)
        raise RuntimeError(_why_not) from None
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int)
    lib.csqp_new.restype = ctypes.c_void_p
    lib.csqp_new.argtypes = [ip, dp, ctypes.c_int]
    lib.csqp_free.argtypes = [ctypes.c_void_p]
    lib.csqp_solve.restype = ctypes.c_int
    lib.csqp_solve.argtypes = [ctypes.c_void_p, dp, dp, ip, dp, dp, dp]
    lib.csqp_output.argtypes = [ctypes.c_void_p, dp, dp, ctypes.c_double, ctypes.c_double, dp]
    lib.csqp_linearize.argtypes = [ctypes.c_void_p, dp, dp, dp, dp, dp, dp, dp, dp, dp]
    _lib = lib
    return lib


def available(progress=None) -> str | None:
    """None where the compiled solver can run here, else the reason it cannot."""
    try:
        library(progress)
    except RuntimeError as exc:
        return str(exc)
    return None


def _ptr(a: np.ndarray, kind=ctypes.c_double):
    return a.ctypes.data_as(ctypes.POINTER(kind))


def _pack(prob) -> tuple[np.ndarray, np.ndarray]:
    """(dims, data) of csqp_new from the settings and the artifact (its model part in
    engine_lstm's layout). math.sqrt rounds correctly everywhere (IEEE 754)."""
    art, cfg = prob.art, prob.cfg
    dims = [cfg.horizon, cfg.control_horizon, int(prob.smoothing_gap is not None)]
    data = [cfg.relu_smoothing,
            math.sqrt(cfg.w_torque), cfg.torque_scale_nm, math.sqrt(cfg.w_nox), cfg.nox_scale_ppm,
            math.sqrt(cfg.w_fq), cfg.fq_scale_mg, math.sqrt(cfg.w_du), cfg.du_scale_fq_mg,
            cfg.du_scale_soi_cad, cfg.du_scale_vgt_pct, cfg.nox_max_ppm,
            math.sqrt(cfg.w_slack_quad), cfg.w_slack_quad, cfg.w_slack_lin, cfg.sqp_tol]
    data += list(prob.lbw) + list(prob.ubw) + list(prob.w_scale)
    mdims, mdata = pack_model(art)
    return (np.concatenate([np.asarray(dims, np.intc), mdims]),
            np.concatenate([np.asarray(data, float), mdata]))


class CompiledSqp(ParametricSolver):
    """`sqp.SqpSolver` (Gauss-Newton) in C: the same iterations, state and statuses."""

    name = "sqp_compiled"
    RADIUS_MAX = 1.0
    params_with_gap = False      # csqp_solve adds the smoothing gap itself

    def __init__(self, prob, rti: bool = False, progress=None):
        super().__init__(prob)
        self.rti = rti
        self.lib = library(progress)
        dims, data = _pack(prob)
        self._h = self.lib.csqp_new(_ptr(dims, ctypes.c_int), _ptr(data), len(data))
        if not self._h:
            raise RuntimeError("the compiled NMPC solver refused the model's dimensions")
        P = prob.cfg.horizon
        self._io = np.zeros(3, np.intc)
        self._fo = np.zeros(4)
        self._tq, self._nx = np.zeros(P), np.zeros(P)
        self.radius = self.RADIUS_MAX
        self.inject_qp_failure_at = 0     # tests: the QP of this iteration fails (0: none)

    def __del__(self):
        h, lib = getattr(self, "_h", None), getattr(self, "lib", None)
        if h and lib is not None:
            lib.csqp_free(h)
            self._h = None

    def reset(self) -> None:
        self.radius = self.RADIUS_MAX

    def iterate(self, p: np.ndarray, w0: np.ndarray, max_iter: int,
                budget_s: float | None = None) -> Iterate:
        p = np.ascontiguousarray(p, float)
        w = np.array(w0, float).ravel()
        # the C side reads exactly these lengths: anything else is refused here, not overrun
        if p.shape != (self.prob.n_p,) or w.shape != (self.prob.n_w,):
            raise ValueError(f"compiled SQP: parameters of length {p.size} (needs "
                             f"{self.prob.n_p}) or a warm start of length {w.size} (needs "
                             f"{self.prob.n_w})")
        if not np.all(np.isfinite(w)):
            raise ValueError("compiled SQP: non-finite warm start")
        io, fo = self._io, self._fo
        io[:] = (max_iter, int(self.rti), self.inject_qp_failure_at)
        # NaN: no budget (any number, negative included, is a deadline, as in SqpSolver)
        fo[:] = (self.radius, math.nan if budget_s is None else budget_s, 0.0, 0.0)
        if self.lib.csqp_solve(self._h, _ptr(p), _ptr(w), _ptr(io, ctypes.c_int), _ptr(fo),
                               _ptr(self._tq), _ptr(self._nx)) != 0:
            raise RuntimeError("the compiled NMPC solver could not allocate its work space")
        iters, status, why = int(io[0]), STATUS[io[1]], int(io[2])
        self.radius = float(fo[0])
        reason = ""
        if why:
            what = {1: f"QP failed: {int(fo[3])}",
                    2: "QP failed: non-finite step (the QP solver reported success, status 1)",
                    3: f"QP failed: its step violates the linearised NOx limit by {fo[3]:.2g}"}[why]
            reason = what if status == SolveStatus.FAILED else f"stopped at iteration {iters}: {what}"
        return Iterate(w, iters, status, reason,
                       Point(w, float(fo[2]), self._tq.copy(), self._nx.copy()))

    # for tests: the C problem against the CasADi one
    def linearize(self, w, p):
        prob = self.prob
        P, n_w, n_r = prob.cfg.horizon, prob.n_w, prob.n_r
        w = np.array(w, float)
        r, g = np.zeros(n_r), np.zeros(P)
        Jr, Jg = np.zeros((n_r, n_w)), np.zeros((P, n_w))
        tq, nx, J = np.zeros(P), np.zeros(P), np.zeros(1)
        self.lib.csqp_linearize(self._h, _ptr(np.ascontiguousarray(p, float)), _ptr(w), _ptr(r),
                                _ptr(g), _ptr(Jr), _ptr(Jg), _ptr(tq), _ptr(nx), _ptr(J))
        return Point(w, float(J[0]), tq, nx, r, Jr, g, Jg)

    def output(self, x0, u, speed_rpm: float = 1500.0, beta: float = -1.0) -> np.ndarray:
        y = np.zeros(3)
        self.lib.csqp_output(self._h, _ptr(np.ascontiguousarray(x0, float)),
                             _ptr(np.ascontiguousarray(u, float)), float(speed_rpm), beta, _ptr(y))
        return y


if __name__ == "__main__":      # `python -m nmpc_node.csqp`: build it now, say where
    try:
        print(shared_object(lambda s: print(s, file=sys.stderr)))
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
