"""The LSTM state estimator's pure core (no rclpy): propagates the LSTM with the applied inputs
and filters the output bias (measured - predicted) for offset-free MPC."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine_lstm.numpy_model import NumpyLstm


@dataclass
class Estimate:
    cycle: int
    x: np.ndarray            # [h1, h2, c1, c2] after cycle `cycle`
    y_pred: np.ndarray       # one-step predicted torque_nm, p_man_pa, nox_ppm of this cycle
    bias: np.ndarray         # filtered measured - predicted
    refused: bool = False
    initialized: bool = False
    reason: str = ""


class LstmEstimator:
    """x_k, y_hat_k = f(x_{k-1}, u_k) on measurement k.

    It (re)initialises at the LSTM's steady state for the current inputs on the first
    measurement, after a gap in cycle indices and on a reset (a cycle index going back). A
    measurement with a non-finite input is refused (state held); one with a non-finite output
    propagates the state but holds the bias.
    """

    def __init__(self, model: NumpyLstm, bias_filter: float = 0.9):
        if not 0.0 <= bias_filter < 1.0:
            raise ValueError(f"bias_filter must lie in [0, 1), got {bias_filter}")
        self.model, self.alpha = model, bias_filter
        self.x: np.ndarray | None = None
        self.bias = np.zeros(3)
        self.last_cycle: int | None = None
        self.initializations = 0
        self.refusals = 0

    def _inputs(self, u, speed_rpm: float) -> np.ndarray:
        u = list(u)
        if self.model.arch.speed_input:
            u.append(speed_rpm)
        return np.asarray(u, dtype=float)

    def update(self, cycle: int, u_applied, speed_rpm: float, y_measured) -> Estimate:
        u = self._inputs(u_applied, speed_rpm)
        y = np.asarray(y_measured, dtype=float)
        if not np.all(np.isfinite(u)):
            self.refusals += 1
            x = self.x if self.x is not None else self.model.zero_state()
            self.last_cycle = cycle
            return Estimate(cycle, x, np.full(3, math.nan), self.bias.copy(), refused=True,
                            reason=f"non-finite applied input {u.tolist()}: state held")
        reason, initialized = "", False
        if self.x is None or self.last_cycle is None:
            reason, initialized = "initialised at the LSTM steady state", True
        elif cycle < self.last_cycle:
            reason, initialized = f"reset (cycle {self.last_cycle} -> {cycle}): re-initialised", True
        elif cycle > self.last_cycle + 1:
            reason, initialized = (f"gap in cycles ({self.last_cycle} -> {cycle}): "
                                   "re-initialised"), True
        if initialized:
            self.x, y_pred = self.model.steady_state(u)
            self.bias = np.zeros(3)
            self.initializations += 1
        else:
            self.x, y_pred = self.model.step(self.x, u)
        self.last_cycle = cycle
        refused = not np.all(np.isfinite(y))
        if refused:
            self.refusals += 1
            reason = "; ".join(filter(None, [reason, "non-finite measured output: bias held"]))
        else:
            self.bias = self.alpha * self.bias + (1.0 - self.alpha) * (y - y_pred)
        return Estimate(cycle, self.x.copy(), y_pred, self.bias.copy(), refused, initialized,
                        reason)
