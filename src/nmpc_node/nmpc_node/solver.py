"""The NMPC's solver interface: every solver answers `solve(problem, point, warm, budget_s)`
with an `NmpcResult` (docs/nmpc.md, "Solvers"). The controller core (`core.NmpcCore`) calls it
and names no solver; `core.make_solver` picks one from the `solver` setting.

Implementations: the compiled Gauss-Newton SQP (`csqp.CompiledSqp`, the default), the Python
SQP and IPOPT (`sqp`), and acados (`acados_solver.AcadosSolver`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .ocp import NmpcResult, OcpProblem, OperatingPoint, Point, SolveStatus


class Solver(Protocol):
    name: str          # the `solver` setting it answers to (config.SOLVERS)
    problem: OcpProblem
    # exceptions of solve() that are a failed solve, not a fault of the node: the core turns
    # them into a "failed" result, "<error_what> error: <type>: <text>"
    errors: tuple[type[BaseException], ...]
    error_what: str

    def reset(self) -> None:
        """Forget the warm start and whatever a failed solve may have left."""

    def solve(self, problem: OcpProblem, point: OperatingPoint, warm: np.ndarray,
              budget_s: float | None = None) -> NmpcResult:
        """The command at `point`. warm: the decision vector to start from (the previous
        solution shifted, `ocp.initial_guess`); a solver that keeps its own iterate (acados'
        multiple shooting) starts from that instead."""


def failed(reason: str, iterations: int = 0, solve_time_ms: float = 0.0,
           cpu_ms: float = 0.0) -> NmpcResult:
    """No command: a NaN one, which no caller may send."""
    return NmpcResult(np.full(3, math.nan), False, SolveStatus.FAILED, reason, iterations,
                      solve_time_ms=solve_time_ms, cpu_ms=cpu_ms)


@dataclass
class Iterate:
    """Where a solver on the parameter vector stopped: the decision vector, its iterations,
    the status (NmpcResult's), a reason ('' if none) and, where the solver evaluated it, the
    point at w (so it is not evaluated again)."""
    w: np.ndarray
    iterations: int
    status: str
    reason: str = ""
    point: Point | None = None


class ParametricSolver:
    """A solver on OcpProblem's parameter vector (single shooting on the decision w): the
    SQPs and IPOPT. Subclasses give `iterate`."""

    name = ""
    errors = (RuntimeError, ArithmeticError, ValueError, np.linalg.LinAlgError)
    error_what = "solver"
    params_with_gap = True      # the smoothing gap joins the bias in p (the C SQP adds its own)

    def __init__(self, problem: OcpProblem):
        self.problem = problem

    @property
    def prob(self) -> OcpProblem:
        return self.problem

    def reset(self) -> None:
        pass

    def iterate(self, p: np.ndarray, w0: np.ndarray, max_iter: int,
                budget_s: float | None) -> Iterate:
        raise NotImplementedError

    def solve(self, problem: OcpProblem, point: OperatingPoint, warm: np.ndarray,
              budget_s: float | None = None) -> NmpcResult:
        t0, c0 = time.perf_counter(), time.thread_time()
        p = problem.params_at(point, with_gap=self.params_with_gap)
        it = self.iterate(p, warm, problem.cfg.max_sqp_iter, budget_s)
        if it.status == SolveStatus.FAILED or not np.all(np.isfinite(it.w)):
            return failed(it.reason or "non-finite solution", it.iterations,
                          1e3 * (time.perf_counter() - t0))
        # the SQP's last accepted point is at w already (slack lifted)
        ev = it.point
        if ev is None or ev.w is not it.w:
            ev = problem.evaluate(it.w, p)
        return NmpcResult(ev.w[:3].copy(), True, it.status, it.reason, it.iterations, ev.J,
                          ev.slack, ev.torque, ev.nox, 1e3 * (time.perf_counter() - t0), ev.w,
                          1e3 * (time.thread_time() - c0))
