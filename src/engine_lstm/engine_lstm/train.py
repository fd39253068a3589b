"""`engine-mpc train-model`: train the two-level LSTM on an ESM data set and write an artifact."""
from __future__ import annotations

import argparse
import signal
import sys

from .artifact import Architecture, Artifact
from .data import load_dataset
from .evaluate import validation_nrmse

DEFAULTS = dict(epochs=500, batch=512, lr=1e-3, lr_drop_period=150, lr_drop_factor=0.5,
                beta1=0.9, beta2=0.99, l2=0.1, window=200, stride=50, warmup=50, seed=0)


def train(data_path: str, out: str, arch: Architecture, epochs: int, batch: int, lr: float,
          lr_drop_period: int, lr_drop_factor: float, beta1: float, beta2: float, l2: float,
          window: int, stride: int, warmup: int, seed: int, max_minutes: float = 0.0,
          progress: bool = True, threads: int = 0, checkpoint_every: int = 0) -> Artifact:
    # torch is optional and slow to import: only where a network trains
    import torch

    from .sequence_training import FitResult, check_warmup, fit_sequences, split_windows, zscore
    from .torch_model import TwoLevelLstm

    check_warmup(window, warmup)
    ds = load_dataset(data_path)
    U, Y = ds.inputs(arch.speed_input), ds.y
    train_mask, val_mask = ds.split()
    u_mean, u_std = zscore(U, train_mask)
    y_mean, y_std = zscore(Y, train_mask)
    tr, va = split_windows(train_mask, val_mask, ds.segment, window, stride, "data set")

    def loss(pred, target):
        err = (pred - target) ** 2
        # one mean per network: NOx (network b, one output) weighs as much as torque and p_man
        # (network a) together, and as b's inputs are detached each network fits its own MSE
        return err[..., :2].mean() + err[..., 2:].mean()

    def artifact(fit: FitResult) -> Artifact:
        settings = dict(epochs=epochs, epochs_run=fit.epochs_run, best_epoch=fit.best_epoch,
                        batch=batch, lr=lr, lr_drop_period=lr_drop_period,
                        lr_drop_factor=lr_drop_factor, beta1=beta1, beta2=beta2, l2=l2,
                        window=window, stride=stride, warmup=warmup, seed=seed,
                        train_windows=int(len(tr)), val_windows=int(len(va)),
                        wall_time_s=round(fit.elapsed_s, 1), data=str(data_path),
                        torch=torch.__version__, history=[list(h) for h in fit.history],
                        datagen={k: v for k, v in ds.settings.items() if k != "params"})
        return Artifact(arch, u_mean, u_std, y_mean, y_std, fit.weights, settings, ds.sha256)

    def checkpoint(fit: FitResult) -> None:
        if checkpoint_every and fit.epochs_run % checkpoint_every == 0:
            artifact(fit).save(out)   # a usable model while training goes on

    stop = []
    # Ctrl-C / SIGTERM end training after the current epoch and still write the best checkpoint
    old = {sig: signal.signal(sig, lambda *_: stop.append(True))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        fit = fit_sequences(lambda: TwoLevelLstm(arch), (U - u_mean) / u_std,
                            (Y - y_mean) / y_std, tr, va, window=window, warmup=warmup,
                            epochs=epochs, batch=batch, lr=lr, lr_drop_period=lr_drop_period,
                            lr_drop_factor=lr_drop_factor, beta1=beta1, beta2=beta2, l2=l2,
                            seed=seed, threads=threads, max_minutes=max_minutes, loss=loss,
                            progress=progress, desc="train-model", on_epoch=checkpoint,
                            stop=lambda: bool(stop))
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    art = artifact(fit)
    # validation-split NRMSE of the kept checkpoint, computed with the numpy form
    art.metrics = {"validation": validation_nrmse(art, ds, warmup)}
    art.save(out)
    return art


def main(argv: list[str] | None = None) -> int:
    """train the two-level LSTM engine model"""
    ap = argparse.ArgumentParser(prog="engine-mpc train-model", description=__doc__)
    ap.add_argument("--data", required=True, help="data set from `engine-mpc datagen` (.npz)")
    ap.add_argument("--out", required=True, help="artifact folder to write")
    for k, v in DEFAULTS.items():
        ap.add_argument("--" + k.replace("_", "-"), type=type(v), default=v,
                        help=f"(default {v})")
    ap.add_argument("--n-fc", type=int, default=26)
    ap.add_argument("--n-lstm", type=int, default=26)
    ap.add_argument("--speed-input", action="store_true", help="engine speed as a 4th input")
    ap.add_argument("--relu-output", action="store_true", help="ReLU on the output layers")
    ap.add_argument("--max-minutes", type=float, default=0.0, help="stop after this long (0: no)")
    # one thread: the matrices are tiny (26 units), and a second thread's synchronisation costs
    # more than it gains: 10-20x slower when the other core is busy
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--checkpoint-every", type=int, default=10,
                    help="write the best model so far every N epochs (0: only at the end)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    arch = Architecture(a.n_fc, a.n_lstm, a.speed_input, a.relu_output)
    try:
        art = train(a.data, a.out, arch, a.epochs, a.batch, a.lr, a.lr_drop_period,
                    a.lr_drop_factor, a.beta1, a.beta2, a.l2, a.window, a.stride, a.warmup,
                    a.seed, a.max_minutes, not a.no_progress, a.threads, a.checkpoint_every)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    v = art.metrics["validation"]
    print(f"wrote {a.out}: best epoch {art.training['best_epoch']}, "
          f"{art.training['wall_time_s']} s; validation NRMSE NOx {v['nox']:.2f} %, "
          f"P_man {v['p_man']:.2f} %, T_out {v['torque']:.2f} %")
    return 0
