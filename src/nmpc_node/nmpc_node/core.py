"""The LSTM-NMPC's core (pure, no rclpy): one solve per cycle from the estimated LSTM state, on
whichever solver the `solver` setting names (`make_solver`); the core itself names none.

It checks the inputs, keeps the warm start (the last solution, shifted by `ocp.initial_guess`),
and turns a solver's exception into a failed result with its reason: a failed solve is a status,
never an exception that ends the node.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from engine_lstm.artifact import Artifact

from .acados_solver import AcadosSolver
from .config import NmpcConfig
from .csqp import CompiledSqp, available as compiled_available
from .ocp import NmpcResult, OcpProblem, OperatingPoint, initial_guess
from .solver import Solver, failed
from .sqp import IpoptSolver, SqpSolver


@dataclass
class MadeSolver:
    solver: Solver
    cfg: NmpcConfig      # the settings it runs (another solver where the one asked fell back)
    note: str = ""       # why it is not the one asked for ('' if it is)


def make_solver(art: Artifact, cfg: NmpcConfig, progress=None) -> MadeSolver:
    """The solver of `cfg.solver`. One that cannot run here falls back, and says why: acados
    (not set up, a failed build) to the default solver, the compiled SQP (no compiler) to the
    Python SQP."""
    note = ""
    if cfg.solver.startswith("acados_"):
        try:
            return MadeSolver(AcadosSolver(art, cfg, cfg.solver[len("acados_"):], "mx",
                                           progress), cfg)
        except (RuntimeError, ValueError) as exc:
            default = NmpcConfig().solver
            note = f"solver {cfg.solver} refused: {exc}; using {default}"
            cfg = cfg.replace(solver=default)
    prob = OcpProblem(art, cfg)
    if cfg.solver == "ipopt":
        return MadeSolver(IpoptSolver(prob), cfg, note)
    if cfg.solver == "sqp_compiled":
        why = compiled_available(progress)
        if why is None:
            return MadeSolver(CompiledSqp(prob, progress=progress), cfg, note)
        note = ((note + "; ") if note else "") + (
            f"solver sqp_compiled is not available here ({why}); using the Python SQP "
            f"(solver sqp)")
        return MadeSolver(SqpSolver(prob), cfg, note)
    return MadeSolver(SqpSolver(prob, rti=cfg.solver == "rti"), cfg, note)


class NmpcCore:
    """The controller: one solve per cycle from the estimated LSTM state."""

    def __init__(self, art: Artifact, cfg: NmpcConfig | None = None, progress=None,
                 solver: Solver | None = None):
        """solver: one made already (a benchmark's acados row on SX code, say); else the one
        `cfg.solver` names."""
        cfg = cfg or NmpcConfig()
        made = MadeSolver(solver, cfg) if solver is not None else make_solver(art, cfg, progress)
        self.cfg, self.solver = made.cfg, made.solver
        # what the node should say once (WARN): a solver that fell back, and why
        self.solver_note = made.note
        self.solver_used = self.solver.name
        self.prob = self.solver.problem
        self.model_id = art.identity
        self.w_prev: np.ndarray | None = None    # the last solution: the next warm start

    def reset_warm_start(self) -> None:
        self.w_prev = None
        self.solver.reset()

    def solve(self, x0, u_prev, torque_ref, bias=(0.0, 0.0, 0.0), speed_rpm: float = 1500.0,
              budget_s: float | None = None, w0: np.ndarray | None = None) -> NmpcResult:
        t0 = time.perf_counter()
        point = OperatingPoint(np.asarray(x0, dtype=float), u_prev, np.asarray(torque_ref, float),
                               np.asarray(bias, float), speed_rpm)
        if not point.finite():
            self.reset_warm_start()
            return failed("non-finite state or input",
                          solve_time_ms=1e3 * (time.perf_counter() - t0))
        warm = initial_guess(self.prob, self.w_prev, u_prev) if w0 is None else w0
        try:
            res = self.solver.solve(self.prob, point, warm, budget_s)
        except self.solver.errors as exc:
            res = failed(f"{self.solver.error_what} error: {type(exc).__name__}: {exc}",
                         solve_time_ms=1e3 * (time.perf_counter() - t0))
        if not res.ok:
            self.reset_warm_start()
            return res
        self.w_prev = res.w
        return res
