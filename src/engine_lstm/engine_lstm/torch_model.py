"""torch form of the two-level LSTM, for training. Same equations as numpy_model and casadi_model."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .artifact import Architecture


class Level(nn.Module):
    """FC(n_fc) + ReLU -> LSTM(H) -> FC(n_fc) + ReLU -> FC(n_out) (linear unless relu_output)."""

    def __init__(self, n_in: int, n_out: int, arch: Architecture):
        super().__init__()
        self.fc_in = nn.Linear(n_in, arch.n_fc)
        self.lstm = nn.LSTM(arch.n_fc, arch.n_lstm, batch_first=True)
        self.fc_hidden = nn.Linear(arch.n_lstm, arch.n_fc)
        self.fc_out = nn.Linear(arch.n_fc, n_out)
        self.relu_output = arch.relu_output

    def forward(self, v, state=None):
        z = torch.relu(self.fc_in(v))
        h, state = self.lstm(z, state)
        out = self.fc_out(torch.relu(self.fc_hidden(h)))
        return (torch.relu(out) if self.relu_output else out), state

    def weights_only(self):
        """The matrices the L2 term acts on (biases excluded, as in the paper's J(W, b))."""
        return [self.fc_in.weight, self.lstm.weight_ih_l0, self.lstm.weight_hh_l0,
                self.fc_hidden.weight, self.fc_out.weight]

    def export(self) -> dict[str, np.ndarray]:
        d = lambda t: t.detach().cpu().double().numpy().copy()  # noqa: E731
        return {"fc_in_W": d(self.fc_in.weight), "fc_in_b": d(self.fc_in.bias),
                "lstm_Wih": d(self.lstm.weight_ih_l0), "lstm_Whh": d(self.lstm.weight_hh_l0),
                "lstm_b": d(self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0),
                "fc_hidden_W": d(self.fc_hidden.weight), "fc_hidden_b": d(self.fc_hidden.bias),
                "fc_out_W": d(self.fc_out.weight), "fc_out_b": d(self.fc_out.bias)}

    def load(self, w: dict[str, np.ndarray]) -> None:
        t = lambda a, like: torch.as_tensor(a, dtype=like.dtype)  # noqa: E731
        with torch.no_grad():
            self.fc_in.weight.copy_(t(w["fc_in_W"], self.fc_in.weight))
            self.fc_in.bias.copy_(t(w["fc_in_b"], self.fc_in.bias))
            self.lstm.weight_ih_l0.copy_(t(w["lstm_Wih"], self.lstm.weight_ih_l0))
            self.lstm.weight_hh_l0.copy_(t(w["lstm_Whh"], self.lstm.weight_hh_l0))
            self.lstm.bias_ih_l0.copy_(t(w["lstm_b"], self.lstm.bias_ih_l0))
            self.lstm.bias_hh_l0.zero_()
            self.fc_hidden.weight.copy_(t(w["fc_hidden_W"], self.fc_hidden.weight))
            self.fc_hidden.bias.copy_(t(w["fc_hidden_b"], self.fc_hidden.bias))
            self.fc_out.weight.copy_(t(w["fc_out_W"], self.fc_out.weight))
            self.fc_out.bias.copy_(t(w["fc_out_b"], self.fc_out.bias))


class TwoLevelLstm(nn.Module):
    """(a) u -> [torque, p_man]; (b) [u, predicted torque, predicted p_man] -> NOx.

    Network (b) is fed network (a)'s predictions, as inside the NMPC; they are detached so that
    the NOx loss does not bend network (a) away from the measured torque and pressure.
    """

    def __init__(self, arch: Architecture):
        super().__init__()
        self.arch = arch
        self.a = Level(arch.n_u, 2, arch)
        self.b = Level(arch.n_u + 2, 1, arch)

    def forward(self, un, state=None):
        sa, sb = (None, None) if state is None else state
        ya, sa = self.a(un, sa)
        yb, sb = self.b(torch.cat([un, ya.detach()], dim=-1), sb)
        return torch.cat([ya, yb], dim=-1), (sa, sb)

    def l2(self) -> torch.Tensor:
        return sum((w ** 2).sum() for lvl in (self.a, self.b) for w in lvl.weights_only())

    def export(self) -> dict[str, dict[str, np.ndarray]]:
        return {"a": self.a.export(), "b": self.b.export()}

    def load(self, weights) -> "TwoLevelLstm":
        self.a.load(weights["a"])
        self.b.load(weights["b"])
        return self


def state_to_x(state) -> np.ndarray:
    """torch ((h1, c1), (h2, c2)) of one sequence -> x = [h1, h2, c1, c2]."""
    (h1, c1), (h2, c2) = state
    f = lambda t: t.detach().double().numpy().reshape(-1)  # noqa: E731
    return np.concatenate([f(h1), f(h2), f(c1), f(c2)])


def x_to_state(x: np.ndarray, H: int, dtype=torch.float64):
    t = lambda a: torch.as_tensor(a, dtype=dtype).reshape(1, 1, H)  # noqa: E731
    return ((t(x[:H]), t(x[2 * H:3 * H])), (t(x[H:2 * H]), t(x[3 * H:])))
