"""LSTM model step timings: numpy form (the estimator) and the CasADi function, VM and compiled.
`python bench/bench_lstm.py [--artifact DIR] [--json]`"""
from __future__ import annotations

import argparse
import json
import time

import casadi as ca
import numpy as np

from nmpc_node.codegen import compiled
from engine_lstm import NumpyLstm, load_artifact
from engine_lstm.casadi_model import lstm_function
from engine_lstm.artifact import DEFAULT_ARTIFACT


def per_call_us(f, n: int) -> float:
    f()
    best = np.inf
    for _ in range(5):   # best of 5 runs: the machine is shared
        t = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t) / n * 1e6)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    art = load_artifact(a.artifact)
    m = NumpyLstm(art)
    x, _ = m.steady_state(np.array([40.0, 4.0, 85.0]))
    u = np.array([46.0, 2.0, 85.0])
    res = {"numpy_step_us": per_call_us(lambda: m.step(x, u), 2000)}
    for sym in (ca.SX, ca.MX):
        f = lstm_function(art, sym=sym)
        res[f"casadi_{sym.__name__}_vm_us"] = per_call_us(lambda: f(x, u), 1000)
    t = time.perf_counter()
    fc, how = compiled(lstm_function(art, sym=ca.SX), "auto", flags="-O2")
    res["casadi_SX_compile_s"] = time.perf_counter() - t
    res["casadi_SX_compiled"] = how
    res["casadi_SX_compiled_us"] = per_call_us(lambda: fc(x, u), 1000)
    print(json.dumps(res, indent=1) if a.json else "\n".join(f"{k}: {v}" for k, v in res.items()))


if __name__ == "__main__":
    main()
