"""`engine-mpc eval-model`: NRMSE and RMSE of the LSTM against the ESM, on the validation split and
in an open-loop co-simulation on fresh APRBS inputs (the paper's model-comparison figure)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from engine_common.metrics import nrmse_pct, rmse
from engine_sim_node import datagen
from engine_sim_node.datagen import aprbs_inputs, speed_schedule
from engine_sim_node.esm import EngineModel

from .artifact import ArtifactError, DEFAULT_ARTIFACT, load_artifact
from .data import Dataset, load_dataset
from .numpy_model import NumpyLstm

KEYS = ("torque", "p_man", "nox")                 # y columns: torque_nm, p_man_pa, nox_ppm
RMSE_UNITS = {"torque": ("torque_nm", 1.0), "p_man": ("p_man_kpa", 1e-3), "nox": ("nox_ppm", 1.0)}
COSIM_SEEDS = (101, 202, 303)


def _summary(y_true: np.ndarray, y_pred: np.ndarray) -> tuple[dict, dict]:
    n, r = nrmse_pct(y_true, y_pred), rmse(y_true, y_pred)
    nr = {k: float(n[i]) for i, k in enumerate(KEYS)}
    rm = {RMSE_UNITS[k][0]: float(r[i] * RMSE_UNITS[k][1]) for i, k in enumerate(KEYS)}
    return nr, rm


def run_segments(model: NumpyLstm, U: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """Open loop over each segment, from the LSTM's steady state at the segment's first input
    (the ESM segments start at their steady state)."""
    Y = np.empty((len(U), 3))
    for seg in np.unique(segment):
        rows = np.nonzero(segment == seg)[0]
        x0, _ = model.steady_state(U[rows[0]])
        _, Y[rows] = model.simulate(x0, U[rows])
    return Y


def validation_nrmse(art, ds: Dataset, warmup: int = 0, with_rmse: bool = False):
    model = NumpyLstm(art)
    _, val = ds.split()
    U = ds.inputs(art.arch.speed_input)[val]
    Y = run_segments(model, U, ds.segment[val])
    nr, rm = _summary(ds.y[val], Y)
    return (nr, rm) if with_rmse else nr


def speed_trace(seed: int, cycles: int, speed_rpm: float = 1500.0,
                speed_range: tuple[float, float] | None = None) -> np.ndarray:
    """The co-simulation's dyno speed: fixed, or datagen's schedule over speed_range (its own
    generator, as in datagen, so the APRBS inputs of a seed are the same either way)."""
    if speed_range is None:
        return np.full(cycles, float(speed_rpm))
    return speed_schedule(cycles, np.random.default_rng([seed, 1]), *speed_range)


def cosimulate(art, seed: int, cycles: int, speed_rpm: float = 1500.0,
               speed_range: tuple[float, float] | None = None):
    """LSTM and ESM side by side, open loop, on a new APRBS sequence made from `seed`, at a fixed
    speed or one that follows datagen's speed schedule over speed_range. Returns U (with the
    speed as a 4th column), Y_esm, Y_lstm."""
    U = aprbs_inputs(cycles, np.random.default_rng(seed))
    n = speed_trace(seed, cycles, speed_rpm, speed_range)
    esm = EngineModel()
    esm.reset(*U[0], n[0])
    Y_esm = np.empty((cycles, 3))
    for k, u in enumerate(U):
        o = esm.step(*u, n[k])
        Y_esm[k] = (o.torque_nm, o.p_man_pa, o.nox_ppm)
    model = NumpyLstm(art)
    Uin = np.column_stack([U, n]) if art.arch.speed_input else U
    x0, _ = model.steady_state(Uin[0])
    _, Y_lstm = model.simulate(x0, Uin)
    return np.column_stack([U, n]), Y_esm, Y_lstm


def speed_bins(speed: np.ndarray, Y_true: np.ndarray, Y_pred: np.ndarray,
               width: float = 250.0) -> list[dict]:
    """NRMSE per speed bin of `width` rpm, each normalised by the range of the WHOLE run (the
    acceptance measure: a bin's error against the signal's full swing, not its own)."""
    span = Y_true.max(axis=0) - Y_true.min(axis=0)
    out = []
    lo = float(np.floor(speed.min() / width) * width)
    while lo < speed.max():
        m = (speed >= lo) & (speed < lo + width)
        if m.any():
            r = rmse(Y_true[m], Y_pred[m])
            out.append(dict(speed_rpm=[lo, lo + width], cycles=int(m.sum()),
                            nrmse={k: float(100.0 * r[i] / span[i]) for i, k in enumerate(KEYS)}))
        lo += width
    return out


def plot_cosim(U, Y_esm, Y_lstm, path: Path, title: str) -> None:
    # matplotlib is optional and slow to import: only where a figure is drawn
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = 7 if U.shape[1] > 3 and np.ptp(U[:, 3]) > 0 else 6
    fig, ax = plt.subplots(rows, 1, figsize=(10, 2 * rows), sharex=True)
    labels = ("NOx [ppm]", "P_man [kPa]", "T_out [N m]")
    cols, scale = (2, 1, 0), (1.0, 1e-3, 1.0)
    for i, (c, s) in enumerate(zip(cols, scale)):
        ax[i].plot(Y_esm[:, c] * s, label="ESM", lw=1)
        ax[i].plot(Y_lstm[:, c] * s, label="LSTM", lw=1)
        ax[i].set_ylabel(labels[i])
    ax[0].legend(loc="upper right")
    for i, name in enumerate(("FQ [mg]", "SOI [CAD aTDC]", "VGT [%]")):
        ax[3 + i].plot(U[:, i], color="k", lw=1)
        ax[3 + i].set_ylabel(name)
    if rows == 7:
        ax[6].plot(U[:, 3], color="k", lw=1)
        ax[6].set_ylabel("speed [rpm]")
    ax[-1].set_xlabel("engine cycle")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """NRMSE of the LSTM model against the ESM"""
    ap = argparse.ArgumentParser(prog="engine-mpc eval-model", description=__doc__)
    ap.add_argument("--artifact", default=str(DEFAULT_ARTIFACT), help="model artifact folder")
    ap.add_argument("--data", default="data/esm_dataset.npz",
                    help="data set for the validation split (made with datagen if absent)")
    ap.add_argument("--seed", type=int, default=COSIM_SEEDS[0], help="seed of the co-simulation inputs")
    ap.add_argument("--cycles", type=int, default=5000, help="co-simulation length")
    ap.add_argument("--speed-range", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="co-simulate with the dyno speed varying over [LO, HI] rpm (datagen's "
                         "schedule); default: the range the artifact was trained over, else "
                         "fixed --speed-rpm")
    ap.add_argument("--speed-rpm", type=float, default=None,
                    help="fixed co-simulation speed (default: the training data's, else 1500)")
    ap.add_argument("--plot", default="", help="PNG of the co-simulation (default: beside --data)")
    ap.add_argument("--no-validation", action="store_true", help="skip the validation split")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = ap.parse_args(argv)
    try:
        art = load_artifact(a.artifact)
    except ArtifactError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result: dict = {"artifact": str(a.artifact), "model": art.identity}
    if not a.no_validation:
        data = Path(a.data)
        if not data.exists():
            print(f"{data} missing: regenerating it with the artifact's datagen settings",
                  file=sys.stderr)
            ds_settings = art.training.get("datagen", {})
            datagen.main(["--out", str(data), "--cycles", str(ds_settings.get("cycles", 100000)),
                          "--seed", str(ds_settings.get("seed", 0))])
        ds = load_dataset(data)
        if art.dataset_sha256 and ds.sha256 != art.dataset_sha256:
            print(f"warning: {data} is not the data set the model was trained on", file=sys.stderr)
        nr, rm = validation_nrmse(art, ds, with_rmse=True)
        result["validation"], result["validation_rmse"] = nr, rm
    trained = art.training.get("datagen", {})
    speed_range = a.speed_range
    if speed_range is None and a.speed_rpm is None:
        speed_range = (trained.get("speed_schedule") or {}).get("range_rpm")
    if speed_range is not None and not art.arch.speed_input:
        print("warning: the model has no speed input: it sees one speed for all", file=sys.stderr)
    speed_rpm = a.speed_rpm if a.speed_rpm is not None else float(trained.get("speed_rpm") or 1500.0)
    try:
        U, Ye, Yl = cosimulate(art, a.seed, a.cycles, speed_rpm,
                               tuple(speed_range) if speed_range else None)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    nr, rm = _summary(Ye, Yl)
    result["cosim"], result["cosim_rmse"] = nr, rm
    result["cosim_seed"], result["cosim_cycles"] = a.seed, a.cycles
    if speed_range:
        result["cosim_speed_range_rpm"] = [float(v) for v in speed_range]
        result["cosim_speed_bins"] = speed_bins(U[:, 3], Ye, Yl)
    else:
        result["cosim_speed_rpm"] = speed_rpm
    plot = Path(a.plot) if a.plot else Path(a.data).with_name(f"lstm_cosim_seed{a.seed}.png")
    plot.parent.mkdir(parents=True, exist_ok=True)
    plot_cosim(U, Ye, Yl, plot, f"LSTM vs ESM, open loop, APRBS seed {a.seed}"
               + (f", {speed_range[0]:g}-{speed_range[1]:g} rpm" if speed_range
                  else f", {speed_rpm:g} rpm"))
    result["plot"] = str(plot)
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        for part in ("validation", "cosim"):
            if part in result:
                n, r = result[part], result[part + "_rmse"]
                print(f"{part:>10}: NRMSE NOx {n['nox']:.2f} %, P_man {n['p_man']:.2f} %, "
                      f"T_out {n['torque']:.2f} % | RMSE {r['nox_ppm']:.1f} ppm, "
                      f"{r['p_man_kpa']:.2f} kPa, {r['torque_nm']:.2f} N m")
        for b in result.get("cosim_speed_bins", []):
            n = b["nrmse"]
            print(f"{b['speed_rpm'][0]:5.0f}-{b['speed_rpm'][1]:4.0f} rpm: NRMSE NOx "
                  f"{n['nox']:.2f} %, P_man {n['p_man']:.2f} %, T_out {n['torque']:.2f} % "
                  f"({b['cycles']} cycles)")
        print(f"plot: {plot}")
    return 0
