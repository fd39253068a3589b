"""CasADi form of the two-level LSTM: `x_next, y = f(x, u)` as a casadi.Function, physical units."""
from __future__ import annotations

import casadi as ca

from .artifact import Artifact


def smooth_relu(beta: float):
    """max(z, 0) (beta = 0) or its softplus approximation log(1 + exp(beta z)) / beta, written
    in the overflow-free form max(z, 0) + log1p(exp(-beta |z|)) / beta: twice differentiable,
    at most ln(2) / beta above max(z, 0) (at z = 0). For gradient-based optimal control: the
    kinks of the ReLU make the OCP non-smooth, where Newton-type solvers stall."""
    if beta <= 0:
        return lambda z: ca.fmax(z, 0)
    return lambda z: ca.fmax(z, 0) + ca.log1p(ca.exp(-beta * ca.fabs(z))) / beta


def _cell(w, v, h, c, H, relu_output, relu=None):
    relu = relu or smooth_relu(0.0)
    sig = lambda z: 1 / (1 + ca.exp(-z))  # noqa: E731
    z = relu(ca.mtimes(ca.DM(w["fc_in_W"]), v) + ca.DM(w["fc_in_b"]))
    g = ca.mtimes(ca.DM(w["lstm_Wih"]), z) + ca.mtimes(ca.DM(w["lstm_Whh"]), h) + ca.DM(w["lstm_b"])
    i, f = sig(g[0:H]), sig(g[H:2 * H])
    gg, o = ca.tanh(g[2 * H:3 * H]), sig(g[3 * H:4 * H])
    c2 = f * c + i * gg
    h2 = o * ca.tanh(c2)
    z2 = relu(ca.mtimes(ca.DM(w["fc_hidden_W"]), h2) + ca.DM(w["fc_hidden_b"]))
    out = ca.mtimes(ca.DM(w["fc_out_W"]), z2) + ca.DM(w["fc_out_b"])
    return h2, c2, (relu(out) if relu_output else out)


def lstm_function(art: Artifact, sym=ca.SX, name: str = "lstm_engine",
                  relu_smoothing: float = 0.0) -> ca.Function:
    """f(x[104], u[3|4]) -> (x_next[104], y[3]); y = [torque_nm, p_man_pa, nox_ppm].

    relu_smoothing = beta > 0 replaces each ReLU by softplus with sharpness beta (on the
    normalised pre-activations); 0 is the trained network exactly."""
    relu = smooth_relu(relu_smoothing)
    arch = art.arch
    H = arch.n_lstm
    x = sym.sym("x", arch.n_x)
    u = sym.sym("u", arch.n_u)
    un = (u - ca.DM(art.u_mean)) / ca.DM(art.u_std)
    h1, h2, c1, c2 = x[0:H], x[H:2 * H], x[2 * H:3 * H], x[3 * H:4 * H]
    h1n, c1n, ya = _cell(art.weights["a"], un, h1, c1, H, arch.relu_output, relu)
    h2n, c2n, yb = _cell(art.weights["b"], ca.vertcat(un, ya), h2, c2, H, arch.relu_output,
                          relu)
    yn = ca.vertcat(ya, yb)
    y = yn * ca.DM(art.y_std) + ca.DM(art.y_mean)
    return ca.Function(name, [x, u], [ca.vertcat(h1n, h2n, c1n, c2n), y], ["x", "u"],
                       ["x_next", "y"])
