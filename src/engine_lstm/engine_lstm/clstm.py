"""The LSTM engine model's step compiled (csrc/clstm.c over csrc/lstm_model.h), with NumpyLstm's
interface: what the state estimator runs. Its arithmetic has a fixed order and the project's
portable math, so its states are the same bits on every CPU (docs/design.md, "Numerics"); the
numpy form stays as its oracle (equal to ~1e-13, tests/unit/test_lstm_forms.py).

`model_form(art)` is the one place that chooses: the compiled step where it builds, else the numpy
form with the reason (which then depends on the CPU's BLAS and SIMD kernels)."""
from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from engine_common import cbuild

from .artifact import Artifact
from .numpy_model import NumpyLstm

CSRC = Path(__file__).parent / "csrc"
SOURCE = CSRC / "clstm.c"
WEIGHT_ORDER = ("fc_in_W", "fc_in_b", "lstm_Wih", "lstm_Whh", "lstm_b", "fc_hidden_W",
                "fc_hidden_b", "fc_out_W", "fc_out_b")
_dp = ctypes.POINTER(ctypes.c_double)


def pack_model(art: Artifact) -> tuple[np.ndarray, np.ndarray]:
    """(dims, data) of a model in lstm_model.h's layout (the compiled SQP's model part too)."""
    arch = art.arch
    dims = [arch.n_u, int(arch.speed_input), int(arch.relu_output)]
    data = list(art.u_mean) + list(art.u_std) + list(art.y_mean) + list(art.y_std)
    for net in ("a", "b"):
        w = art.weights[net]
        dims += [w["fc_in_W"].shape[1], w["fc_in_W"].shape[0], w["lstm_Whh"].shape[1],
                 w["fc_hidden_W"].shape[0], w["fc_out_W"].shape[0]]
        for k in WEIGHT_ORDER:
            data += list(np.asarray(w[k], float).ravel())
    return np.asarray(dims, np.intc), np.asarray(data, float)


SIGNATURES = {
    "clstm_new": (ctypes.c_void_p, [ctypes.POINTER(ctypes.c_int), _dp, ctypes.c_int]),
    "clstm_free": (None, [ctypes.c_void_p]),
    "clstm_step": (None, [ctypes.c_void_p, _dp, _dp, _dp, _dp]),
    "clstm_fixed_point": (ctypes.c_int, [ctypes.c_void_p, _dp, _dp, ctypes.c_double,
                                         ctypes.c_int, _dp]),
}


def shared_object() -> Path:
    """Build (where missing) and return the cached library (set-up calls this)."""
    return cbuild.shared_object(SOURCE, "clstm", cbuild.portable_flags(), includes=(CSRC,),
                                what="the compiled LSTM step")


@functools.cache
def _load() -> tuple[ctypes.CDLL | None, str]:
    return cbuild.load(shared_object, SIGNATURES)


def available() -> str | None:
    """None where the compiled step runs here, else why not."""
    return _load()[1] or None


class CompiledLstm:
    """NumpyLstm's interface: x_next, y = step(x, u), zero_state, steady_state, simulate."""

    backend = "compiled"

    def __init__(self, art: Artifact):
        lib, why = _load()
        if lib is None:
            raise RuntimeError(why)
        self.lib, self.art, self.arch = lib, art, art.arch
        self.H, self.n_x, self.n_u = art.arch.n_lstm, art.arch.n_x, art.arch.n_u
        dims, data = pack_model(art)
        self._h = lib.clstm_new(dims.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
                                data.ctypes.data_as(_dp), len(data))
        if not self._h:
            raise RuntimeError(f"the compiled LSTM step refused the model's dimensions {dims}")
        self._u = np.zeros(4)
        self._y = np.zeros(3)

    def __del__(self):
        if getattr(self, "_h", None):
            self.lib.clstm_free(self._h)
            self._h = None

    def step(self, x: np.ndarray, u) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.n_x,):
            raise ValueError(f"state of shape {x.shape}, the model needs ({self.n_x},)")
        self._u[:self.n_u] = u
        xn, y = np.empty(self.n_x), np.empty(3)
        self.lib.clstm_step(self._h, x.ctypes.data_as(_dp), self._u.ctypes.data_as(_dp),
                            xn.ctypes.data_as(_dp), y.ctypes.data_as(_dp))
        return xn, y

    def zero_state(self) -> np.ndarray:
        return np.zeros(self.n_x)

    def steady_state(self, u, x0: np.ndarray | None = None, tol: float = 1e-10,
                     max_iter: int = 500) -> tuple[np.ndarray, np.ndarray]:
        """NumpyLstm.steady_state: the fixed-point iteration in C; where it does not converge,
        the same root solve finishes it."""
        x = self.zero_state() if x0 is None else np.array(x0, dtype=float)
        if x.shape != (self.n_x,):
            raise ValueError(f"state of shape {x.shape}, the model needs ({self.n_x},)")
        self._u[:self.n_u] = u
        y = np.empty(3)
        it = self.lib.clstm_fixed_point(self._h, x.ctypes.data_as(_dp),
                                        self._u.ctypes.data_as(_dp), float(tol), int(max_iter),
                                        y.ctypes.data_as(_dp))
        if it > 0:
            return x, y
        return NumpyLstm.finish_steady_state(self, x, u)

    def simulate(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return NumpyLstm.simulate(self, x0, U)


def model_form(art: Artifact, backend: str = "auto"):
    """The form the estimator and the pure-core loops step: 'compiled' (this module), 'numpy',
    or 'auto' (compiled where it builds, else numpy; `note` on the result says why)."""
    if backend not in ("auto", "compiled", "numpy"):
        raise ValueError(f"backend must be auto, compiled or numpy, got {backend!r}")
    if backend != "numpy":
        why = available()
        if why is None:
            return CompiledLstm(art)
        if backend == "compiled":
            raise RuntimeError(f"the compiled LSTM step is not available: {why}")
        m = NumpyLstm(art)
        m.note = f"compiled LSTM step not available ({why}): numpy form (CPU-dependent)"
        return m
    return NumpyLstm(art)


if __name__ == "__main__":      # build it now (set-up does), say where
    cbuild.main(shared_object)
