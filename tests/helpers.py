"""Shared test helpers."""
import numpy as np
import torch

from engine_lstm.artifact import Architecture, Artifact
from engine_lstm.torch_model import TwoLevelLstm


def random_artifact(seed=0, arch=Architecture(), gain=2.0):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = TwoLevelLstm(arch).double()
    with torch.no_grad():   # larger weights than the default init, so every nonlinearity works
        for p in net.parameters():
            p.mul_(gain)
    n_u = arch.n_u
    return Artifact(arch, rng.uniform(20, 60, n_u), rng.uniform(1, 10, n_u),
                    np.array([250.0, 2.0e5, 400.0]), np.array([80.0, 4e4, 200.0]),
                    net.export()), net


def random_inputs(rng, n, n_u=3):
    lo, hi = np.array([10.0, -2.0, 70.0, 1200.0])[:n_u], np.array([80.0, 11.0, 100.0, 1800.0])[:n_u]
    return rng.uniform(lo, hi, (n, n_u))
