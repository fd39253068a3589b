"""The numerics fingerprint of a run: what a bag's numbers could depend on, recorded in every bag
(rosbag2 metadata `custom_data`, keys `numerics.<name>`) so that a replay that differs can name
what differs (docs/design.md, "Numerics"; docs/replay.md).

Since portable numerics (`scheme` 1) a lockstep result depends on none of the machine's parts:
the CPU, glibc and the numpy/OpenBLAS kernels are recorded to show that, and to explain a bag
recorded before (no fingerprint) or with a form that is not portable (the numpy fallbacks)."""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from . import cbuild

# 1: the decision path in compiled code built portably, with the project's math (pmath.h)
SCHEME = "1"
PREFIX = "numerics."
# CPU features that change which kernels numpy, OpenBLAS and glibc pick
SIMD_FLAGS = ("sse4_2", "avx", "fma", "fma4", "avx2", "avx512f", "avx512dq", "avx512bw",
              "avx512vl", "avx512_vnni", "avx512_bf16", "amx_tile")
# environment variables that change those choices (the emulation tests set them)
ENV = ("NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
       "OPENBLAS_NUM_THREADS", "GLIBC_TUNABLES", cbuild.MARCH_ENV)


def _cpuinfo() -> tuple[str, set[str]]:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, val = line.partition(":")
            key = key.strip()
            if key == "model name" and model == (platform.processor() or platform.machine()):
                model = val.strip()
            elif key == "flags" and not flags:
                flags = set(val.split())
    except OSError:
        pass
    return model, flags


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


@functools.cache
def _compiler() -> str:
    cc = cbuild.compiler()
    if cc is None:
        return "none"
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=10)
        return out.stdout.splitlines()[0].strip() if out.stdout else cc
    except (OSError, subprocess.SubprocessError):
        return cc


def pmath_hash() -> str:
    """The project's math, by content (a change of it is a change of every result)."""
    h = hashlib.sha256()
    for f in sorted(cbuild.INCLUDE.glob("pmath*.h")):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def sources_hash() -> str:
    """The compiled parts' sources, by content: every csrc/ folder of the project's packages
    (those that register engine-mpc entry points, found without importing them) and
    engine_common's own. Another hash means other compiled code computed the numbers."""
    tops = {"engine_common"}
    for group in ("engine-mpc.commands", "engine-mpc.bench", "engine-mpc.controllers"):
        tops |= {ep.value.split(".")[0].split(":")[0] for ep in metadata.entry_points(group=group)}
    h = hashlib.sha256()
    for top in sorted(tops):
        try:
            spec = importlib.util.find_spec(top)
        except (ImportError, ValueError):
            continue
        for loc in (spec.submodule_search_locations or []) if spec else []:
            for f in sorted(Path(loc).rglob("csrc/*")):
                if f.suffix in (".c", ".h"):
                    h.update(f"{top}/{f.relative_to(loc)}\n".encode())
                    h.update(f.read_bytes())
    return h.hexdigest()[:12]


def fingerprint() -> dict[str, str]:
    """What this process's numbers could depend on, as strings."""
    model, flags = _cpuinfo()
    try:
        glibc = os.confstr("CS_GNU_LIBC_VERSION") or "unknown"
    except (ValueError, OSError):
        glibc = "unknown"
    fp = {
        "scheme": SCHEME,
        "pmath": pmath_hash(),
        "sources": sources_hash(),
        "isa": cbuild.march() or "default",
        "flags": " ".join(f for f in cbuild.portable_flags() if f not in ("-fPIC", "-shared")),
        "compiler": _compiler(),
        "cpu": model,
        "cpu_simd": " ".join(f for f in SIMD_FLAGS if f in flags) or "none",
        "machine": platform.machine(),
        "glibc": glibc,
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "casadi": _version("casadi"),
        "subnormals": "flushed" if cbuild.subnormals_flushed() else "kept",
    }
    for k in ENV:
        if os.environ.get(k):
            fp[f"env.{k}"] = os.environ[k]
    return fp


def to_custom_data(fp: dict[str, str]) -> dict[str, str]:
    return {PREFIX + k: str(v) for k, v in fp.items()}


def from_custom_data(custom: dict | None) -> dict[str, str]:
    """The fingerprint in a bag's custom_data ({} for a bag recorded without one)."""
    return {k[len(PREFIX):]: str(v) for k, v in (custom or {}).items()
            if isinstance(k, str) and k.startswith(PREFIX)}


# what can change a lockstep result's bits, before and after portable numerics
RELEVANT = ("scheme", "pmath", "sources", "subnormals")
MACHINE = ("cpu", "cpu_simd", "glibc", "numpy", "casadi", "isa")


def differences(recorded: dict[str, str], now: dict[str, str]) -> list[str]:
    """One line per fingerprint entry that differs between a bag and this machine."""
    keys = [k for k in (*RELEVANT, *MACHINE) if k in recorded or k in now]
    keys += sorted(k for k in set(recorded) | set(now) if k.startswith("env.") or k == "flags")
    out = []
    for k in dict.fromkeys(keys):
        a, b = recorded.get(k, "(none)"), now.get(k, "(none)")
        if a != b:
            out.append(f"{k}: recorded {a}, now {b}")
    return out


def explain(recorded: dict[str, str], now: dict[str, str]) -> str:
    """Why a replay's commands may differ from a bag's in the last bits, in one paragraph."""
    if not recorded:
        return ("the bag predates portable numerics (no numerics fingerprint in its metadata): "
                "it was computed with the numpy and libm kernels of the CPU that recorded it, "
                "so a replay on another kind of CPU can differ in the last bits, and the NMPC "
                "amplifies those")
    diff = differences(recorded, now)
    if not diff:
        return "the bag's numerics fingerprint equals this machine's"
    if any(recorded.get(k) != now.get(k) for k in RELEVANT if k in recorded):
        return ("the bag was computed with other numerics or other compiled code than this "
                "replay's (" + "; ".join(diff) + ")")
    return ("the numerics are the same scheme and math; only the machine differs, which portable "
            "numerics does not depend on (" + "; ".join(diff) + ")")
