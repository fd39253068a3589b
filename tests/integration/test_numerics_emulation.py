"""Other machines emulated on this one: a lockstep result must not move by a bit.

Each variant sets, before the process starts, what differs between x86-64 machines: which SIMD
kernels numpy dispatches to, which OpenBLAS kernel and how many of its threads, which variants
of its math functions glibc picks, and the ISA the project's compiled parts are built for. Under
each, tests/numerics_probe.py runs a short closed loop of every controller's pure core on the
compiled plant and digests every command and measurement bit by bit; the digests must equal the
native run's. The numpy oracles of the same loops do move under the variants (measured here
too): that is what shows the variants really emulate other machines. Then the numerics shim
shows that no BLAS/LAPACK or libm transcendental call is reachable from the decision path, and
short replays of the reference bags under every variant at once answer exactly as recorded.

A variant this CPU cannot run (an OpenBLAS kernel for instructions it lacks) is skipped, and the
test says so.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from engine_common import cbuild
from engine_common.procgraph import isolated_env

import numerics_shim
from bags import REF

HERE = Path(__file__).resolve().parents[1]
PROBE = HERE / "numerics_probe.py"
BIN = Path(sys.executable).parent


def _glibc() -> tuple[int, int]:
    try:
        v = os.confstr("CS_GNU_LIBC_VERSION").split()[1]
        return tuple(int(x) for x in v.split(".")[:2])
    except (ValueError, IndexError, OSError):
        return (0, 0)


FLAGS = cbuild.cpu_flags()
# glibc renamed the hwcaps tunable's feature names in 2.33 (AVX2_Usable -> AVX2)
HWCAPS = ("glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F" if _glibc() >= (2, 33)
          else "glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable,-AVX512F_Usable")
# OpenBLAS kernels and the instructions they execute
CORETYPES = {"Haswell": {"avx2", "fma"}, "SkylakeX": {"avx512f"}, "Zen": {"avx2", "fma"},
             "Sandybridge": {"avx"}, "Prescott": set()}


def variants(host_cache: Path) -> dict[str, tuple[dict, str]]:
    """name -> (environment, why skipped or '')."""
    v: dict[str, tuple[dict, str]] = {
        "numpy without AVX-512": ({"NPY_DISABLE_CPU_FEATURES": "X86_V4"},
                                  "" if "avx512f" in FLAGS else "this CPU has no AVX-512"),
        "numpy without AVX2 and AVX-512": ({"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"},
                                           "" if "avx2" in FLAGS else "this CPU has no AVX2"),
        "OpenBLAS 1 thread": ({"OPENBLAS_NUM_THREADS": "1"}, ""),
        "OpenBLAS 2 threads": ({"OPENBLAS_NUM_THREADS": "2"}, ""),
        "glibc without AVX2, FMA, AVX-512": ({"GLIBC_TUNABLES": HWCAPS}, ""),
        "compiled for the host": ({"ENGINE_MPC_MARCH": "native",
                                   "ENGINE_MPC_CACHE": str(host_cache)}, ""),
        # the compiled parts' SSE2 kernels (the model's products at 4 and at 8 padded columns)
        # where the default build takes the AVX ones
        "compiled for the x86-64 baseline": ({"ENGINE_MPC_MARCH": "x86-64",
                                              "ENGINE_MPC_CACHE": str(host_cache / "baseline")},
                                             "" if cbuild.march() != "x86-64"
                                             else "the default build is the baseline"),
    }
    for core, need in CORETYPES.items():
        missing = sorted(need - FLAGS)
        v[f"OpenBLAS {core} kernels"] = ({"OPENBLAS_CORETYPE": core},
                                         f"this CPU lacks {', '.join(missing)}" if missing else "")
    return v


def everything_at_once(vs) -> dict:
    """The most different machine this one can emulate: every runnable variant together (the
    OpenBLAS kernel the oldest one)."""
    env = {}
    for name, (e, skip) in vs.items():
        if not skip and "OPENBLAS_CORETYPE" not in e:
            env.update(e)
    env["OPENBLAS_CORETYPE"] = "Prescott"
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def probe(env: dict, *args: str, preload: Path | None = None) -> subprocess.CompletedProcess:
    full = {**os.environ, **env, "PYTHONPATH": str(HERE)}
    if preload is not None:
        full["LD_PRELOAD"] = str(preload)
    return subprocess.run([sys.executable, str(PROBE), *args], env=full, capture_output=True,
                          text=True, timeout=600)


def digests(env: dict, *args: str) -> dict:
    r = probe(env, *args)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def host_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("host_build")


@pytest.fixture(scope="module")
def native() -> dict:
    return digests({})


def test_a_lockstep_loop_is_bit_identical_on_every_emulated_machine(native, host_cache):
    vs = variants(host_cache)
    skipped, differing = [], {}
    for name, (env, skip) in vs.items():
        if skip:
            skipped.append(f"{name} ({skip})")
            continue
        got = digests(env)
        bad = sorted(k for k in native if got[k] != native[k])
        if bad:
            differing[name] = bad
    got = digests(everything_at_once(vs))
    bad = sorted(k for k in native if got[k] != native[k])
    if bad:
        differing["everything at once"] = bad
    assert not differing, f"results moved: {differing}"
    # the host build was really built (its own cache), and for the host
    assert any(host_cache.glob("esm_*.so")) and any(host_cache.glob("csqp_*.so"))
    if skipped:
        print("skipped variants:", "; ".join(skipped))


def test_the_variants_really_change_cpu_dependent_math(host_cache):
    """The numpy oracles (plant, LSTM step, policy) run through numpy's SIMD kernels, OpenBLAS
    and libm: under the variants their digests move. Without this, the test above would prove
    nothing."""
    vs = variants(host_cache)
    base = digests({}, "--forms", "numpy", "--cycles", "20", "--only", "ecu,nmpc,imitation")
    moved = {}
    for name in ("numpy without AVX-512", "numpy without AVX2 and AVX-512",
                 "OpenBLAS Sandybridge kernels", "OpenBLAS Prescott kernels",
                 "glibc without AVX2, FMA, AVX-512"):
        env, skip = vs[name]
        if skip:
            continue
        got = digests(env, "--forms", "numpy", "--cycles", "20", "--only", "ecu,nmpc,imitation")
        moved[name] = sorted(k for k in base if got[k] != base[k])
    print("numpy oracles moved:", moved)
    assert any(moved.values()), f"no variant changed the numpy oracles: {moved}"


@pytest.fixture(scope="module")
def shim(tmp_path_factory) -> Path:
    try:
        return numerics_shim.build(tmp_path_factory.mktemp("shim"))
    except RuntimeError as exc:
        pytest.skip(str(exc))


def test_no_blas_or_libm_transcendental_is_reachable_from_the_decision_path(shim):
    # numpy's own AVX2/AVX-512 kernels off: its ufuncs then call libm, where the shim sees them
    env = {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"}
    r = probe(env, "--arm", "--cycles", "20", preload=shim)
    assert r.returncode == 0, r.stdout + r.stderr
    # the shim does see such calls: the numpy oracles make them
    r = probe(env, "--arm", "--cycles", "5", "--forms", "numpy", "--only", "nmpc", preload=shim)
    assert r.returncode == numerics_shim.EXIT_CALLED, r.stdout + r.stderr
    assert "called while armed" in r.stderr


@pytest.mark.parametrize("bag,controller", [("paper_1500_nmpc", "nmpc"),
                                            ("paper_1200_nmpc_speed", "nmpc_speed"),
                                            ("paper_1200_lpv", "lpv"),
                                            ("paper_1500_imitation_speed", "imitation_speed"),
                                            ("paper_1200_ecu", "ecu")])
def test_a_reference_bag_replays_exactly_on_the_most_different_machine(bag, controller,
                                                                       host_cache, tmp_path,
                                                                       domain_id):
    env = {**isolated_env(domain_id), **everything_at_once(variants(host_cache))}
    res = subprocess.run([str(BIN / "engine-mpc"), "replay", str(REF / bag), "--controller",
                          controller, "--cycles", "120", "--tol", "0", "--out",
                          str(tmp_path / "out")], env=env, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["ok"] and report["cycles"] == 120 and report["tol"] == 0
