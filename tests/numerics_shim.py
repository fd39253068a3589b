"""An LD_PRELOAD library that watches for CPU-dependent math: every BLAS/LAPACK function numpy,
SciPy and CasADi can call, and every transcendental function of the C library (glibc picks their
variants by CPU at run time).

Each watched symbol is an x86-64 trampoline: unarmed it forwards to the real function (found in
the library that defines it, so the program runs as usual); armed (numerics_shim_arm(), called
through ctypes once a test has imported what it needs) it ends the process with exit status 97
and one line naming the function and the library that called it. A run that finishes armed has
made no such call: tests/integration/test_numerics_emulation.py and tests/numerics_probe.py.
"""
from __future__ import annotations

import ctypes.util
import platform
import subprocess
import sys
from pathlib import Path

import numpy

# libm's functions whose results are not an IEEE 754 basic operation (sqrt, fabs, floor, fmin,
# ... are, and stay allowed), for double, float and long double
LIBM = [f + s for f in ("exp", "exp2", "exp10", "expm1", "log", "log2", "log10", "log1p", "pow",
                        "sin", "cos", "tan", "sincos", "asin", "acos", "atan", "atan2", "sinh",
                        "cosh", "tanh", "asinh", "acosh", "atanh", "cbrt", "hypot", "erf", "erfc",
                        "lgamma", "tgamma")
        for s in ("", "f", "l")]
EXIT_CALLED = 97


def _site() -> Path:
    return Path(numpy.__file__).resolve().parents[1]


def blas_libraries() -> list[Path]:
    site = _site()
    libs = [*site.glob("numpy.libs/libscipy_openblas*.so"),
            *site.glob("scipy.libs/libscipy_openblas*.so"),
            *site.glob("casadi/libcasadi-tp-openblas.so*"), *site.glob("casadi/libblasfeo.so")]
    return sorted({p.resolve() for p in libs})


def _nm(path: Path, *flags: str) -> set[str]:
    out = subprocess.run(["nm", "-D", *flags, str(path)], capture_output=True, text=True).stdout
    syms = set()
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2:
            name = parts[-1].split("@")[0]
            if flags == ("--defined-only",) and parts[-2] not in ("T", "W", "i"):
                continue
            syms.add(name)
    return syms


def watched_blas() -> list[tuple[str, Path]]:
    """(symbol, its library) for every BLAS/LAPACK function some extension module of numpy,
    SciPy or CasADi imports."""
    site = _site()
    wanted = set()
    for pkg in ("numpy", "scipy", "casadi"):
        for so in (site / pkg).rglob("*.so*"):
            if so.is_file() and "openblas" not in so.name and "blasfeo" not in so.name:
                wanted |= _nm(so, "--undefined-only")
    out, seen = [], set()
    for lib in blas_libraries():
        for s in sorted(_nm(lib, "--defined-only") & wanted):
            if s not in seen and s.isidentifier():
                seen.add(s)
                out.append((s, lib))
    return out


def _source(syms: list[tuple[str, str]]) -> str:
    """C with top-level assembly: one trampoline per (symbol, library path)."""
    n = len(syms)
    names = ",\n".join(f'  "{s}"' for s, _ in syms)
    libs = ",\n".join(f'  "{lib}"' for _, lib in syms)
    tramps = []
    for i, (s, _) in enumerate(syms):
        tramps.append(
            f".globl {s}\n.type {s},@function\n{s}:\n"
            f"  cmpl $0, shim_armed(%rip)\n  jne 1f\n"
            f"  movq shim_real+{8 * i}(%rip), %r11\n  testq %r11, %r11\n  jz 2f\n"
            f"  jmp *%r11\n"
            f"1: movl ${i}, %edi\n  movq (%rsp), %rsi\n  jmp shim_die\n"
            f"2: movl ${i}, %r10d\n  jmp shim_resolve_and_go\n")
    asm = "".join(tramps)
    return f"""#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#define HIDDEN __attribute__((visibility("hidden")))
HIDDEN int shim_armed = 0;
HIDDEN void *shim_real[{n}];
static const char *const shim_name[{n}] = {{
{names}
}};
static const char *const shim_lib[{n}] = {{
{libs}
}};

void numerics_shim_arm(void) {{ shim_armed = 1; }}
void numerics_shim_disarm(void) {{ shim_armed = 0; }}
int numerics_shim_count(void) {{ return {n}; }}

HIDDEN void shim_die(int i, void *ret) {{
  Dl_info info;
  const char *who = dladdr(ret, &info) && info.dli_fname ? info.dli_fname : "?";
  char buf[1024];
  int k = snprintf(buf, sizeof buf, "numerics shim: %s called while armed, from %s\\n",
                   shim_name[i], who);
  if (k > 0) write(2, buf, (size_t)k < sizeof buf ? (size_t)k : sizeof buf - 1);
  _exit({EXIT_CALLED});
}}

HIDDEN void *shim_resolve(long i) {{
  void *h = dlopen(shim_lib[i], RTLD_LAZY | RTLD_NOLOAD);
  if (!h) h = dlopen(shim_lib[i], RTLD_LAZY);
  void *f = h ? dlsym(h, shim_name[i]) : NULL;
  if (!f) {{
    char buf[512];
    int k = snprintf(buf, sizeof buf, "numerics shim: cannot resolve %s in %s\\n",
                     shim_name[i], shim_lib[i]);
    if (k > 0) write(2, buf, (size_t)k < sizeof buf ? (size_t)k : sizeof buf - 1);
    _exit(98);
  }}
  shim_real[i] = f;
  return f;
}}

/* every argument register kept (rdi rsi rdx rcx r8 r9, rax for varargs, xmm0-7) */
__asm__(
".text\\n"
"shim_resolve_and_go:\\n"
"  pushq %rbp\\n  movq %rsp, %rbp\\n"
"  pushq %rdi\\n  pushq %rsi\\n  pushq %rdx\\n  pushq %rcx\\n"
"  pushq %r8\\n  pushq %r9\\n  pushq %rax\\n  pushq %r10\\n"
"  subq $128, %rsp\\n"
"  movdqu %xmm0, 0(%rsp)\\n  movdqu %xmm1, 16(%rsp)\\n  movdqu %xmm2, 32(%rsp)\\n"
"  movdqu %xmm3, 48(%rsp)\\n  movdqu %xmm4, 64(%rsp)\\n  movdqu %xmm5, 80(%rsp)\\n"
"  movdqu %xmm6, 96(%rsp)\\n  movdqu %xmm7, 112(%rsp)\\n"
"  movq %r10, %rdi\\n  call shim_resolve\\n  movq %rax, %r11\\n"
"  movdqu 0(%rsp), %xmm0\\n  movdqu 16(%rsp), %xmm1\\n  movdqu 32(%rsp), %xmm2\\n"
"  movdqu 48(%rsp), %xmm3\\n  movdqu 64(%rsp), %xmm4\\n  movdqu 80(%rsp), %xmm5\\n"
"  movdqu 96(%rsp), %xmm6\\n  movdqu 112(%rsp), %xmm7\\n"
"  addq $128, %rsp\\n"
"  popq %r10\\n  popq %rax\\n  popq %r9\\n  popq %r8\\n"
"  popq %rcx\\n  popq %rdx\\n  popq %rsi\\n  popq %rdi\\n"
"  popq %rbp\\n  jmp *%r11\\n"
{chr(10).join('"' + line + chr(92) + 'n"' for line in asm.splitlines())}
);
"""


def build(folder: Path) -> Path:
    """The shim, built into folder (x86-64 Linux only: RuntimeError elsewhere)."""
    if platform.machine() not in ("x86_64", "AMD64"):
        raise RuntimeError(f"the numerics shim's trampolines are x86-64 code "
                           f"(this machine: {platform.machine()})")
    libm = ctypes.util.find_library("m") or "libm.so.6"
    syms = [(s, lib) for s, lib in watched_blas()] + [(f, libm) for f in LIBM]
    src = folder / "numerics_shim.c"
    src.write_text(_source([(s, str(lib)) for s, lib in syms]))
    so = folder / "numerics_shim.so"
    r = subprocess.run(["gcc", "-O1", "-shared", "-fPIC", "-o", str(so), str(src), "-ldl"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"building the numerics shim failed: {r.stderr[-500:]}")
    return so


if __name__ == "__main__":
    print(build(Path(sys.argv[1] if len(sys.argv) > 1 else ".")))
