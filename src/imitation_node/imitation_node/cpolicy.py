"""The imitation policy's step as one compiled C call (csrc/cpolicy.c), with NumpyPolicy's
interface and arithmetic. Built once per machine with its C compiler for the baseline ISA with the
portable flags and math (engine_common.cbuild: its commands are the same bits on every CPU) and
cached; where it cannot be built, `available()` says why and the core runs the numpy form (whose
last bits depend on the CPU)."""
from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from engine_common import cbuild

from .policy import WEIGHT_NAMES, PolicyArtifact

SOURCE = Path(__file__).parent / "csrc" / "cpolicy.c"

_dp = ctypes.POINTER(ctypes.c_double)


def shared_object() -> Path:
    """Build (where missing) and return the cached library (set-up calls this)."""
    return cbuild.shared_object(SOURCE, "cpolicy", cbuild.portable_flags(),
                                what="the compiled imitation policy")


SIGNATURES = {
    "cpol_new": (ctypes.c_void_p, [ctypes.POINTER(ctypes.c_int), _dp]),
    "cpol_free": (None, [ctypes.c_void_p]),
    "cpol_step": (None, [ctypes.c_void_p, _dp, _dp]),
    "cpol_state": (None, [ctypes.c_void_p, _dp, _dp, ctypes.c_int]),
}


@functools.cache
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(the library, '') or (None, why not): tried once per process."""
    return cbuild.load(shared_object, SIGNATURES)


def library() -> ctypes.CDLL:
    lib, why = _load()
    if lib is None:
        raise RuntimeError(why)
    return lib


def available() -> str | None:
    """None where the compiled policy can run here, else the reason it cannot."""
    try:
        library()
    except RuntimeError as exc:
        return str(exc)
    return None


class CompiledPolicy:
    """NumpyPolicy's step, reset and state, in C. `step` returns a view of an internal buffer,
    as NumpyPolicy's does."""

    def __init__(self, art: PolicyArtifact):
        self.lib = library()
        arch, w = art.arch, art.weights
        self.art, self.H = art, arch.n_lstm
        # the raw arrays: cpol_new folds the normalisation in a fixed order itself
        data = np.concatenate([np.asarray(a, float).ravel() for a in (
            *(w[k] for k in WEIGHT_NAMES), art.x_mean, art.x_std, art.y_mean, art.y_std)])
        F, H, n, m = arch.n_fc, arch.n_lstm, arch.n_in, arch.n_out
        want = F * n + F + 4 * H * F + 4 * H * H + 4 * H + F * H + F + m * F + m + 2 * n + 2 * m
        if data.size != want:        # cpol_new reads exactly this many
            raise ValueError(f"policy arrays of {data.size} values, the compiled policy reads "
                             f"{want}")
        dims = (ctypes.c_int * 5)(arch.n_in, arch.n_fc, arch.n_lstm, arch.n_fc, arch.n_out)
        self._h = self.lib.cpol_new(dims, np.ascontiguousarray(data).ctypes.data_as(_dp))
        if not self._h:
            raise MemoryError("the compiled policy could not allocate its buffers")
        self.x = np.zeros(arch.n_in)
        self.y = np.zeros(arch.n_out)
        self._xp, self._yp = self.x.ctypes.data_as(_dp), self.y.ctypes.data_as(_dp)
        self._step = self.lib.cpol_step

    def __del__(self):
        if getattr(self, "_h", None):
            self.lib.cpol_free(self._h)
            self._h = None

    def reset(self, h=None, c=None) -> None:
        hv = np.zeros(self.H) if h is None else np.ascontiguousarray(h, float)
        cv = np.zeros(self.H) if c is None else np.ascontiguousarray(c, float)
        self.lib.cpol_state(self._h, hv.ctypes.data_as(_dp), cv.ctypes.data_as(_dp), 1)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        h, c = np.zeros(self.H), np.zeros(self.H)
        self.lib.cpol_state(self._h, h.ctypes.data_as(_dp), c.ctypes.data_as(_dp), 0)
        return h, c

    def step(self, x) -> np.ndarray:
        self.x[:] = x
        self._step(self._h, self._xp, self._yp)
        return self.y

    def simulate(self, X: np.ndarray, h0=None, c0=None) -> np.ndarray:
        self.reset(h0, c0)
        return np.array([self.step(x).copy() for x in np.asarray(X, float)])


if __name__ == "__main__":      # `python -m imitation_node.cpolicy`: build it now, say where
    cbuild.main(shared_object)
