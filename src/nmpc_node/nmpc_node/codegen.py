"""Compile CasADi functions to C where a compiler is present; a plain-VM fallback otherwise.

The shared object is cached by the function's serialized content, so a node start after the
first compile loads it in milliseconds.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from engine_common.cbuild import CACHE, compiler   # noqa: F401  (one definition of each)


def compiled(f: ca.Function, mode: str = "auto", flags: str = "-O1") -> tuple[ca.Function, str]:
    """(function, how): how is 'compiled' or 'vm (reason)'."""
    if mode == "none":
        return f, "vm (compile=none)"
    cc = compiler()
    if cc is None:
        if mode == "jit":
            raise RuntimeError("compile=jit but no C compiler found")
        return f, "vm (no C compiler)"
    key = hashlib.sha256((f.serialize() + flags + ca.__version__).encode()).hexdigest()[:20]
    so = CACHE / f"{f.name()}_{key}.so"
    if not so.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / f"{f.name()}.c"
            cg = ca.CodeGenerator(src.name, {"with_header": False})
            cg.add(f)
            cg.generate(tmp + os.sep)
            out = Path(tmp) / "f.so"
            r = subprocess.run([cc, *flags.split(), "-shared", "-fPIC", "-o", str(out), str(src), "-lm"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                if mode == "jit":
                    raise RuntimeError(f"C compile failed: {r.stderr[-500:]}")
                return f, f"vm (compile failed: {r.stderr.strip()[-200:]})"
            shutil.move(str(out), so)   # atomic within one filesystem; tmp may differ
    return ca.external(f.name(), str(so)), "compiled"
