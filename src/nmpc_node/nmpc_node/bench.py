"""`engine-mpc bench nmpc`: solver comparison on one closed-loop run of the pure cores.

The loop is driven by the fast SQP; at every cycle each solver solves the identical problem (same
state, previous command, reference and bias) from its own warm start, and IPOPT gives the
converged reference cost: gap = (J - J_ipopt) / |J_ipopt|.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

SOLVERS = {
    "sqp": dict(solver="sqp", qp_solver="daqp", hessian="gauss-newton"),
    "sqp_exact_hessian": dict(solver="sqp", qp_solver="daqp", hessian="exact"),
    "sqp_qrqp": dict(solver="sqp", qp_solver="qrqp", hessian="gauss-newton"),
    "sqp_osqp": dict(solver="sqp", qp_solver="osqp", hessian="gauss-newton"),
    "rti": dict(solver="rti", qp_solver="daqp", hessian="gauss-newton"),
    "ipopt": dict(solver="ipopt"),
}


def run(profile: str, cycles: int, warmup: int, solvers: list[str], artifact: str,
        progress: bool = True) -> dict:
    from engine_sim_node.reference import load

    from .closed_loop import NmpcLoop
    from .config import NmpcConfig
    from engine_lstm.artifact import load_artifact
    from .ocp import NmpcCore

    art = load_artifact(artifact)
    base = NmpcConfig()
    prof = load(profile, cycles=cycles)
    loop = NmpcLoop(art, base.replace(**SOLVERS["sqp"]), prof)
    others = {name: NmpcCore(art, base.replace(**SOLVERS[name])) for name in solvers
              if name != "sqp"}
    ref = others.get("ipopt") or NmpcCore(art, base.replace(**SOLVERS["ipopt"]))
    rec = {name: dict(ms=[], iters=[], J=[]) for name in solvers}
    j_ipopt = []
    t0 = time.monotonic()

    def on_cycle(k1, prob_in, res):
        x, u_prev, t_ref, bias, speed = prob_in
        results = {"sqp": res}
        for name, core in others.items():
            results[name] = core.solve(x, u_prev, t_ref, bias, speed)
        r_ref = results.get("ipopt") or ref.solve(x, u_prev, t_ref, bias, speed)
        # the reference is the better of IPOPT from its own warm start and from the SQP's answer
        # (the problem is non-convex; a gap must not come from IPOPT stopping in a worse point)
        r_alt = ref.solve(x, u_prev, t_ref, bias, speed, w0=res.w) if res.ok else r_ref
        costs = [r.cost for r in (r_ref, r_alt) if r.ok]
        j_ipopt.append(min(costs) if costs else np.nan)
        for name in solvers:
            r = results[name]
            rec[name]["ms"].append(r.solve_time_ms)
            rec[name]["iters"].append(r.iterations)
            rec[name]["J"].append(r.cost if r.ok else np.nan)
        if progress and k1 % 50 == 0:
            print(f"bench nmpc: cycle {k1}/{prof.cycles} ({time.monotonic() - t0:.0f} s)",
                  file=sys.stderr)

    log = loop.run(on_cycle=on_cycle)
    from engine_common.metrics import closed_loop_summary
    s = closed_loop_summary(log.torque, log.torque_ref, log.nox, np.asarray(log.u)[:, 0],
                            log.solve_ms)
    J0 = np.asarray(j_ipopt)
    out = {"profile": profile, "cycles": prof.cycles, "warmup": warmup,
           "model": art.identity, "compiled": loop.core.prob.compiled_how,
           "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
           "closed_loop": {k: s[k] for k in ("load_error_pct", "avg_nox_ppm", "avg_fq_mg")},
           "solvers": {}}
    for name in solvers:
        ms = np.asarray(rec[name]["ms"][warmup:])
        gap = (np.asarray(rec[name]["J"]) - J0) / np.abs(J0)
        gap = gap[warmup:]
        out["solvers"][name] = {
            "mean_ms": float(ms.mean()), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "mean_iterations": float(np.mean(rec[name]["iters"][warmup:])),
            "cost_gap_p95_pct": float(100 * np.nanpercentile(gap, 95)),
            "failed_cycles": int(np.isnan(gap).sum())}
    return out


def table(res: dict) -> str:
    lines = ["| solver | mean [ms] | p99 [ms] | max [ms] | SQP/IPOPT iterations (mean) | "
             "cost gap to IPOPT, p95 [%] |", "|---|---|---|---|---|---|"]
    for name, s in res["solvers"].items():
        lines.append(f"| {name} | {s['mean_ms']:.2f} | {s['p99_ms']:.2f} | {s['max_ms']:.2f} | "
                     f"{s['mean_iterations']:.2f} | {s['cost_gap_p95_pct']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """NMPC solver comparison on one closed-loop run of the pure cores"""
    from engine_lstm.artifact import DEFAULT_ARTIFACT
    ap = argparse.ArgumentParser(prog="engine-mpc bench nmpc", description=__doc__)
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=1476, help="cycles of the profile to run")
    ap.add_argument("--warmup", type=int, default=10, help="cycles left out of the timings")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help="comma-separated subset of "
                    + ", ".join(SOLVERS))
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    names = [s for s in a.solvers.split(",") if s]
    bad = [s for s in names if s not in SOLVERS]
    if bad or "sqp" not in names:
        print(f"error: solvers must include sqp and come from {list(SOLVERS)} (got {bad or names})",
              file=sys.stderr)
        return 2
    res = run(a.profile, a.cycles, a.warmup, names, a.artifact, progress=not a.json)
    print(json.dumps(res, indent=2) if a.json else table(res))
    return 0
