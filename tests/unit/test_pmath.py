"""The project's portable math (engine_common csrc/pmath.h): what every compiled part of the
decision path computes exp, expm1, log, log1p, pow, tanh, the logistic, sin and cos with.

What a user relies on: (1) its constants are their definitions, generated, not typed; (2) each
function is within a few ulp of the exact value (80-digit references), and so of libm's; (3) its
results do not depend on how it is built: -O0 or -O3, the baseline ISA or the host's, give the
same bits, which is what makes a lockstep run machine-independent. A build with contraction on
(the fused multiply-add a CPU has) does change them: why every portable build turns it off.
"""
from __future__ import annotations

import ctypes
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine_common import cbuild, pmath_gen

mpmath = pytest.importorskip("mpmath")

PROBE = Path(__file__).resolve().parents[1] / "csrc" / "pmath_probe.c"
FUNCTIONS = ("exp", "expm1", "log", "log1p", "pow", "tanh", "sin", "cos", "sigmoid")
_dp = ctypes.POINTER(ctypes.c_double)


def build(tmp: Path, *flags: str) -> ctypes.CDLL:
    so = tmp / f"pm_{abs(hash(flags))}.so"
    r = subprocess.run(["gcc", *flags, "-fPIC", "-shared", f"-I{cbuild.INCLUDE}", "-o", str(so),
                        str(PROBE)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return ctypes.CDLL(str(so))


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return build(tmp_path_factory.mktemp("pm"), *cbuild.portable_flags()[:-2])


def run(lib, name: str, x, y=None) -> np.ndarray:
    x = np.ascontiguousarray(x, float)
    y = np.zeros_like(x) if y is None else np.ascontiguousarray(y, float)
    out = np.empty_like(x)
    lib.pm_vec(FUNCTIONS.index(name), x.ctypes.data_as(_dp), y.ctypes.data_as(_dp),
               out.ctypes.data_as(_dp), len(x))
    return out


def test_the_committed_constants_are_the_generators_output():
    assert pmath_gen.HEADER.read_text() == pmath_gen.render(), \
        "csrc/pmath_tables.h is stale: run `python -m engine_common.pmath_gen`"


mpmath.mp.prec = 160
REFERENCE = {"exp": mpmath.exp, "expm1": mpmath.expm1, "log": mpmath.log, "log1p": mpmath.log1p,
             "tanh": mpmath.tanh, "sin": mpmath.sin, "cos": mpmath.cos,
             "sigmoid": lambda x: 1 / (1 + mpmath.exp(-x)), "pow": mpmath.power}


def samples(name: str, rng) -> tuple[np.ndarray, np.ndarray | None]:
    n = 600
    u = rng.uniform
    if name == "exp":
        x = np.r_[u(-745, 709.7, n), u(-1, 1, n), rng.normal(0, 1e-6, n)]
    elif name == "expm1":
        x = np.r_[u(-40, 709, n), u(-1, 1, n), u(-0.01, 0.01, n), rng.normal(0, 1e-9, n),
                  u(699.0, 709.7827, 60)]
    elif name == "log":
        x = np.r_[np.exp(u(-700, 700, n)), u(0.9, 1.1, n), 1 + rng.normal(0, 1e-7, n)]
    elif name == "log1p":
        x = np.r_[u(-0.999, 10, n), rng.normal(0, 1e-3, n), u(0, 1, n)]
    elif name == "pow":
        x = np.r_[u(0.01, 10, n), u(0.5, 2, n), np.exp(u(-20, 20, n))]
        return x, np.r_[u(-3, 3, n), u(-50, 50, n), u(-30, 30, n)]
    elif name in ("sin", "cos"):
        x = np.r_[u(-7, 7, n), u(-1e5, 1e5, n), rng.normal(0, 1e-3, n)]
    else:
        x = np.r_[u(-25, 25, n), u(-1, 1, n), rng.normal(0, 1e-3, n)]
    return x, None


# the measured maxima over 10^5 arguments each (bench/bench_pmath.py, BENCHMARKS.md), with a
# margin: exp 0.75 where its result is subnormal (one more rounding), 0.51 elsewhere; the
# logistic 1 / (1 + e^-z) loses up to 2 ulp near z = 0 to the rounding of 1 + e^-z itself
ULP_BOUND = {"exp": 0.8, "expm1": 0.6, "log": 0.6, "log1p": 0.6, "pow": 0.6, "tanh": 2.5,
             "sin": 2.2, "cos": 2.2, "sigmoid": 2.2}


def ulps(got: float, ref) -> float:
    r = float(ref)
    if r == 0.0 or not np.isfinite(r):
        return 0.0 if got == r else np.inf
    return float(abs(mpmath.mpf(got) - ref) / np.spacing(abs(r)))


@pytest.mark.parametrize("name", FUNCTIONS)
def test_each_function_is_within_its_bound_of_the_exact_value(lib, name):
    rng = np.random.default_rng(FUNCTIONS.index(name))
    x, y = samples(name, rng)
    got = run(lib, name, x, y)
    ref = REFERENCE[name]
    worst = max(ulps(g, ref(a) if y is None else ref(a, b))
                for g, a, b in zip(got, x, x if y is None else y))
    assert worst <= ULP_BOUND[name], f"{name}: {worst:.3f} ulp"


def test_each_function_is_within_a_few_ulp_of_libm(lib):
    rng = np.random.default_rng(7)
    x = rng.uniform(-20, 20, 20000)
    pos = np.abs(x) + 1e-3
    with np.errstate(all="ignore"):
        pairs = {"exp": (np.exp(x), run(lib, "exp", x)), "tanh": (np.tanh(x), run(lib, "tanh", x)),
                 "log": (np.log(pos), run(lib, "log", pos)),
                 "pow": (pos ** 1.37, run(lib, "pow", pos, np.full_like(pos, 1.37)))}
    for name, (a, b) in pairs.items():
        worst = np.max(np.abs(a - b) / np.spacing(np.abs(a)))
        assert worst <= 3.0, f"{name}: {worst} ulp from libm"


def test_special_values_follow_c99_annex_f(lib):
    inf, nan = np.inf, np.nan
    assert run(lib, "exp", [-inf, inf, 0.0, -800.0, 710.0]).tolist() == [0.0, inf, 1.0, 0.0, inf]
    assert np.isnan(run(lib, "exp", [nan]))[0]
    assert run(lib, "log", [0.0, 1.0, inf]).tolist() == [-inf, 0.0, inf]
    assert np.isnan(run(lib, "log", [-1.0, nan])).all()
    assert run(lib, "log1p", [-1.0, 0.0]).tolist() == [-inf, 0.0]
    assert run(lib, "expm1", [-inf, 0.0, -50.0]).tolist() == [-1.0, 0.0, -1.0]
    top = run(lib, "expm1", [709.781, 709.7827128933, 710.0])      # the top of its range
    assert np.isfinite(top[:2]).all() and top[2] == inf
    assert run(lib, "tanh", [inf, -inf, 30.0, 0.0]).tolist() == [1.0, -1.0, 1.0, 0.0]
    pairs = [(0.0, -1.0, inf), (-0.0, -1.0, -inf), (-0.0, 3.0, -0.0), (-2.0, 3.0, -8.0),
             (-1.0, inf, 1.0), (0.5, inf, 0.0), (2.0, -inf, 0.0), (inf, -1.0, 0.0),
             (nan, 0.0, 1.0), (1.0, nan, 1.0), (2.0, 1024.0, inf), (2.0, -1074.0, 5e-324),
             (2.0, 3.0, 8.0), (-3.0, 2.0 ** 52 + 1, -inf)]
    got = run(lib, "pow", [p[0] for p in pairs], [p[1] for p in pairs])
    for (x, y, want), g in zip(pairs, got):
        assert g == want and np.signbit(g) == np.signbit(want), (x, y, g, want)
    assert np.isnan(run(lib, "pow", [-8.0], [1.0 / 3.0]))[0]
    assert np.isnan(run(lib, "sin", [1e7, inf]) ).all()      # outside the documented domain


def inputs() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(11)
    x = np.r_[rng.uniform(-30, 30, 30000), rng.normal(0, 1e-3, 10000)]
    pos = np.abs(x) + 1e-6
    return {"exp": (x, x), "expm1": (x, x), "log": (pos, pos), "log1p": (pos, pos),
            "pow": (pos, rng.uniform(-4, 4, x.size)), "tanh": (x, x), "sin": (x, x),
            "cos": (x, x), "sigmoid": (x, x)}


def digest(lib) -> dict[str, bytes]:
    return {n: run(lib, n, a, b).tobytes() for n, (a, b) in inputs().items()}


def test_results_do_not_depend_on_the_build(tmp_path):
    builds = [("-O0",), ("-O2", "-march=x86-64"), ("-O3", "-march=x86-64-v2"),
              ("-O3", f"-march={cbuild.march()}"), ("-O3", "-march=native")]
    ref = None
    for flags in builds:
        got = digest(build(tmp_path, *flags, "-ffp-contract=off", "-fno-fast-math"))
        if ref is None:
            ref = got
        assert got == ref, f"{flags}: {[n for n in got if got[n] != ref[n]]} moved"


@pytest.mark.skipif("fma" not in cbuild.cpu_flags(), reason="this CPU has no FMA")
def test_contraction_would_change_them(tmp_path):
    """Why portable_flags() says -ffp-contract=off: with fused multiply-adds the same source
    rounds differently on a CPU that has them."""
    off = digest(build(tmp_path, "-O2", "-march=native", "-ffp-contract=off"))
    fused = digest(build(tmp_path, "-O2", "-march=native", "-ffp-contract=fast"))
    assert any(off[n] != fused[n] for n in off)


def test_the_generator_runs_from_the_command_line():
    r = subprocess.run([sys.executable, "-m", "engine_common.pmath_gen", "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
