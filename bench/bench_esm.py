#!/usr/bin/env python3
"""ESM benchmark: cycles/s for one engine and for a batch of 64, and the wall time of the default
100,000-cycle data generation, for the compiled cycle (what runs) and the numpy form (its
definition) side by side in one run.

    python bench/bench_esm.py [--json] [--skip-datagen] [--cycles-single N] [--cycles-batch N]
                              [--backends compiled,numpy]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
for sub in ("src/engine_common", "src/engine_sim_node"):
    p = os.path.join(HERE, "..", sub)
    if os.path.isdir(p) and p not in sys.path:
        sys.path.insert(0, p)

from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT  # noqa: E402
from engine_sim_node.esm import BatchEngineModel, EngineModel  # noqa: E402
from engine_sim_node import datagen  # noqa: E402


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _random_inputs(rng, n, k):
    return (rng.uniform(FQ_MG.lo, FQ_MG.hi, (k, n)), rng.uniform(SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi, (k, n)),
            rng.uniform(VGT_PCT.lo, VGT_PCT.hi, (k, n)))


def bench_single(cycles: int, speed: float = 1500.0, backend: str = "compiled") -> float:
    rng = np.random.default_rng(0)
    m = EngineModel(backend=backend)
    m.reset(46.0, 2.0, 85.0, speed)
    fq, soi, vgt = _random_inputs(rng, 1, cycles)
    t0 = time.perf_counter()
    for k in range(cycles):
        m.step(float(fq[k, 0]), float(soi[k, 0]), float(vgt[k, 0]), speed)
    return cycles / (time.perf_counter() - t0)


def bench_batch(n: int, steps: int, speed: float = 1500.0, backend: str = "compiled") -> float:
    rng = np.random.default_rng(0)
    b = BatchEngineModel(n, backend=backend)
    b.reset(46.0, 2.0, 85.0, speed)
    fq, soi, vgt = _random_inputs(rng, n, steps)
    t0 = time.perf_counter()
    for k in range(steps):
        b.step(fq[k], soi[k], vgt[k], speed)
    return n * steps / (time.perf_counter() - t0)


def bench_steady(n: int, backend: str = "compiled") -> float:
    rng = np.random.default_rng(1)
    b = BatchEngineModel(n, backend=backend)
    fq, soi, vgt = _random_inputs(rng, n, 1)
    t0 = time.perf_counter()
    b.steady_state(fq[0], soi[0], vgt[0], 1500.0)
    return time.perf_counter() - t0


def bench_datagen(cycles: int) -> float:
    t0 = time.perf_counter()
    datagen.generate(cycles=cycles, seed=0)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--skip-datagen", action="store_true", help="skip the 100,000-cycle datagen timing")
    ap.add_argument("--cycles-single", type=int, default=300)
    ap.add_argument("--cycles-batch", type=int, default=60, help="batch steps (x64 engines)")
    ap.add_argument("--datagen-cycles", type=int, default=100_000)
    ap.add_argument("--backends", default="compiled,numpy",
                    help="ESM forms to time, side by side (the first is the one data generation "
                         "runs: datagen times only it)")
    a = ap.parse_args(argv)
    res = dict(machine=_cpu_model(), cpus=os.cpu_count(), python=platform.python_version(),
               numpy=np.__version__, date=time.strftime("%Y-%m-%d"))
    backends = [b for b in a.backends.split(",") if b]
    for be in backends:
        sfx = "" if be == backends[0] else f"_{be}"
        res[f"single_cycles_per_s{sfx}"] = bench_single(a.cycles_single, backend=be)
        res[f"batch64_cycles_per_s{sfx}"] = bench_batch(64, a.cycles_batch, backend=be)
        res[f"steady_state_single_s{sfx}"] = bench_steady(1, backend=be)
        res[f"steady_state_batch64_s{sfx}"] = bench_steady(64, backend=be)
    res["backend"] = backends[0]
    if not a.skip_datagen:
        res["datagen_cycles"] = a.datagen_cycles
        res["datagen_wall_s"] = bench_datagen(a.datagen_cycles)
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:24s} {v:.4g}" if isinstance(v, float) else f"{k:24s} {v}")
    ok = res["single_cycles_per_s"] >= 100 and res["batch64_cycles_per_s"] >= 1500
    if "datagen_wall_s" in res and a.datagen_cycles == 100_000:
        ok = ok and res["datagen_wall_s"] <= 300
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
