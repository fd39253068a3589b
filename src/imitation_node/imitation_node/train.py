"""`engine-mpc train-imitation`: train the imitation policy on the table from
`engine-mpc collect-imitation` and write a versioned policy artifact (JSON + npz).

The paper's Table "Properties of imitative controller": FC 32, LSTM 32, Adam (0.9, 0.99), initial
learning rate 0.02 halved every 150 epochs, up to 400 epochs, mini-batch 512, L2 1 as
lambda/(2m) sum ||W||^2 on the weights, validation every epoch; the checkpoint kept is the one
with the lowest validation loss.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine_common.metrics import nrmse_pct
from engine_lstm.artifact import file_sha256

from .features import OUTPUT_KEYS
from .policy import DEFAULT_POLICY, NumpyPolicy, PolicyArchitecture, PolicyArtifact

DEFAULT_TABLE = Path("bags/imitation/imitation_table.npz")
DEFAULTS = dict(epochs=400, batch=512, lr=0.02, lr_drop_period=150, lr_drop_factor=0.5,
                beta1=0.9, beta2=0.99, l2=1.0, window=200, stride=20, warmup=20, seed=0)


@dataclass
class Table:
    x: np.ndarray             # (N, 5) features, physical
    y: np.ndarray             # (N, 3) NMPC commands
    sequence: np.ndarray      # rows of one uninterrupted run on one side of the split
    validation: np.ndarray    # bool
    sha256: str
    settings: dict


def load_table(path: str | Path) -> Table:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no imitation table (make one with "
                                "`engine-mpc collect-imitation`)")
    d = np.load(path, allow_pickle=False)
    missing = [k for k in ("x", "y", "sequence", "validation") if k not in d.files]
    if missing:
        raise ValueError(f"{path}: not an imitation table, missing {missing}")
    settings = json.loads(str(d["settings_json"])) if "settings_json" in d.files else {}
    return Table(d["x"].astype(float), d["y"].astype(float), d["sequence"].astype(int),
                 d["validation"].astype(bool), file_sha256(path), settings)


def open_loop(art: PolicyArtifact, table: Table, rows: np.ndarray):
    """Policy outputs over the recorded features of `rows`, each sequence run from the zero
    state (teacher-forced inputs, the policy's own recurrent state). Returns (outputs, rows)."""
    pol = NumpyPolicy(art)
    idx = np.nonzero(rows)[0]
    out = np.empty((len(idx), 3))
    pos = 0
    for seq in np.unique(table.sequence[idx]):
        r = idx[table.sequence[idx] == seq]
        out[pos:pos + len(r)] = pol.simulate(table.x[r])
        pos += len(r)
    return out, np.concatenate([idx[table.sequence[idx] == s]
                                for s in np.unique(table.sequence[idx])])


def split_nrmse(art: PolicyArtifact, table: Table) -> dict:
    res = {}
    for name, rows in (("train", ~table.validation), ("validation", table.validation)):
        pred, idx = open_loop(art, table, rows)
        err = nrmse_pct(table.y[idx], pred)
        # an output the NMPC held constant over the split (e.g. SOI on its bound) has no range
        # to normalise by: None, not a meaningless huge number
        flat = np.ptp(table.y[idx], axis=0) < 1e-9 * (1.0 + np.abs(table.y[idx]).max(axis=0))
        res[name] = {k: None if flat[i] else float(err[i]) for i, k in enumerate(OUTPUT_KEYS)}
    return res


def train(data: str, out: str, arch: PolicyArchitecture, epochs: int, batch: int, lr: float,
          lr_drop_period: int, lr_drop_factor: float, beta1: float, beta2: float, l2: float,
          window: int, stride: int, warmup: int, seed: int, max_minutes: float = 0.0,
          progress: bool = True, threads: int = 0) -> PolicyArtifact:
    # torch is optional and slow to import: only where a network trains
    import torch
    from engine_lstm.sequence_training import check_warmup, fit_sequences, split_windows, zscore

    from .torch_policy import TorchPolicy

    check_warmup(window, warmup)
    tab = load_table(data)
    tr_mask = ~tab.validation
    x_mean, x_std = zscore(tab.x, tr_mask)
    y_mean, y_std = zscore(tab.y, tr_mask)
    tr, va = split_windows(tr_mask, tab.validation, tab.sequence, window, stride, "table")
    fit = fit_sequences(lambda: TorchPolicy(arch), (tab.x - x_mean) / x_std,
                        (tab.y - y_mean) / y_std, tr, va, window=window, warmup=warmup,
                        epochs=epochs, batch=batch, lr=lr, lr_drop_period=lr_drop_period,
                        lr_drop_factor=lr_drop_factor, beta1=beta1, beta2=beta2, l2=l2,
                        seed=seed, threads=threads, max_minutes=max_minutes,
                        progress=progress, desc="train-imitation")
    settings = dict(epochs=epochs, epochs_run=fit.epochs_run, best_epoch=fit.best_epoch,
                    best_val_loss=fit.best_val_loss, batch=batch, lr=lr,
                    lr_drop_period=lr_drop_period, lr_drop_factor=lr_drop_factor, beta1=beta1,
                    beta2=beta2, l2=l2, window=window, stride=stride, warmup=warmup, seed=seed,
                    train_windows=int(len(tr)), val_windows=int(len(va)),
                    wall_time_s=round(fit.elapsed_s, 1), data=str(data), torch=torch.__version__,
                    history=[list(h) for h in fit.history],
                    collect={k: v for k, v in tab.settings.items() if k != "segments"})
    art = PolicyArtifact(arch, x_mean, x_std, y_mean, y_std, fit.weights, settings, tab.sha256)
    art.metrics = {"nrmse_pct": split_nrmse(art, tab)}
    art.save(out)
    return art


def main(argv: list[str] | None = None) -> int:
    """train the imitation policy (an LSTM clone of the NMPC)"""
    ap = argparse.ArgumentParser(prog="engine-mpc train-imitation", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_TABLE), help="table from collect-imitation")
    ap.add_argument("--out", default=str(DEFAULT_POLICY), help="policy folder to write")
    for k, v in DEFAULTS.items():
        ap.add_argument("--" + k.replace("_", "-"), type=type(v), default=v,
                        help=f"(default {v})")
    ap.add_argument("--n-fc", type=int, default=32)
    ap.add_argument("--n-lstm", type=int, default=32)
    ap.add_argument("--max-minutes", type=float, default=0.0, help="stop after this long (0: no)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (default 1: tiny matrices; 0: torch's default)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        art = train(a.data, a.out, PolicyArchitecture(a.n_fc, a.n_lstm), a.epochs, a.batch, a.lr,
                    a.lr_drop_period, a.lr_drop_factor, a.beta1, a.beta2, a.l2, a.window,
                    a.stride, a.warmup, a.seed, a.max_minutes, not a.no_progress, a.threads)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    v = art.metrics["nrmse_pct"]["validation"]
    f = lambda x: "constant" if x is None else f"{x:.2f} %"  # noqa: E731
    print(f"wrote {a.out} (policy {art.identity}): best epoch {art.training['best_epoch']}, "
          f"{art.training['wall_time_s']} s; validation NRMSE FQ {f(v['fq'])}, "
          f"SOI {f(v['soi'])}, VGT {f(v['vgt'])}")
    return 0
