"""How far the OCP's smoothed network (softplus(beta z)/beta for each ReLU) predicts from the
trained one: 5-step predictions from the exact model's states along validation data, RMS and max
difference per output, and the RMS as % of each signal's range.

`python bench/bench_relu_smoothing.py [--data data/esm_dataset.npz] [--betas 5,10,20,50] [--json]`
(the data set comes from `engine-mpc datagen --out data/esm_dataset.npz`)."""
from __future__ import annotations

import argparse
import json

import casadi as ca
import numpy as np

from engine_lstm import NumpyLstm, load_artifact
from engine_lstm.casadi_model import lstm_function
from engine_lstm.artifact import DEFAULT_ARTIFACT


def predictions(f, X, U, starts, P):
    out = np.empty((len(starts), P, 3))
    for j, k in enumerate(starts):
        x = X[k]
        for i in range(P):
            x, y = f(x, U[k + 1 + i])
            out[j, i] = y.full().ravel()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT))
    ap.add_argument("--data", default="data/esm_dataset.npz")
    ap.add_argument("--betas", default="5,10,20,50")
    ap.add_argument("--cycles", type=int, default=3000, help="last cycles of the data set")
    ap.add_argument("--horizon", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    art = load_artifact(a.artifact)
    d = np.load(a.data)
    U = d["u"][-a.cycles:]
    if art.arch.speed_input:
        U = np.c_[U, d["speed_rpm"][-a.cycles:]]
    Y = d["y"][-a.cycles:]
    m = NumpyLstm(art)
    X, _ = m.simulate(m.zero_state(), U)
    starts = np.arange(200, a.cycles - a.horizon - 1, 7)   # after the zero-state warm-up
    ref = predictions(lstm_function(art, ca.SX), X, U, starts, a.horizon)
    span = np.ptp(Y, axis=0)
    res = {}
    for beta in (float(b) for b in a.betas.split(",")):
        err = predictions(lstm_function(art, ca.SX, relu_smoothing=beta), X, U, starts,
                          a.horizon) - ref
        rms = np.sqrt((err ** 2).mean(axis=(0, 1)))
        res[f"{beta:g}"] = {"rms": rms.tolist(), "max": np.abs(err).max(axis=(0, 1)).tolist(),
                            "rms_pct_of_range": (100 * rms / span).tolist()}
    if a.json:
        print(json.dumps({"outputs": ["torque_nm", "p_man_pa", "nox_ppm"], "starts": len(starts),
                          "horizon": a.horizon, "beta": res}, indent=2))
        return
    print("| beta | torque RMS [N m] | P_man RMS [Pa] | NOx RMS [ppm] | RMS % of range (T, P, NOx) |")
    print("|---|---|---|---|---|")
    for b, r in res.items():
        p = r["rms_pct_of_range"]
        print(f"| {b} | {r['rms'][0]:.2f} | {r['rms'][1]:.0f} | {r['rms'][2]:.2f} | "
              f"{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f} |")


if __name__ == "__main__":
    main()
