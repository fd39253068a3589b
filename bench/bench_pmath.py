"""The project's portable math (engine_common csrc/pmath.h): accuracy against 160-bit references
(mpmath) and speed against glibc's libm, side by side in one process.

    python bench/bench_pmath.py [--samples 100000] [--json]

Accuracy: the largest and mean error in ulp of the correctly rounded value, per function, over
random arguments from the ranges the project uses and beyond (the same generator as
tests/unit/test_pmath.py). Speed: ns per call over 10^6 arguments, pmath and libm compiled
alike (the portable flags), best of 5, throughput-bound (independent calls).
"""
from __future__ import annotations

import argparse
import ctypes
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from engine_common import cbuild

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "unit"))

SPEED_C = r"""
#include <math.h>
#include <time.h>
#include "pmath.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
                          return t.tv_sec + 1e-9 * t.tv_nsec; }
#define LOOP(EXPR) { double best = 1e9; for (int rep = 0; rep < 5; rep++) { double s = 0;    \
  double t0 = now(); for (int i = 0; i < n; i++) { const double x = xs[i], y = ys[i];        \
  (void)y; s += (EXPR); } double dt = (now() - t0) / n; sink += s; if (dt < best) best = dt; } \
  out[k++] = best * 1e9; }
double sink;
void speed(const double *xs, const double *ys, const double *ps, int n, double *out) {
  int k = 0;
  LOOP(pm_exp(x)) LOOP(exp(x)) LOOP(pm_expm1(x)) LOOP(expm1(x)) LOOP(pm_log(ps[i]))
  LOOP(log(ps[i])) LOOP(pm_log1p(ps[i])) LOOP(log1p(ps[i])) LOOP(pm_pow(ps[i], y))
  LOOP(pow(ps[i], y)) LOOP(pm_tanh(x)) LOOP(tanh(x)) LOOP(pm_sin(x)) LOOP(sin(x))
}
"""
SPEED_NAMES = ("exp", "expm1", "log", "log1p", "pow", "tanh", "sin")


def speed(tmp: Path) -> dict:
    src = tmp / "speed.c"
    src.write_text(SPEED_C)
    so = tmp / "speed.so"
    subprocess.run(["gcc", *cbuild.portable_flags(), f"-I{cbuild.INCLUDE}", "-o", str(so),
                    str(src), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    rng = np.random.default_rng(0)
    n = 1_000_000
    xs, ys = rng.uniform(-5, 5, n), rng.uniform(-3, 3, n)
    ps = rng.uniform(0.05, 4.0, n)
    out = np.zeros(2 * len(SPEED_NAMES))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.speed(xs.ctypes.data_as(dp), ys.ctypes.data_as(dp), ps.ctypes.data_as(dp), n,
              out.ctypes.data_as(dp))
    return {name: {"pmath_ns": out[2 * i], "libm_ns": out[2 * i + 1],
                   "ratio": out[2 * i] / out[2 * i + 1]} for i, name in enumerate(SPEED_NAMES)}


def accuracy(samples: int, tmp: Path) -> dict:
    import test_pmath as tp
    lib = tp.build(tmp, *cbuild.portable_flags()[:-2])
    out = {}
    for name in tp.FUNCTIONS:
        rng = np.random.default_rng(100 + tp.FUNCTIONS.index(name))
        xs, ys = [], []
        while sum(len(x) for x in xs) < samples:
            x, y = tp.samples(name, rng)
            xs.append(x)
            ys.append(y if y is not None else x)
        x, y = np.concatenate(xs)[:samples], np.concatenate(ys)[:samples]
        got = tp.run(lib, name, x, y if name == "pow" else None)
        ref = tp.REFERENCE[name]
        err = np.array([tp.ulps(g, ref(a, b) if name == "pow" else ref(a))
                        for g, a, b in zip(got, x, y)])
        out[name] = {"max_ulp": float(err.max()), "mean_ulp": float(err.mean()),
                     "samples": int(samples)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        t0 = time.perf_counter()
        res = {"isa": cbuild.march(), "accuracy": accuracy(a.samples, Path(t)),
               "speed": speed(Path(t))}
        res["seconds"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"accuracy ({a.samples} arguments each), ulp of the correctly rounded value:")
    for k, v in res["accuracy"].items():
        print(f"  {k:8s} max {v['max_ulp']:.3f}  mean {v['mean_ulp']:.3f}")
    print(f"speed (ns per call, build {res['isa']}, best of 5 over 10^6 arguments):")
    for k, v in res["speed"].items():
        print(f"  {k:6s} pmath {v['pmath_ns']:.1f}  libm {v['libm_ns']:.1f}  ratio {v['ratio']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
