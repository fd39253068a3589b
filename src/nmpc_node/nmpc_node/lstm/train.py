"""`engine-mpc train-model`: train the two-level LSTM on an ESM data set and write an artifact."""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .artifact import Architecture, Artifact
from .data import load_dataset, windows

DEFAULTS = dict(epochs=500, batch=512, lr=1e-3, lr_drop_period=150, lr_drop_factor=0.5,
                beta1=0.9, beta2=0.99, l2=0.1, window=200, stride=50, warmup=50, seed=0)


def train(data_path: str, out: str, arch: Architecture, epochs: int, batch: int, lr: float,
          lr_drop_period: int, lr_drop_factor: float, beta1: float, beta2: float, l2: float,
          window: int, stride: int, warmup: int, seed: int, max_minutes: float = 0.0,
          progress: bool = True, threads: int = 0, checkpoint_every: int = 0) -> Artifact:
    import torch
    from tqdm import tqdm

    from .torch_model import TwoLevelLstm

    if warmup >= window:
        raise ValueError("the warm-up must be shorter than the window")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    if threads:
        torch.set_num_threads(threads)
    ds = load_dataset(data_path)
    U, Y = ds.inputs(arch.speed_input), ds.y
    train_mask, val_mask = ds.split()
    u_mean, u_std = U[train_mask].mean(0), U[train_mask].std(0)
    y_mean, y_std = Y[train_mask].mean(0), Y[train_mask].std(0)
    u_std[u_std == 0] = 1.0
    y_std[y_std == 0] = 1.0
    Un = torch.tensor((U - u_mean) / u_std, dtype=torch.float32)
    Yn = torch.tensor((Y - y_mean) / y_std, dtype=torch.float32)
    tr = windows(train_mask, ds.segment, window, stride)
    va = windows(val_mask, ds.segment, window, stride)
    if len(tr) == 0 or len(va) == 0:
        raise ValueError(f"data set too small for windows of {window} cycles "
                         f"({len(tr)} train, {len(va)} validation windows)")
    offs = torch.arange(window)

    def gather(starts):
        ix = torch.as_tensor(starts)[:, None] + offs[None, :]
        return Un[ix], Yn[ix]

    Uva, Yva = gather(va)
    model = TwoLevelLstm(arch)
    opt = torch.optim.Adam(model.parameters(), lr=lr, betas=(beta1, beta2))
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=lr_drop_period, gamma=lr_drop_factor)

    def losses(un, yn):
        pred, _ = model(un)
        err = (pred[:, warmup:] - yn[:, warmup:]) ** 2
        return err[..., :2].mean(), err[..., 2:].mean()

    best = (math.inf, None, -1)
    history = []
    t0 = time.monotonic()
    stop = []
    # Ctrl-C / SIGTERM end training after the current epoch and still write the best checkpoint
    old = {sig: signal.signal(sig, lambda *_: stop.append(True))
           for sig in (signal.SIGINT, signal.SIGTERM)}

    def artifact(elapsed: float) -> Artifact:
        settings = dict(epochs=epochs, epochs_run=len(history), best_epoch=best[2], batch=batch,
                        lr=lr, lr_drop_period=lr_drop_period, lr_drop_factor=lr_drop_factor,
                        beta1=beta1, beta2=beta2, l2=l2, window=window, stride=stride,
                        warmup=warmup, seed=seed, train_windows=int(len(tr)),
                        val_windows=int(len(va)), wall_time_s=round(elapsed, 1),
                        data=str(data_path), torch=torch.__version__,
                        history=[list(h) for h in history],
                        datagen={k: v for k, v in ds.settings.items() if k != "params"})
        return Artifact(arch, u_mean, u_std, y_mean, y_std, best[1], settings, ds.sha256)

    bar = tqdm(range(epochs), desc="train-model", disable=not progress, file=sys.stderr)
    for epoch in bar:
        model.train()
        order = rng.permutation(len(tr))
        tl = []
        for i in range(0, len(order), batch):
            ub, yb = gather(tr[order[i:i + batch]])
            la, lb = losses(ub, yb)
            m = len(ub)
            # the paper's J: MSE + lambda/(2m) * sum ||W||^2 (weights only, m = mini-batch size)
            loss = la + lb + l2 / (2 * m) * model.l2()
            opt.zero_grad()
            loss.backward()
            opt.step()
            tl.append((la + lb).item())
        sched.step()
        model.eval()
        with torch.no_grad():
            va_a, va_b = losses(Uva, Yva)
        vl = (va_a + va_b).item()
        history.append((epoch, float(np.mean(tl)), vl))
        if vl < best[0]:
            best = (vl, model.export(), epoch)
        bar.set_postfix(train=f"{np.mean(tl):.4f}", val=f"{vl:.4f}", best=best[2])
        if checkpoint_every and (epoch + 1) % checkpoint_every == 0:
            artifact(time.monotonic() - t0).save(out)   # a usable model while training goes on
        if stop or (max_minutes and time.monotonic() - t0 > 60 * max_minutes):
            break
    for sig, handler in old.items():
        signal.signal(sig, handler)
    art = artifact(time.monotonic() - t0)
    # validation-split NRMSE of the kept checkpoint, computed with the numpy form
    from .evaluate import validation_nrmse
    art.metrics = {"validation": validation_nrmse(art, ds, warmup)}
    art.save(out)
    return art


def main(argv: list[str] | None = None) -> int:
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
