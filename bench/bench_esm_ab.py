#!/usr/bin/env python3
"""The compiled ESM cycle, one source against another, side by side in one process: csrc/esm.c
as committed at REV (default HEAD) and as it is in the working tree, each built with the
portable flags and run on one thread for a batch of N engines (random commands and speeds over
the map), in alternating rounds (A B A B ...), so that the VM's changes of speed fall on both.
Prints each round's cycles/s, the median ratio new/old, and whether every output of every round
is the same bits in both.

    python bench/bench_esm_ab.py [--rev REV | --old-file PATH] [--engines 64] [--steps 200]
                                 [--rounds 7]
"""
from __future__ import annotations

import argparse
import ctypes
import statistics
import subprocess
import tempfile
import time
from dataclasses import astuple
from pathlib import Path

import numpy as np

from engine_common import cbuild
from engine_common.limits import PILOT_ADVANCE_CAD, PILOT_FQ_MG
from engine_sim_node.esm import compiled
from engine_sim_node.esm.params import EngineParams

REPO = Path(__file__).resolve().parents[1]


def load(so: Path):
    lib, why = cbuild.load(lambda: so, compiled.SIGNATURES)
    if lib is None:
        raise SystemExit(f"bench_esm_ab: {so}: {why}")
    return lib


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--old-file", help="the old source from this file instead of REV")
    ap.add_argument("--engines", type=int, default=64)
    ap.add_argument("--steps", type=int, default=200, help="batch cycles per round")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    rel = compiled.SOURCE.relative_to(REPO)
    old_src = Path(args.old_file).read_text() if args.old_file else subprocess.run(
        ["git", "-C", str(REPO), "show", f"{args.rev}:{rel}"], capture_output=True, text=True,
        check=True).stdout
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "esm_old.c"
        src.write_text(old_src)
        old_so = cbuild.shared_object(src, "esm_ab_old", cbuild.portable_flags(), ["-lm"])
    libs = {"old": load(old_so), "new": load(compiled.shared_object())}
    params = np.array(astuple(EngineParams()), dtype=float)
    p = EngineParams()
    n = args.engines
    rng = np.random.default_rng(28)
    fq, soi = rng.uniform(15, 70, n), rng.uniform(-4, 10, n)
    vgt, speed = rng.uniform(60, 95, n), rng.uniform(1000, 2000, n)
    cmds = [(fq + rng.normal(0, 3, n), soi + rng.normal(0, 1, n),
             np.clip(vgt + rng.normal(0, 3, n), 0, 100)) for _ in range(args.steps)]
    ptr = compiled._ptr
    state0 = {}
    handles = {}
    for name, lib in libs.items():
        h = lib.esm_new(ptr(params), len(params), PILOT_FQ_MG, PILOT_ADVANCE_CAD)
        st, out = np.zeros((n, 6)), np.zeros((n, 25))
        done = np.zeros(n, dtype=np.int32)
        lib.esm_steady(h, n, ptr(fq), ptr(soi), ptr(vgt), ptr(speed), ptr(st), ptr(out),
                       done.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        handles[name], state0[name] = h, st
    same = np.array_equal(state0["old"], state0["new"])
    rates = {"old": [], "new": []}
    for _ in range(args.rounds):
        finals = {}
        for name, lib in libs.items():
            h, st = handles[name], state0[name].copy()
            nxt, out = np.zeros((n, 6)), np.zeros((n, 25))
            digest = []
            t0 = time.perf_counter()
            for f_, s_, v_ in cmds:
                lib.esm_cycle(h, n, ptr(st), ptr(f_), ptr(s_), ptr(v_), ptr(speed),
                              p.j_turbo_kgm2, p.v_im_m3, ptr(nxt), ptr(out))
                st, nxt = nxt, st
                digest.append(out.copy())
            dt = time.perf_counter() - t0
            rates[name].append(n * args.steps / dt)
            finals[name] = (st.copy(), np.array(digest))
        # bit patterns where both are numbers (-0.0 is not 0.0); NaN where either is NaN (an
        # old source may give a NaN either sign)
        same = same and all(
            np.array_equal(np.isnan(a), np.isnan(b))
            and np.array_equal(a[~np.isnan(a)].view(np.uint64), b[~np.isnan(b)].view(np.uint64))
            for a, b in zip(finals["old"], finals["new"]))
        print(f"old {rates['old'][-1]:9.0f}  new {rates['new'][-1]:9.0f} cycles/s  "
              f"ratio {rates['new'][-1] / rates['old'][-1]:.3f}", flush=True)
    ratios = [b / a for a, b in zip(rates["old"], rates["new"])]
    print(f"batch of {n}, one thread, {args.steps} cycles a round, {args.rounds} rounds: "
          f"median old {statistics.median(rates['old']):.0f}, new "
          f"{statistics.median(rates['new']):.0f} cycles/s, ratio median "
          f"{statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f}); "
          f"every state and output the same bits: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
