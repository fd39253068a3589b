"""`engine-mpc bench imitation`: per-cycle execution time of the imitation node's core against the
NMPC's (nmpc_node.core.NmpcCore in its controller's configuration: the paper's for the paper's
model, the default's two moves for a speed-aware one), both
timed in one closed-loop run of the pure cores (ESM plant, LSTM estimator, NMPC driving) on the
same inputs each cycle: the NMPC gets state k, the imitation core measurement k; both reference k+1.

The imitation core is timed twice: interleaved with the NMPC in the loop (`interleaved_*`: the
numbers include cache misses after each NMPC solve and preemption on a shared machine), and by
replaying the loop's recorded inputs through a fresh core, best of `--repeats` passes (`mean_us`,
timeit's convention). The NMPC's `nmpc_mean_us` is the mean of its solves in the loop.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from engine_common.metrics import nrmse_pct
from engine_lstm.artifact import DEFAULT_ARTIFACT, load_artifact
from engine_sim_node.reference import load
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import config_of

from .core import ImitationCore
from .policy import DEFAULT_POLICY, PolicyError, load_policy


def run(profile: str, cycles: int | None, warmup: int, policy: str, artifact: str,
        repeats: int = 5) -> dict:
    prof = load(profile, cycles=cycles)
    art = load_artifact(artifact)
    # the teacher as its controller runs it: `nmpc_speed` on a speed-aware model, else `nmpc`
    cfg = config_of("nmpc_speed" if art.arch.speed_input else "nmpc")
    loop = NmpcLoop(art, cfg, prof)
    core = ImitationCore(load_policy(policy))
    speed0 = float(prof.speed_rpm[0])
    out = loop.plant.reset(*loop.initial, speed0)
    u = loop.initial.copy()
    est = loop.est.update(0, u, speed0, (out.torque_nm, out.p_man_pa, out.nox_ppm))
    u_prev = None
    t_nmpc, t_imi, u_nmpc, u_imi, inputs = [], [], [], [], []
    clock = time.perf_counter
    for k1 in range(1, prof.cycles + 1):
        x, _, t_ref, bias, speeds = loop.problem(k1, est, u_prev)
        speed = speeds[0]
        t0 = clock()
        res = loop.core.solve(x, u_prev, t_ref, bias, speeds)
        t1 = clock()
        r = core.step(out.torque_nm, out.nox_ppm, out.p_man_pa, t_ref[0], speed)
        t2 = clock()
        inputs.append((out.torque_nm, out.nox_ppm, out.p_man_pa, t_ref[0], speed))
        t_nmpc.append(t1 - t0)
        t_imi.append(t2 - t1)
        if res.ok:
            u = res.u
        u_prev = u
        u_nmpc.append(np.array(u))
        u_imi.append(r.u)
        out = loop.plant.step(*u, speed)
        est = loop.est.update(k1, u, speed, (out.torque_nm, out.p_man_pa, out.nox_ppm))
    inter = 1e6 * np.asarray(t_imi[warmup:])
    nm = 1e6 * np.asarray(t_nmpc[warmup:])
    replay = ImitationCore(core.policy.art)
    step = replay.step
    passes, per_call = [], []
    for _ in range(max(1, repeats)):
        replay.reset()
        for args in inputs[:warmup]:
            step(*args)
        t0 = clock()
        for args in inputs[warmup:]:
            step(*args)
        passes.append((clock() - t0) / len(inputs[warmup:]))
    replay.reset()
    for args in inputs:            # one pass call by call, for the tail
        t0 = clock()
        step(*args)
        per_call.append(clock() - t0)
    imi = 1e6 * np.asarray(per_call[warmup:])
    mean_us = 1e6 * min(passes)
    agree = nrmse_pct(np.asarray(u_nmpc), np.asarray(u_imi))
    return {"mean_us": float(mean_us), "nmpc_mean_us": float(nm.mean()),
            "ratio": float(nm.mean() / mean_us),
            "p50_us": float(np.percentile(imi, 50)), "p99_us": float(np.percentile(imi, 99)),
            "max_us": float(imi.max()), "interleaved_mean_us": float(inter.mean()),
            "interleaved_p50_us": float(np.percentile(inter, 50)),
            "interleaved_ratio": float(nm.mean() / inter.mean()), "repeats": repeats,
            "nmpc_p99_us": float(np.percentile(nm, 99)), "nmpc_max_us": float(nm.max()),
            "profile": profile, "cycles": prof.cycles, "warmup": warmup, "policy": core.identity,
            "nmpc": {"horizon": cfg.horizon, "control_horizon": cfg.control_horizon,
                     "solver": cfg.solver, "qp_solver": cfg.qp_solver,
                     "compiled": loop.core.prob.compiled_how},
            # how far the imitation's answers sit from the NMPC's on the NMPC's own trajectory
            "agreement_nrmse_pct": {"fq": float(agree[0]), "soi": float(agree[1]),
                                    "vgt": float(agree[2])},
            "machine": f"{platform.processor() or platform.machine()}, {platform.system()}, "
                       f"numpy {np.__version__}"}


def main(argv: list[str] | None = None) -> int:
    """per-cycle execution time of the imitation core against the NMPC's"""
    ap = argparse.ArgumentParser(prog="engine-mpc bench imitation", description=__doc__)
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=0, help="cycles of the profile (0: all)")
    ap.add_argument("--warmup", type=int, default=10, help="cycles left out of the timings")
    ap.add_argument("--repeats", type=int, default=5, help="replay passes (best one counts)")
    ap.add_argument("--policy", default=str(DEFAULT_POLICY))
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT), help="the NMPC's LSTM model")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        res = run(a.profile, a.cycles or None, a.warmup, a.policy, a.artifact, a.repeats)
    except (PolicyError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"imitation core: mean {res['mean_us']:.1f} us (interleaved with the NMPC: "
              f"{res['interleaved_mean_us']:.1f} us), p99 {res['p99_us']:.1f} us, "
              f"max {res['max_us']:.1f} us\nNMPC (SQP, P={res['nmpc']['horizon']}, "
              f"M={res['nmpc']['control_horizon']}): mean {res['nmpc_mean_us']:.0f} us, "
              f"p99 {res['nmpc_p99_us']:.0f} us\nratio {res['ratio']:.0f}x "
              f"({res['cycles']} cycles of {res['profile']}, {res['warmup']} warm-up)")
    return 0
