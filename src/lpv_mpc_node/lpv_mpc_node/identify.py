"""`engine-mpc identify-lpv`: the LPV model from the ESM data set the LSTM learns from (same
file, same training split), and its validation: 5-step prediction NRMSE on the validation split
beside the LSTM's and a persistence predictor's (`--json` for the figures; `eval-lpv --steps N`
for another horizon).

`engine-mpc eval-lpv` gives the same validation of an existing model without refitting.
"""
from __future__ import annotations

import argparse
import json
import sys
import zipfile

import numpy as np

from engine_lstm.artifact import ArtifactError, DEFAULT_ARTIFACT, load_artifact
from engine_lstm.clstm import model_form
from engine_lstm.data import load_dataset
from nmpc_node.estimator import LstmEstimator

from .model import (DEFAULT_MODEL, LpvModelError, Structure, identify, load_model,
                    multistep_predictions)

KEYS = ("torque", "p_man", "nox")
STEPS = 5


def _nrmse(y_true: np.ndarray, y_pred: np.ndarray, span: np.ndarray) -> dict:
    """NRMSE [%] per output, normalised by each signal's range over the whole split."""
    rmse = np.sqrt(np.mean((y_true - y_pred) ** 2, axis=0))
    return {k: float(100 * rmse[i] / span[i]) for i, k in enumerate(KEYS)}


def lstm_multistep(art, U, Y, ks, steps: int, segment,
                   speed=None) -> tuple[np.ndarray, np.ndarray]:
    """The LSTM's predictions of y_{k+1..k+steps} from the state its estimator holds at k (run
    over each segment with the applied inputs, as in the closed loop), no output bias, and the
    estimator's output bias at k (n, 3), which the NMPC adds to every predicted step. `speed`:
    the rows' speed [rpm], for a model with a speed input (default 1500 throughout)."""
    model = model_form(art)
    speed = np.full(len(U), 1500.0) if speed is None else np.asarray(speed, dtype=float)
    Uin = np.column_stack([U, speed]) if model.arch.speed_input else U
    want = set(int(k) for k in ks)
    states = {}
    for seg in np.unique(segment[ks]):
        rows = np.nonzero(segment == seg)[0]
        est = LstmEstimator(model)
        for k in rows:
            e = est.update(int(k), U[k], float(speed[k]), Y[k])
            if int(k) in want:
                states[int(k)] = (e.x, e.bias)
    out, bias = np.empty((len(ks), steps, 3)), np.empty((len(ks), 3))
    for n, k in enumerate(ks):
        x, bias[n] = states[int(k)]
        for i in range(steps):
            x, out[n, i] = model.step(x, Uin[k + 1 + i])
    return out, bias


def validate(m, U, Y, segment, mask, lstm_art=None, steps: int = STEPS, speed=None) -> dict:
    """5-step predictions on the rows of `mask`: NRMSE of the LPV model, of persistence (the
    last measured output held) and, given an artifact, of the LSTM, alone and with the
    estimator's output bias added as the NMPC predicts (`lstm_bias`); at the last step and over
    steps 1..steps. The LSTM alone runs open loop from the segment's start, so its error does
    not grow with the horizon; with the bias it starts from the measurement at k."""
    ks, Yl = multistep_predictions(m, U, Y, segment, mask, steps, speed)
    idx = ks[:, None] + 1 + np.arange(steps)[None, :]
    Yt = Y[idx]                                       # (n, steps, 3)
    span = np.ptp(Y[mask], axis=0)
    Yp = np.repeat(Y[ks][:, None, :], steps, axis=1)
    preds = {"lpv": Yl, "persistence": Yp}
    if lstm_art is not None:
        P, bias = lstm_multistep(lstm_art, U, Y, ks, steps, segment, speed)
        preds["lstm"], preds["lstm_bias"] = P, P + bias[:, None, :]
    out = {"predictions": int(len(ks)), "steps": steps}
    for name, P in preds.items():
        out[name] = {f"step_{steps}": _nrmse(Yt[:, -1], P[:, -1], span),
                     f"steps_1_{steps}": _nrmse(Yt.reshape(-1, 3), P.reshape(-1, 3), span)}
    return out


def _load_data(path: str, speed_degree: int = 0):
    try:
        ds = load_dataset(path)
    except FileNotFoundError:
        raise
    except (ValueError, OSError, KeyError, zipfile.BadZipFile) as exc:
        raise LpvModelError(f"{path}: not a data set from `engine-mpc datagen` ({exc})") from None
    if ds.u.shape[1] != 3:
        raise LpvModelError(f"{path}: the LPV model takes FQ, SOI and VGT, the data set has "
                            f"{ds.u.shape[1]} inputs")
    if len(np.unique(ds.speed_rpm)) > 1 and not speed_degree:
        print(f"note: {path} spans {ds.speed_rpm.min():.0f}-{ds.speed_rpm.max():.0f} rpm; the "
              "model is scheduled on load only (--speed-degree schedules it on speed too)",
              file=sys.stderr)
    return ds


def _print(res: dict) -> None:
    v, n = res["validation"], res["validation"]["steps"]
    print(f"validation, {v['predictions']} predictions of {n} steps "
          f"(NRMSE at step {n} | over steps 1-{n}):")
    for name in ("lpv", "lstm", "lstm_bias", "persistence"):
        if name in v:
            a, b = v[name][f"step_{n}"], v[name][f"steps_1_{n}"]
            print(f"  {name:<12} " + ", ".join(f"{k} {a[k]:.2f} % | {b[k]:.2f} %" for k in KEYS))


def _lstm_artifact(path: str):
    try:
        return load_artifact(path or DEFAULT_ARTIFACT)
    except ArtifactError as exc:
        print(f"note: no LSTM to compare with ({exc})", file=sys.stderr)
        return None


def main(argv: list[str] | None = None) -> int:
    """identify the LPV model from the ESM data set and validate it (5-step NRMSE)"""
    ap = argparse.ArgumentParser(prog="engine-mpc identify-lpv", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="data/esm_dataset.npz",
                    help="data set from `engine-mpc datagen` (default: %(default)s)")
    ap.add_argument("--out", default=str(DEFAULT_MODEL), help="model folder to write "
                    "(default: the committed model's)")
    s0 = Structure()
    ap.add_argument("--na", type=int, default=s0.na, help="output lags (default %(default)s)")
    ap.add_argument("--nb", type=int, default=s0.nb, help="input lags (default %(default)s)")
    ap.add_argument("--degree", type=int, default=s0.degree,
                    help="degree of the coefficients' polynomial in the load (default %(default)s)")
    ap.add_argument("--ridge", type=float, default=s0.ridge)
    ap.add_argument("--speed-degree", type=int, default=s0.speed_degree,
                    help="degree of the coefficients' polynomial in the speed (default "
                         "%(default)s: scheduled on load alone); needs a data set whose speed "
                         "varies (`engine-mpc datagen --speed-range`)")
    ap.add_argument("--lstm-artifact", default="", help="LSTM to compare with (default: committed)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = ap.parse_args(argv)
    try:
        structure = Structure(a.na, a.nb, a.degree, a.ridge, a.speed_degree)
        ds = _load_data(a.data, a.speed_degree)
        train, val = ds.split()
        m = identify(ds.u, ds.y, ds.segment, train, structure,
                     dict(data=a.data, dataset_sha256=ds.sha256, datagen=ds.settings,
                          split="the LSTM's: first 80 % of rows train, last 20 % validate"),
                     speed_rpm=ds.speed_rpm)
        m.metrics["validation"] = validate(m, ds.u, ds.y, ds.segment, val,
                                           _lstm_artifact(a.lstm_artifact), speed=ds.speed_rpm)
    except (LpvModelError, FileNotFoundError, ValueError) as exc:
        print(f"engine-mpc identify-lpv: error: {exc}", file=sys.stderr)
        return 2
    path = m.save(a.out)
    res = {"model": str(path), "identity": m.identity(), **m.metrics}
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        _print(res)
        print(f"model {m.identity()} -> {path}")
    return 0


def eval_main(argv: list[str] | None = None) -> int:
    """validate an LPV model: 5-step NRMSE on the validation split beside the LSTM's"""
    ap = argparse.ArgumentParser(prog="engine-mpc eval-lpv", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=str(DEFAULT_MODEL), help="LPV model folder")
    ap.add_argument("--data", default="data/esm_dataset.npz", help="data set (default: %(default)s)")
    ap.add_argument("--lstm-artifact", default="", help="LSTM to compare with (default: committed)")
    ap.add_argument("--steps", type=int, default=STEPS,
                    help="prediction horizon in cycles (default %(default)s, the MPCs' P)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.steps < 1:
        ap.error("--steps must be at least 1")
    try:
        m = load_model(a.model)
        ds = _load_data(a.data, m.structure.speed_degree)
        _, val = ds.split()
        res = {"model": a.model, "identity": m.identity(),
               "validation": validate(m, ds.u, ds.y, ds.segment, val,
                                      _lstm_artifact(a.lstm_artifact), a.steps, ds.speed_rpm)}
    except (LpvModelError, FileNotFoundError, ValueError) as exc:
        print(f"engine-mpc eval-lpv: error: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        _print(res)
    return 0
