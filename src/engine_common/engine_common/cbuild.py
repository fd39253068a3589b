"""Build a C source into a cached shared object, once per (source, flags, compiler, CPU, extra
key parts), with the machine's C compiler; used by the compiled NMPC solver and the compiled
imitation policy. A concurrent builder never sees half a file (atomic rename); a failed build
raises RuntimeError with the compiler's last words."""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

# the CasADi code generation's cache, shared by every compiled piece of the project
CACHE = Path(os.environ.get("ENGINE_MPC_CACHE", Path.home() / ".cache" / "engine_mpc" / "casadi"))


def compiler() -> str | None:
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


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


def shared_object(source: Path, name: str, flags: tuple[str, ...], link: list[str] = (),
                  key_parts: tuple[str, ...] = (), progress=None, what: str = "") -> Path:
    """CACHE/<name>_<key>.so for `source`, built where missing (and its build time beside it,
    <...>.build_s)."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (gcc, cc or clang; or set CC)")
    src = Path(source).read_text()
    key = hashlib.sha256("\n".join([src, " ".join(flags), " ".join(link), cc, *key_parts, cpu()])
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
        r = subprocess.run([cc, *flags, "-o", str(out), str(source), *link],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"compiling {Path(source).name} failed: {r.stderr.strip()[-300:]}")
        so.with_suffix(".build_s").write_text(f"{time.perf_counter() - t0:.3f}\n")
        os.replace(out, so)          # atomic: a concurrent builder never sees half a file
    return so
