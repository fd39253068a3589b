"""The rules of portable numerics (docs/design.md, "Numerics"), checked on the sources and on the
built objects of every compiled part that computes a lockstep result: the engine model, the
LSTM step (the state estimator), the NMPC's compiled SQP (with DAQP linked in) and the imitation
policy.

- each is built with cbuild.portable_flags(): no -march=native, no fast-math, no contraction;
- no built object calls a libm function that is not an IEEE 754 basic operation, and none holds
  a fused multiply-add instruction (so no CPU's FMA can change a rounding);
- no Python module of the decision path builds C with other flags.

That no BLAS/LAPACK or libm transcendental call is reachable from the decision path at run time
is measured by tests/integration/test_numerics_emulation.py (the numerics shim). acados, a
benchmark row outside the claim, is built for the host (docs/nmpc.md, "acados").
"""
from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

from engine_common import cbuild

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "src"
# the compiled parts of the decision path: (module with shared_object(), its C source)
PARTS = {
    "engine_sim_node.esm.compiled": SRC / "engine_sim_node/engine_sim_node/csrc/esm.c",
    "engine_lstm.clstm": SRC / "engine_lstm/engine_lstm/csrc/clstm.c",
    "nmpc_node.csqp": SRC / "nmpc_node/nmpc_node/csrc/csqp.c",
    "imitation_node.cpolicy": SRC / "imitation_node/imitation_node/csrc/cpolicy.c",
}
# what a decision-path object may import: memory, the clock (the SQP's real-time budget) and
# libm's exact functions
ALLOWED_IMPORTS = {"malloc", "calloc", "free", "realloc", "memcpy", "memmove", "memset",
                   "clock_gettime", "sqrt", "fabs", "floor", "ceil", "fmin", "fmax",
                   "__cxa_finalize", "__gmon_start__", "_ITM_deregisterTMCloneTable",
                   "_ITM_registerTMCloneTable", "__stack_chk_fail"}
# the benchmark-only builds, outside the claim
BENCHMARK_ONLY = {SRC / "nmpc_node/nmpc_node/acados_solver.py",
                  SRC / "nmpc_node/nmpc_node/codegen.py"}


def test_portable_flags_have_no_flag_that_changes_a_rounding():
    flags = cbuild.portable_flags()
    assert "-ffp-contract=off" in flags and "-fno-fast-math" in flags
    assert not set(flags) & set(cbuild.UNSAFE_FLAGS), flags
    assert not any("native" in f for f in flags), flags


def _calls(tree, name):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if (isinstance(f, ast.Attribute) and f.attr == name) or \
                    (isinstance(f, ast.Name) and f.id == name):
                yield node


def test_every_c_build_in_the_decision_path_uses_the_portable_flags():
    seen = set()
    for py in SRC.rglob("*.py"):
        if py in BENCHMARK_ONLY or "engine_common/cbuild.py" in str(py):
            continue
        tree = ast.parse(py.read_text())
        for call in _calls(tree, "shared_object"):
            if not (len(call.args) >= 3 or any(k.arg == "flags" for k in call.keywords)):
                continue    # a module's own shared_object() wrapper, not cbuild's
            flags = call.args[2] if len(call.args) >= 3 else \
                next(k.value for k in call.keywords if k.arg == "flags")
            text = ast.unparse(flags)
            assert text == "cbuild.portable_flags()", f"{py}:{call.lineno}: flags {text}"
            seen.add(py)
        # no other way to the compiler from here
        src = py.read_text()
        assert "march=native" not in src and "ffast-math" not in src, py
    assert {SRC / "engine_sim_node/engine_sim_node/esm/compiled.py",
            SRC / "engine_lstm/engine_lstm/clstm.py", SRC / "nmpc_node/nmpc_node/csqp.py",
            SRC / "imitation_node/imitation_node/cpolicy.py"} <= seen


def test_every_decision_source_takes_its_math_from_pmath():
    import re
    libm = re.compile(r"(?<![\w.])(exp|expm1|log|log1p|pow|tanh|sinh|cosh|sin|cos|tan|atan2?|"
                      r"exp2|log2|log10|cbrt|hypot|erfc?)\s*\(")
    for src in PARTS.values():
        text = src.read_text()
        # the model's step is lstm_model.h's, which includes pmath.h
        assert '"pmath.h"' in text or '"lstm_model.h"' in text, src
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        assert not libm.findall(code), f"{src}: libm call {libm.findall(code)}"


def _nm_undefined(so: Path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                         text=True, check=True).stdout
    return {line.split()[-1].split("@")[0] for line in out.splitlines() if line.strip()}


@pytest.mark.parametrize("module", sorted(PARTS))
def test_a_built_part_calls_no_libm_function_and_holds_no_fma(module):
    import importlib
    so = importlib.import_module(module).shared_object()
    extra = _nm_undefined(so) - ALLOWED_IMPORTS
    assert not extra, f"{so.name} imports {sorted(extra)}"
    dis = subprocess.run(["objdump", "-d", str(so)], capture_output=True, text=True,
                         check=True).stdout
    fused = [ln for ln in dis.splitlines() if "vfmadd" in ln or "vfmsub" in ln or "vfnm" in ln]
    assert not fused, f"{so.name}: fused multiply-adds: {fused[:3]}"
