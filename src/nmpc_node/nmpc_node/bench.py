"""`engine-mpc bench nmpc`: solver comparison on one closed-loop run of the pure cores.

The loop is driven by the default solver; at every cycle each solver solves the identical problem (same
state, previous command, reference and bias) from its own warm start, and IPOPT gives the
converged reference cost: gap = (J - J_ipopt) / |J_ipopt|.
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import sys
import time

import numpy as np

from engine_common.metrics import closed_loop_summary
from engine_lstm.artifact import DEFAULT_ARTIFACT, load_artifact
from engine_sim_node.reference import load

from .acados_solver import AcadosSolver
from .closed_loop import NmpcLoop
from .config import NmpcConfig
from .core import NmpcCore
from .csqp import build_seconds

SOLVERS = {
    "sqp_compiled": dict(solver="sqp_compiled", hessian="gauss-newton"),
    "sqp": dict(solver="sqp", qp_solver="daqp", hessian="gauss-newton"),
    "sqp_exact_hessian": dict(solver="sqp", qp_solver="daqp", hessian="exact"),
    "sqp_qrqp": dict(solver="sqp", qp_solver="qrqp", hessian="gauss-newton"),
    "sqp_osqp": dict(solver="sqp", qp_solver="osqp", hessian="gauss-newton"),
    "rti": dict(solver="rti", qp_solver="daqp", hessian="gauss-newton"),
    "ipopt": dict(solver="ipopt"),
    # acados (docs/nmpc.md, "acados"): multiple shooting SQP and RTI, and the parameter-state
    # single-shooting form; MX code generation (SX: the same with _sx)
    "acados_sqp": dict(acados="sqp", sym="mx"),
    "acados_rti": dict(acados="rti", sym="mx"),
    "acados_param": dict(acados="param", sym="mx"),
    "acados_sqp_sx": dict(acados="sqp", sym="sx"),
    "acados_param_sx": dict(acados="param", sym="sx"),
}
DEFAULT_ROWS = ("sqp_compiled", "sqp", "sqp_exact_hessian", "sqp_qrqp", "sqp_osqp", "rti", "ipopt",
                "acados_sqp", "acados_rti", "acados_param")


def default_solver() -> str:
    return NmpcConfig().solver


def make_core(name: str, art, base, progress=None):
    """(core, build seconds, None) or (None, 0, why not) for one row of the table."""
    spec = SOLVERS[name]
    t0 = time.perf_counter()
    if "acados" in spec:
        try:
            solver = AcadosSolver(art, base, spec["acados"], spec["sym"], progress=progress)
        except (RuntimeError, ValueError) as exc:
            return None, 0.0, str(exc)
        return NmpcCore(art, base, solver=solver), solver.build_s, None
    core = NmpcCore(art, base.replace(**spec), progress=progress)
    if core.solver_note:
        return None, 0.0, core.solver_note
    if core.solver_used == "sqp_compiled":
        return core, build_seconds(), None
    return core, time.perf_counter() - t0, None


def run(profile: str, cycles: int, warmup: int, solvers: list[str], artifact: str,
        progress: bool = True) -> dict:
    say = (lambda m: print(f"bench nmpc: {m}", file=sys.stderr)) if progress else None
    art = load_artifact(artifact)
    base = NmpcConfig()
    prof = load(profile, cycles=cycles)
    driver = default_solver()
    # the loop is driven by the default solver; every other row solves the identical problems
    loop = NmpcLoop(art, base.replace(**SOLVERS[driver]), prof)
    if loop.core.solver_note:
        print(f"bench nmpc: WARN {loop.core.solver_note}", file=sys.stderr)
    others, refused = {}, {}
    builds = {driver: build_seconds() if loop.core.solver_used == "sqp_compiled" else 0.0}
    for name in solvers:
        if name == driver:
            continue
        core, build_s, why = make_core(name, art, base, say)
        if core is None:
            refused[name] = why
            print(f"bench nmpc: {name} left out: {why}", file=sys.stderr)
        else:
            others[name], builds[name] = core, build_s
    ipopt = others.get("ipopt") or make_core("ipopt", art, base)[0]
    rows = [driver] + [n for n in solvers if n in others]
    rec = {name: dict(ms=[], cpu=[], iters=[], J=[], iface=[], why={}) for name in rows}
    j_ipopt = []
    t0 = time.monotonic()

    def on_cycle(k1, prob_in, res):
        x, u_prev, t_ref, bias, speed = prob_in
        results = {driver: res}
        for name, core in others.items():
            results[name] = core.solve(x, u_prev, t_ref, bias, speed)
        r_ref = results.get("ipopt") or ipopt.solve(x, u_prev, t_ref, bias, speed)
        # the reference is the better of IPOPT from its own warm start and from the default's
        # answer (the problem is non-convex; a gap must not come from IPOPT stopping in a worse
        # point)
        r_alt = ipopt.solve(x, u_prev, t_ref, bias, speed, w0=res.w) if res.ok else r_ref
        costs = [r.cost for r in (r_ref, r_alt) if r.ok]
        j_ipopt.append(min(costs) if costs else np.nan)
        for name in rows:
            r = results[name]
            rec[name]["ms"].append(r.solve_time_ms)
            rec[name]["cpu"].append(r.cpu_ms)
            rec[name]["iters"].append(r.iterations)
            rec[name]["J"].append(r.cost if r.ok else np.nan)
            if not r.ok:     # counted by kind: the numbers in a reason vary cycle to cycle
                why = re.sub(r"\d[\d.e+-]*", "N", r.reason)
                rec[name]["why"][why] = rec[name]["why"].get(why, 0) + 1
            if name in others and hasattr(others[name].solver, "interface_ms"):
                rec[name]["iface"].append(others[name].solver.interface_ms)
        if progress and k1 % 50 == 0:
            print(f"bench nmpc: cycle {k1}/{prof.cycles} ({time.monotonic() - t0:.0f} s)",
                  file=sys.stderr)

    log = loop.run(on_cycle=on_cycle)
    s = closed_loop_summary(log.torque, log.torque_ref, log.nox, np.asarray(log.u)[:, 0],
                            log.solve_ms)
    J0 = np.asarray(j_ipopt)
    out = {"profile": profile, "cycles": prof.cycles, "warmup": warmup,
           "model": art.identity, "default": driver, "driver": loop.core.solver_used,
           "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
           "closed_loop": {k: s[k] for k in ("load_error_pct", "avg_nox_ppm", "avg_fq_mg")},
           "solvers": {}, "left_out": refused}
    for name in rows:
        ms = np.asarray(rec[name]["ms"][warmup:])
        cpu = np.asarray(rec[name]["cpu"][warmup:])
        gap = (np.asarray(rec[name]["J"]) - J0) / np.abs(J0)
        gap = gap[warmup:]
        out["solvers"][name] = {
            "mean_ms": float(ms.mean()), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "max_cpu_ms": float(cpu.max()),
            "mean_iterations": float(np.mean(rec[name]["iters"][warmup:])),
            "cost_gap_p95_pct": float(100 * np.nanpercentile(gap, 95)),
            "failed_cycles": int(np.isnan(gap).sum()), "build_s": float(builds[name])}
        if rec[name]["why"]:
            out["solvers"][name]["failures"] = rec[name]["why"]
        if rec[name]["iface"]:       # acados: its Python interface around the timed solve call
            out["solvers"][name]["interface_mean_ms"] = float(np.mean(rec[name]["iface"][warmup:]))
    return out


def table(res: dict) -> str:
    lines = ["| solver | mean [ms] | p99 [ms] | max [ms] | max CPU [ms] | iterations (mean) | "
             "cost gap to IPOPT, p95 [%] | failed cycles | build [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in res["solvers"].items():
        label = f"{name} (default)" if name == res["default"] else name
        lines.append(f"| {label} | {s['mean_ms']:.3f} | {s['p99_ms']:.3f} | {s['max_ms']:.3f} | "
                     f"{s['max_cpu_ms']:.3f} | {s['mean_iterations']:.2f} | "
                     f"{s['cost_gap_p95_pct']:.3f} | {s['failed_cycles']} | {s['build_s']:.1f} |")
    for name, why in res.get("left_out", {}).items():
        lines.append(f"| {name} | left out: {why} | | | | | | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """NMPC solver comparison on one closed-loop run of the pure cores"""
    ap = argparse.ArgumentParser(prog="engine-mpc bench nmpc", description=__doc__)
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=1476, help="cycles of the profile to run")
    ap.add_argument("--warmup", type=int, default=10, help="cycles left out of the timings")
    ap.add_argument("--solvers", default=",".join(DEFAULT_ROWS), help="comma-separated subset of "
                    + ", ".join(SOLVERS) + " (the default solver always runs: it drives the loop)")
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    names = [s for s in a.solvers.split(",") if s]
    bad = [s for s in names if s not in SOLVERS]
    if bad:
        print(f"error: solvers must come from {list(SOLVERS)} (got {bad})", file=sys.stderr)
        return 2
    res = run(a.profile, a.cycles, a.warmup, names, a.artifact, progress=not a.json)
    print(json.dumps(res, indent=2) if a.json else table(res))
    return 0
