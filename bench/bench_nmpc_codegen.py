"""The NMPC's per-iteration function (residuals, NOx rows, their Jacobian, predictions) in each
form, side by side in one run: CasADi MX in the VM (the default), MX compiled to C, the SX
expansion in the VM and compiled; and the once-per-cycle parameter set-up (`OcpProblem.params`,
which evaluates the smoothing gap of the bias: exact minus smoothed network, one step). Best of 5
runs of N calls each.

`python bench/bench_nmpc_codegen.py [--calls 300] [--flags "-O3 -march=native"] [--json]`"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from nmpc_node.codegen import compiled
from nmpc_node.config import NmpcConfig
from engine_lstm import load_artifact
from engine_lstm.artifact import DEFAULT_ARTIFACT
from engine_lstm.numpy_model import NumpyLstm
from nmpc_node.ocp import OcpProblem


def per_call_ms(f, args, n):
    f(*args)
    best = np.inf
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            f(*args)
        best = min(best, (time.perf_counter() - t) / n * 1e3)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--flags", default="-O3 -march=native")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    art = load_artifact(a.artifact)
    prob = OcpProblem(art, NmpcConfig())
    u = np.array([35.0, 5.0, 85.0])
    x0 = NumpyLstm(art).steady_state(np.r_[u, 1500.0] if art.arch.speed_input else u)[0]
    p = prob.params(x0, u, [250.0], np.zeros(3), 1500.0)
    args = (np.r_[u, 0.0], p)
    mx = prob.gn
    sx = mx.expand()
    forms = {"MX, CasADi VM": mx, "SX expansion, CasADi VM": sx}
    for name, f in (("MX", mx), ("SX expansion", sx)):
        t0 = time.perf_counter()
        fc, how = compiled(f, "auto", flags=a.flags)
        forms[f"{name}, compiled ({a.flags}, {time.perf_counter() - t0:.1f} s incl. cache)"
              if how == "compiled" else f"{name}, {how}"] = fc
    res = {name: per_call_ms(f, args, a.calls) for name, f in forms.items()}
    gap = prob.smoothing_gap
    res["params() per cycle, with the smoothing gap"] = per_call_ms(
        prob.params, (x0, u, [250.0], np.zeros(3), 1500.0), a.calls)
    prob.smoothing_gap = None
    res["params() per cycle, without it"] = per_call_ms(
        prob.params, (x0, u, [250.0], np.zeros(3), 1500.0), a.calls)
    prob.smoothing_gap = gap
    if a.json:
        print(json.dumps({"ms_per_call": res}, indent=2))
        return
    print("| form | ms per call |\n|---|---|")
    for name, ms in res.items():
        print(f"| {name} | {ms:.3f} |")


if __name__ == "__main__":
    main()
