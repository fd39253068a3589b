"""torch form of the imitation policy, for training; the layer is engine_lstm's LSTM `Level`
(FC+ReLU -> LSTM -> FC+ReLU -> FC), so both networks share one definition and one export."""
from __future__ import annotations

import torch
from torch import nn

from engine_lstm.torch_model import Level

from .policy import PolicyArchitecture, PolicyArtifact


class TorchPolicy(nn.Module):
    """z-scored features (B, T, 5) -> z-scored commands (B, T, 3)."""

    def __init__(self, arch: PolicyArchitecture):
        super().__init__()
        self.arch = arch
        self.net = Level(arch.n_in, arch.n_out, arch)

    def forward(self, xn, state=None):
        return self.net(xn, state)

    def l2(self) -> torch.Tensor:
        """sum ||W||^2 over the weight matrices (biases excluded, as the paper's J(W, b))."""
        return sum((w ** 2).sum() for w in self.net.weights_only())

    def export(self):
        return self.net.export()

    @classmethod
    def from_artifact(cls, art: PolicyArtifact) -> "TorchPolicy":
        m = cls(art.arch).double()
        m.net.load(art.weights)
        return m

    def run_physical(self, art: PolicyArtifact, X, h0=None, c0=None):
        """Physical features (T, 5) -> physical commands (T, 3), float64, from (h0, c0) or zero."""
        x = torch.as_tensor((X - art.x_mean) / art.x_std, dtype=torch.float64)[None]
        state = None
        if h0 is not None:
            H = art.arch.n_lstm
            t = lambda a: torch.as_tensor(a, dtype=torch.float64).reshape(1, 1, H)  # noqa: E731
            state = (t(h0), t(c0))
        with torch.no_grad():
            y, _ = self(x, state)
        return y[0].numpy() * art.y_std + art.y_mean
