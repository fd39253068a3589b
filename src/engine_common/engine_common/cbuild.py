"""Build a C source into a cached shared object, once per (source and the headers it can
include, flags, compiler, extra key parts), with the machine's C compiler; used by every compiled
piece of the decision path (the plant, the LSTM step, the compiled SQP, the imitation policy). A
concurrent builder never sees half a file (atomic rename); a failed build raises RuntimeError
with the compiler's last words.

Every such piece is built with `portable_flags()`: no fused multiply-add (-ffp-contract=off), no
fast-math, and its transcendental functions from the project's csrc/pmath.h, never the C
library's (docs/design.md, "Numerics"). Its results are then the same bits on every CPU of the
architecture, whatever instructions the build uses: the ISA only decides the speed. So the build
targets the highest of the architecture's standard levels the CPU executes (x86-64, -v2, -v3:
the NMPC's solve is up to 1.3 times faster with AVX2 than with SSE2), never `native`.
ENGINE_MPC_MARCH=<level or native> overrides it: the emulation tests build for the host that way
to show that the ISA does not change a bit.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# the CasADi code generation's cache, shared by every compiled piece of the project
CACHE = Path(os.environ.get("ENGINE_MPC_CACHE", Path.home() / ".cache" / "engine_mpc" / "casadi"))
# csrc/pmath.h, the portable math every decision-path source includes
INCLUDE = Path(__file__).parent / "csrc"
MARCH_ENV = "ENGINE_MPC_MARCH"
# the baseline ISA of each architecture (what every CPU of it executes)
BASELINE_ISA = {"x86_64": "x86-64", "amd64": "x86-64", "aarch64": "armv8-a", "arm64": "armv8-a"}
# x86-64's micro-architecture levels above the baseline and the CPU flags each needs (psABI)
X86_LEVELS = (("x86-64-v3", {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe",
                             "xsave", "sse4_2", "popcnt", "ssse3", "cx16"}),
              ("x86-64-v2", {"sse4_2", "sse4_1", "popcnt", "ssse3", "cx16", "pni"}))
# flags that would let the compiler change a result's rounding: never in a portable build
UNSAFE_FLAGS = ("-ffast-math", "-Ofast", "-funsafe-math-optimizations", "-fassociative-math",
                "-freciprocal-math", "-ffinite-math-only", "-fno-signed-zeros",
                "-ffp-contract=fast", "-ffp-contract=on", "-mfma", "-march=native",
                "-mtune=native")


def compiler() -> str | None:
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def baseline_isa() -> str:
    """The -march of portable builds on this architecture ('' where none is known)."""
    return BASELINE_ISA.get(platform.machine().lower(), "")


def cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _compiler_takes(level: str) -> bool:
    """Whether the C compiler knows -march=<level> (gcc 11 and clang 12 were the first to know
    x86-64-v2/-v3); the answer is kept in the cache per compiler binary."""
    cc = compiler()
    if cc is None:
        return False
    path = shutil.which(cc) or cc
    try:
        stamp = f"{path}:{os.stat(path).st_mtime_ns}:{level}"
    except OSError:
        stamp = f"{path}:{level}"
    note = CACHE / f"march_{hashlib.sha256(stamp.encode()).hexdigest()[:16]}.txt"
    try:
        return note.read_text().strip() == "yes"
    except OSError:
        pass
    r = subprocess.run([cc, f"-march={level}", "-x", "c", "-c", "-o", os.devnull, "-"],
                       input="int x;\n", capture_output=True, text=True)
    try:
        CACHE.mkdir(parents=True, exist_ok=True)
        note.write_text("yes\n" if r.returncode == 0 else "no\n")
    except OSError:
        pass
    return r.returncode == 0


def march() -> str:
    """The ISA the next portable build targets: ENGINE_MPC_MARCH's value, else the highest
    standard level of the architecture that this CPU executes and the compiler knows (the
    baseline where none is known)."""
    env = os.environ.get(MARCH_ENV, "").strip()
    if env:
        return env
    base = baseline_isa()
    if base == "x86-64":
        flags = cpu_flags()
        for level, need in X86_LEVELS:
            if need <= flags and _compiler_takes(level):
                return level
    return base


def subnormals_flushed() -> bool:
    """True when this process's floating-point unit flushes subnormals to zero (a library
    loaded with -ffast-math's start-up code sets that for the whole process, and every result
    near the bottom of the range would then differ from a run without it)."""
    tiny = float("2.2250738585072014e-308")     # not a constant: the compiler would fold it
    return tiny / 4.0 == 0.0 or float("5e-324") * 2.0 == 0.0


def portable_flags(opt: str = "-O3") -> tuple[str, ...]:
    """The flags of every build that computes a lockstep result. -ffp-contract=off: a * b + c
    rounds twice, as written (a fused multiply-add would round once, and only where the CPU has
    one); no -ffast-math family flag (tests/unit/test_numerics_lint.py checks)."""
    isa = march()
    return (opt, *((f"-march={isa}",) if isa else ()), "-ffp-contract=off", "-fno-fast-math",
            "-fPIC", "-shared")


def cpu() -> str:
    """The CPU's model and feature flags: a -march=native build belongs to both (two hosts
    with one model name may expose different features)."""
    seen: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key = line.split(":", 1)[0].strip()
            if key in ("model name", "flags") and key not in seen:
                seen[key] = line
    except OSError:
        pass
    return "\n".join(seen.values()) or platform.processor() or platform.machine()


def _headers(dirs) -> str:
    """The text of every header a build can include: a changed header rebuilds."""
    parts = []
    for d in dirs:
        for h in sorted(Path(d).glob("*.h")):
            parts.append(f"{h.name}\n{h.read_text()}")
    return "\n".join(parts)


def shared_object(source: Path, name: str, flags: tuple[str, ...], link: list[str] = (),
                  key_parts: tuple[str, ...] = (), progress=None, what: str = "",
                  includes: tuple[Path, ...] = ()) -> Path:
    """CACHE/<name>_<key>.so for `source`, built where missing (and its build time beside it,
    <...>.build_s). `includes`: header folders beside engine_common's csrc/ (always on the
    include path)."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (gcc, cc or clang; or set CC)")
    dirs = (INCLUDE, *map(Path, includes))
    src = Path(source).read_text()
    # a host build belongs to its CPU; a portable one to no CPU in particular
    host = any("native" in f for f in flags)
    key = hashlib.sha256("\n".join([src, _headers(dirs), " ".join(flags), " ".join(link), cc,
                                    *key_parts, cpu() if host else ""])
                         .encode()).hexdigest()[:20]
    so = CACHE / f"{name}_{key}.so"
    if so.exists():
        return so
    if progress:
        progress(f"building {what or name} into {so} (once per machine)")
    CACHE.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        out = Path(tmp) / f"{name}.so"
        r = subprocess.run([cc, *flags, *(f"-I{d}" for d in dirs), "-o", str(out), str(source),
                            *link], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"compiling {Path(source).name} failed: {r.stderr.strip()[-300:]}")
        so.with_suffix(".build_s").write_text(f"{time.perf_counter() - t0:.3f}\n")
        os.replace(out, so)          # atomic: a concurrent builder never sees half a file
    return so


def load(build, signatures: dict) -> tuple[object | None, str]:
    """(the library `build()` makes, with its functions' ctypes types set from `signatures`
    {name: (restype, argtypes)}, '') or (None, why it cannot be loaded here)."""
    try:
        lib = ctypes.CDLL(str(build()))
    except (RuntimeError, OSError) as exc:
        return None, str(exc)
    if subnormals_flushed():
        return None, ("this process flushes subnormals to zero (a library loaded with "
                      "-ffast-math?): its results would not be the portable ones")
    for name, (restype, argtypes) in signatures.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib, ""


def main(build) -> None:
    """`python -m <module>`: build one compiled part now (set-up does, so that no node builds
    it at start-up), print where; exit 1 with the reason where it cannot be built."""
    try:
        print(build())
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
