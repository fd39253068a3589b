"""The LSTM-NMPC as a controller (no rclpy): `NmpcCore` plus its fault policy, so that the node
and the pure closed loop (`closed_loop.NmpcLoop`) behave alike.

Fault policy: on a refused or non-finite state, a solver failure, an injected failure (tests) or
a blown wall-clock budget (real-time runs only), send the last good command (the safe one before
any), say why, and reset the warm start, which a failed solve may have left anywhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from engine_common.limits import CONTROLLER_SAFE_COMMAND

if TYPE_CHECKING:   # CasADi loads with the core, not with `nmpc_node --help`
    from .core import NmpcCore
    from .ocp import NmpcResult


@dataclass
class Decision:
    u: np.ndarray                     # command k+1
    held: bool                        # the last good (or the safe) command, for `reason`
    reason: str                       # why held, or a caveat of a usable answer ('' if none)
    result: NmpcResult | None        # the solve behind `u` (None when held)
    solve_time_ms: float = 0.0        # the solver's time, spent even when its answer is refused
    solve: NmpcResult | None = None   # the solver's own answer (None: no solve was attempted)

    @property
    def warn(self) -> bool:
        return self.held or bool(self.reason)


class NmpcController:
    def __init__(self, core: NmpcCore, safe=CONTROLLER_SAFE_COMMAND, budget_ms: float = 0.0,
                 fail_cycles=()):
        self.core = core
        self.safe = np.asarray(safe, float)
        self.budget_ms = float(budget_ms)
        self.fail_cycles = {int(c) for c in fail_cycles}
        self.last_good: np.ndarray | None = None

    def step(self, k1: int, x, t_ref, bias, speed_rpm: float, refused: bool = False,
             why_refused: str = "", state_cycle: int | None = None,
             applied=None) -> Decision:
        """Command k1 from the estimated state of cycle k1 - 1 and the reference from k1 on.

        applied: the command the plant applied at cycle k1 - 1 (its measurement says), the u₋₁
        of the move penalty, so that a switch from another controller (or a restart) is
        bumpless; None where no controller's command was applied yet (cycle 0 is the initial
        steady state): then the last good answer, none at the start."""
        x = np.asarray(x, dtype=float)
        reason, result, solve_ms, raw = "", None, 0.0, None
        if refused or x.size != self.core.prob.art.arch.n_x or not np.all(np.isfinite(x)):
            k = k1 - 1 if state_cycle is None else state_cycle
            reason = f"state {k} refused ({why_refused or 'bad state'}): holding"
        elif k1 in self.fail_cycles:
            reason = "injected solver failure: holding"
        else:
            budget = self.budget_ms * 1e-3 or None
            u_prev = self.last_good if applied is None else np.asarray(applied, dtype=float)
            result = raw = self.core.solve(x, u_prev, t_ref, bias, speed_rpm, budget)
            solve_ms = result.solve_time_ms
            if not result.ok:
                reason, result = f"solver failed ({result.reason}): holding", None
            elif budget and solve_ms > 1e3 * budget:
                reason, result = f"budget blown ({solve_ms:.1f} ms): holding", None
        if result is None:
            self.core.reset_warm_start()
            u = self.last_good if self.last_good is not None else self.safe
            return Decision(u, True, reason, None, solve_ms, raw)
        self.last_good = result.u
        # a usable answer may carry a caveat (e.g. a later QP failed): sent, and said
        return Decision(result.u, False, result.reason, result, solve_ms, raw)

    @staticmethod
    def status_fields(d: Decision) -> dict:
        """The ControllerStatus fields of a decision (NaN where no solve stands behind it)."""
        r = d.result
        return dict(held=d.held, solve_time_ms=d.solve_time_ms,
                    iterations=r.iterations if r else 0,
                    cost=r.cost if r else math.nan, slack=r.slack if r else math.nan,
                    predicted_torque_nm=float(r.predicted_torque_nm[0]) if r else math.nan,
                    predicted_nox_ppm=float(r.predicted_nox_ppm[0]) if r else math.nan)
