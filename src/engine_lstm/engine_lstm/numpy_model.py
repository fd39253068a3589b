"""numpy form of the two-level LSTM: one engine cycle at a time, in physical units."""
from __future__ import annotations

import numpy as np

from .artifact import Artifact


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


class NumpyLstm:
    """x_next, y = step(x, u): x = [h1, h2, c1, c2]; u, y physical (y: torque, p_man, nox).

    The oracle of the compiled step (engine_lstm.clstm, what the estimator runs): its matrix
    products go through the CPU's BLAS and its exp/tanh through numpy's SIMD kernels, so its
    last bits depend on the machine."""

    backend = "numpy"

    def __init__(self, art: Artifact):
        self.art = art
        self.arch = art.arch
        H = self.arch.n_lstm
        self.H = H
        self.n_x, self.n_u = self.arch.n_x, self.arch.n_u
        self.u_mean, self.u_scale = art.u_mean, 1.0 / art.u_std
        self.y_mean, self.y_std = art.y_mean, art.y_std
        self.w = {net: {k: np.ascontiguousarray(v) for k, v in ws.items()}
                  for net, ws in art.weights.items()}

    def _cell(self, w, v, h, c):
        z = np.maximum(w["fc_in_W"] @ v + w["fc_in_b"], 0.0)
        g = w["lstm_Wih"] @ z + w["lstm_Whh"] @ h + w["lstm_b"]
        H = self.H
        i, f = _sigmoid(g[:H]), _sigmoid(g[H:2 * H])
        gg, o = np.tanh(g[2 * H:3 * H]), _sigmoid(g[3 * H:])
        c2 = f * c + i * gg
        h2 = o * np.tanh(c2)
        z2 = np.maximum(w["fc_hidden_W"] @ h2 + w["fc_hidden_b"], 0.0)
        out = w["fc_out_W"] @ z2 + w["fc_out_b"]
        if self.arch.relu_output:
            out = np.maximum(out, 0.0)
        return h2, c2, out

    def step(self, x: np.ndarray, u) -> tuple[np.ndarray, np.ndarray]:
        H = self.H
        un = (np.asarray(u, dtype=float) - self.u_mean) * self.u_scale
        h1, h2, c1, c2 = x[:H], x[H:2 * H], x[2 * H:3 * H], x[3 * H:]
        h1n, c1n, ya = self._cell(self.w["a"], un, h1, c1)
        h2n, c2n, yb = self._cell(self.w["b"], np.concatenate([un, ya]), h2, c2)
        yn = np.concatenate([ya, yb])
        return np.concatenate([h1n, h2n, c1n, c2n]), yn * self.y_std + self.y_mean

    def zero_state(self) -> np.ndarray:
        return np.zeros(self.n_x)

    def steady_state(self, u, x0: np.ndarray | None = None, tol: float = 1e-10,
                     max_iter: int = 500) -> tuple[np.ndarray, np.ndarray]:
        """The LSTM's fixed point under a constant input (the estimator's start).

        Fixed-point iteration first (the trained network contracts); slow modes (forget gates
        near 1) are finished with a root solve of x = f(x, u).
        """
        x = self.zero_state() if x0 is None else np.array(x0, dtype=float)
        for _ in range(max_iter):
            xn, _ = self.step(x, u)
            done = np.max(np.abs(xn - x)) < tol
            x = xn
            if done:
                return x, self.step(x, u)[1]
        return self.finish_steady_state(x, u)

    def finish_steady_state(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """A root solve of x = f(x, u) from the last iterate (any form with `step`)."""
        from scipy.optimize import root     # rarely reached: the trained network contracts
        sol = root(lambda z: self.step(z, u)[0] - z, x, method="hybr", tol=1e-14)
        if sol.success and np.max(np.abs(self.step(sol.x, u)[0] - sol.x)) < 1e-9:
            x = sol.x
        return x, self.step(x, u)[1]

    def simulate(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop run over inputs U (N x n_u): states after each step (N x n_x), outputs (N x 3)."""
        X = np.empty((len(U), self.n_x))
        Y = np.empty((len(U), 3))
        x = np.asarray(x0, dtype=float)
        for k, u in enumerate(U):
            x, Y[k] = self.step(x, u)
            X[k] = x
        return X, Y
