"""The imitation policy's step as one compiled C call (csrc/cpolicy.c), with NumpyPolicy's
interface and arithmetic. Built once per machine with its C compiler and cached
(engine_common.cbuild); where it cannot be built, `available()` says why and the core runs the
numpy form."""
from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from engine_common import cbuild

from .policy import NumpyPolicy, PolicyArtifact

SOURCE = Path(__file__).parent / "csrc" / "cpolicy.c"
# -ffp-contract=off: no fused multiply-add, the numpy form's rounding step by step
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fPIC", "-shared")

_dp = ctypes.POINTER(ctypes.c_double)


@functools.cache
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(the library, '') or (None, why not): tried once per process."""
    try:
        lib = ctypes.CDLL(str(cbuild.shared_object(SOURCE, "cpolicy", FLAGS, ["-lm"],
                                                   what="the compiled imitation policy")))
    except (RuntimeError, OSError) as exc:
        return None, str(exc)
    lib.cpol_new.restype = ctypes.c_void_p
    lib.cpol_new.argtypes = [ctypes.POINTER(ctypes.c_int), _dp]
    lib.cpol_free.argtypes = [ctypes.c_void_p]
    lib.cpol_step.argtypes = [ctypes.c_void_p, _dp, _dp]
    lib.cpol_state.argtypes = [ctypes.c_void_p, _dp, _dp, ctypes.c_int]
    return lib, ""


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
        ref = NumpyPolicy(art)      # the folded weights, built once by the numpy form
        self.art, self.H = art, ref.H
        data = np.concatenate([a.ravel() for a in (ref.W1, ref.b1, ref.Wg, ref.bg, ref.W2,
                                                   ref.b2, ref.W3, ref.b3)])
        dims = (ctypes.c_int * 5)(ref.W1.shape[1], ref.F, ref.H, ref.W2.shape[0],
                                  ref.W3.shape[0])
        self._h = self.lib.cpol_new(dims, np.ascontiguousarray(data).ctypes.data_as(_dp))
        if not self._h:
            raise MemoryError("the compiled policy could not allocate its buffers")
        self.x = np.zeros(ref.x.size)
        self.y = np.zeros(ref.y.size)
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
