"""The ESM's cycle compiled (csrc/esm.c): what the plant node, data generation and the pure-core
loops run. It follows the numpy form (model._Physics, the definition and the oracle) formula by
formula; its math is the project's portable pmath.h and its build the portable flags, so a run is
the same bits on every CPU (docs/design.md, "Numerics").

`CompiledPhysics` has _Physics' `cycle` and `steady`; BatchEngineModel picks it (backend 'auto'
or 'compiled') or the numpy form ('numpy', and the crank-angle traces, which only it records)."""
from __future__ import annotations

import ctypes
import functools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import fields
from pathlib import Path

import numpy as np

from engine_common import cbuild
from engine_common.limits import PILOT_ADVANCE_CAD, PILOT_FQ_MG

from .params import EngineParams

SOURCE = Path(__file__).resolve().parents[1] / "csrc" / "esm.c"
N_STATE = 6
_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)


#: threads a batch runs on (default: the CPUs this process may use); 1 runs it on the caller's
THREADS_ENV = "ENGINE_MPC_ESM_THREADS"
#: engines per thread below which a batch stays on fewer threads: handing a chunk to a thread
#: costs tens of microseconds, an engine's cycle about 50
MIN_PER_THREAD = 4


def default_threads(env=None) -> int:
    text = (os.environ if env is None else env).get(THREADS_ENV, "").strip()
    if not text:
        return max(1, len(os.sched_getaffinity(0)))
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"{THREADS_ENV} must be a whole number >= 1, got {text!r}")
    return n


@functools.cache
def _pool(workers: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="esm")


def chunks(n: int, threads: int) -> list[tuple[int, int]]:
    """Row ranges [lo, hi) that split n engines over at most `threads` threads."""
    k = max(1, min(threads, n // MIN_PER_THREAD))
    return [(i * n // k, (i + 1) * n // k) for i in range(k)]


_c = ctypes
SIGNATURES = {
    "esm_new": (_c.c_void_p, [_dp, _c.c_int, _c.c_double, _c.c_double]),
    "esm_free": (None, [_c.c_void_p]),
    "esm_param_names": (_c.c_char_p, []),
    "esm_n_outputs": (_c.c_int, []),
    "esm_grid_size": (_c.c_int, [_c.c_void_p]),
    "esm_cycle": (None, [_c.c_void_p, _c.c_int, _dp, _dp, _dp, _dp, _dp, _c.c_double,
                         _c.c_double, _dp, _dp]),
    "esm_steady": (None, [_c.c_void_p, _c.c_int, _dp, _dp, _dp, _dp, _dp, _dp, _ip]),
}


@functools.cache
def _load() -> tuple[ctypes.CDLL | None, str]:
    lib, why = cbuild.load(shared_object, SIGNATURES)
    if lib is None:
        return None, why
    names = tuple(lib.esm_param_names().decode().split())
    want = tuple(f.name for f in fields(EngineParams))
    if names != want:
        return None, (f"csrc/esm.c's parameters {names} are not EngineParams' fields {want}: "
                      "rebuild from a consistent checkout")
    return lib, ""


def shared_object() -> Path:
    """Build (where missing) and return the cached library (set-up calls this)."""
    return cbuild.shared_object(SOURCE, "esm", cbuild.portable_flags(), ["-lm"],
                                what="the compiled engine model")


def available() -> str | None:
    """None where the compiled ESM runs here, else why not."""
    return _load()[1] or None


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(_dp)


class CompiledPhysics:
    """_Physics' cycle and steady for a parameter set, in C."""

    def __init__(self, p: EngineParams, output_names: tuple[str, ...],
                 threads: int | None = None):
        """threads: how many threads a batch is split over (default: `default_threads()`).
        The engines are independent and each thread has a model handle of its own (its
        scratch arrays), so the result is the same bits whatever the split."""
        lib, why = _load()
        if lib is None:
            raise RuntimeError(why)
        if lib.esm_n_outputs() != len(output_names):
            raise RuntimeError(f"csrc/esm.c writes {lib.esm_n_outputs()} outputs, the model has "
                               f"{len(output_names)}")
        self.lib, self.p, self.names = lib, p, output_names
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._vals = np.array([float(getattr(p, f.name)) for f in fields(EngineParams)])
        self._h = self._new_handle()
        self._more: list[int] = []     # the other threads' handles, made when first needed
        # one engine's buffers and their pointers, made once: step1's call costs microseconds
        self._u = np.zeros(4)
        self._ns = np.zeros((1, N_STATE))
        self._o = np.zeros((1, len(output_names)))
        base = self._u.ctypes.data
        self._up = [ctypes.cast(base + 8 * i, _dp) for i in range(4)]
        self._nsp, self._op = _ptr(self._ns), _ptr(self._o)

    def _new_handle(self) -> int:
        h = self.lib.esm_new(_ptr(self._vals), len(self._vals), PILOT_FQ_MG, PILOT_ADVANCE_CAD)
        if not h:
            raise RuntimeError("the compiled engine model refused the parameters (grid size)")
        return h

    def __del__(self):
        for h in [getattr(self, "_h", None)] + getattr(self, "_more", []):
            if h:
                self.lib.esm_free(h)
        self._h, self._more = None, []

    def _split(self, n: int, call) -> None:
        """call(handle, lo, hi) for each chunk of the n engines: the first on this thread, the
        others on the pool (ctypes lets go of the GIL in the C call)."""
        parts = chunks(n, self.threads)
        while len(self._more) < len(parts) - 1:
            self._more.append(self._new_handle())
        futures = [_pool(self.threads - 1).submit(call, h, lo, hi)
                   for h, (lo, hi) in zip(self._more, parts[1:])]
        call(self._h, *parts[0])
        for f in futures:
            f.result()

    @staticmethod
    def _col(a, n) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), (n,)))

    def _outs(self, o: np.ndarray) -> dict:
        return {k: o[:, i] for i, k in enumerate(self.names)}

    def cycle(self, state, fq, soi, vgt, speed, j_turbo, v_im, trace=False):
        """(new_state, outputs dict, {}) for n engines: _Physics.cycle without the closed-cycle
        details (trace=True is the numpy form's)."""
        if trace:
            raise ValueError("the compiled ESM records no traces: use backend='numpy'")
        state = np.ascontiguousarray(state, float)
        if state.ndim != 2 or state.shape[1] != N_STATE:
            raise ValueError(f"states of shape {state.shape}, the model needs (n, {N_STATE})")
        n = state.shape[0]
        cols = [self._col(a, n) for a in (fq, soi, vgt, speed)]
        ns = np.empty((n, N_STATE))
        o = np.empty((n, len(self.names)))
        j, v = float(j_turbo), float(v_im)

        def call(h, lo, hi):
            self.lib.esm_cycle(h, hi - lo, _ptr(state[lo:hi]), *(_ptr(c[lo:hi]) for c in cols),
                               j, v, _ptr(ns[lo:hi]), _ptr(o[lo:hi]))
        self._split(n, call)
        return ns, self._outs(o), {}

    def step1(self, state: np.ndarray, fq: float, soi: float, vgt: float, speed: float,
              j_turbo: float, v_im: float) -> list[float]:
        """One engine's cycle: state (1 x 6, C-contiguous) advanced in place; the outputs as
        floats in OUTPUT_NAMES' order (what cycle() gives for n = 1, without the arrays)."""
        if state.shape != (1, N_STATE) or state.dtype != np.float64 or \
                not state.flags.c_contiguous:
            raise ValueError(f"one engine's state must be a C-contiguous float64 (1, {N_STATE}) "
                             f"array, got {state.shape} {state.dtype}")
        self._u[:] = (fq, soi, vgt, speed)
        self.lib.esm_cycle(self._h, 1, state.ctypes.data_as(_dp), *self._up, j_turbo, v_im,
                           self._nsp, self._op)
        state[:] = self._ns
        return self._o[0].tolist()

    def steady(self, fq, soi, vgt, speed):
        n = np.asarray(fq).shape[0]
        cols = [self._col(a, n) for a in (fq, soi, vgt, speed)]
        s = np.empty((n, N_STATE))
        o = np.empty((n, len(self.names)))
        done = np.zeros(n, np.intc)

        def call(h, lo, hi):
            self.lib.esm_steady(h, hi - lo, *(_ptr(c[lo:hi]) for c in cols), _ptr(s[lo:hi]),
                                _ptr(o[lo:hi]), done[lo:hi].ctypes.data_as(_ip))
        self._split(n, call)
        return s, self._outs(o), done.astype(bool)
