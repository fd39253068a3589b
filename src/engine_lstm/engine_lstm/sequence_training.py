"""The sequence-training loop shared by the engine model's trainer (`engine-mpc train-model`) and
the imitation policy's (`engine-mpc train-imitation`): the paper trains both networks the same way
(Adam, step-decayed learning rate, mini-batches of fixed-length windows, L2 on the weights, the
checkpoint of least validation loss kept), so there is one loop and each trainer supplies its
data, model and loss.

The model given to `fit_sequences` maps a batch (B, T, n_in) to `(prediction (B, T, n_out),
state)` and has `l2()` (sum of the squared weights the penalty acts on) and `export()` (the
weights to keep, as plain arrays).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch
from engine_common.progress import bar as progress_bar

from .data import windows


def check_warmup(window: int, warmup: int) -> None:
    """Refuse a warm-up that leaves no step of the window to fit."""
    if warmup >= window:
        raise ValueError("the warm-up must be shorter than the window")


def zscore(a: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the rows in `mask` (the training rows only, so that the
    validation rows stay unseen). A constant column gets a deviation of 1 so that it normalises
    to zero instead of dividing by zero."""
    mean, std = a[mask].mean(0), a[mask].std(0)
    std[std == 0] = 1.0
    return mean, std


def split_windows(train_mask: np.ndarray, val_mask: np.ndarray, sequence: np.ndarray,
                  window: int, stride: int, what: str = "data set"
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Start rows of the training and validation windows; a ValueError naming `what` when either
    side has none (too little data for the window)."""
    tr = windows(train_mask, sequence, window, stride)
    va = windows(val_mask, sequence, window, stride)
    if len(tr) == 0 or len(va) == 0:
        raise ValueError(f"{what} too small for windows of {window} cycles "
                         f"({len(tr)} train, {len(va)} validation windows)")
    return tr, va


def mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return ((pred - target) ** 2).mean()


@dataclass
class FitResult:
    """What training kept. Filled in epoch by epoch, so that `on_epoch` sees the run so far."""
    weights: Any = None            # model.export() at best_epoch; None until an epoch is finite
    best_epoch: int = -1
    best_val_loss: float = math.inf
    history: list[tuple[int, float, float]] = field(default_factory=list)  # epoch, train, val
    elapsed_s: float = 0.0

    @property
    def epochs_run(self) -> int:
        return len(self.history)


def fit_sequences(make_model: Callable[[], torch.nn.Module], X: np.ndarray, Y: np.ndarray,
                  train_starts: np.ndarray, val_starts: np.ndarray, *, window: int, warmup: int,
                  epochs: int, batch: int, lr: float, lr_drop_period: int,
                  lr_drop_factor: float, beta1: float, beta2: float, l2: float, seed: int,
                  threads: int = 0, max_minutes: float = 0.0,
                  loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] = mse,
                  progress: bool = True, desc: str = "train",
                  on_epoch: Callable[[FitResult], None] | None = None,
                  stop: Callable[[], bool] | None = None) -> FitResult:
    """Train `make_model()` on windows of `window` rows of the normalised inputs `X` (N, n_in)
    and targets `Y` (N, n_out) that start at `train_starts`; validate every epoch on the windows
    at `val_starts`; return the weights of the epoch of least validation loss.

    `loss(pred, target)` is the fit term, given the steps after the first `warmup` of each
    window (those only bring the recurrent state from zero to the data). Training minimises the
    paper's J = loss + l2 / (2 m) * model.l2(), m the mini-batch size; the history records the
    fit term alone, so that it compares with the validation loss.

    `on_epoch(result)` runs after every epoch (e.g. to write the best model so far). Training
    ends after the epoch in which `stop()` turns true or `max_minutes` (0: no limit) ran out, and
    the best epoch so far is still returned.
    """
    check_warmup(window, warmup)
    train_starts, val_starts = np.asarray(train_starts), np.asarray(val_starts)
    if len(train_starts) == 0 or len(val_starts) == 0:
        raise ValueError(f"no windows to train on ({len(train_starts)} train, "
                         f"{len(val_starts)} validation windows)")
    # the seed goes before the model is made: it draws the initial weights; the permutations
    # come from their own generator, so the two streams do not depend on each other
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    if threads:
        torch.set_num_threads(threads)
    Xt = torch.as_tensor(X, dtype=torch.float32)
    Yt = torch.as_tensor(Y, dtype=torch.float32)
    offs = torch.arange(window)

    def gather(starts):
        ix = torch.as_tensor(starts)[:, None] + offs[None, :]
        return Xt[ix], Yt[ix]

    def fit_term(xb, yb):
        pred, _ = model(xb)
        return loss(pred[:, warmup:], yb[:, warmup:])

    Xva, Yva = gather(val_starts)
    model = make_model()
    opt = torch.optim.Adam(model.parameters(), lr=lr, betas=(beta1, beta2))
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=lr_drop_period, gamma=lr_drop_factor)
    result = FitResult()
    t0 = time.monotonic()
    bar = progress_bar(range(epochs), desc=desc, disable=not progress)
    for epoch in bar:
        model.train()
        order = rng.permutation(len(train_starts))
        tl = []
        for i in range(0, len(order), batch):
            xb, yb = gather(train_starts[order[i:i + batch]])
            fit = fit_term(xb, yb)
            m = len(xb)
            # the paper's J: MSE + lambda/(2m) sum ||W||^2 (weights only, m = mini-batch size)
            objective = fit + l2 / (2 * m) * model.l2()
            opt.zero_grad()
            objective.backward()
            opt.step()
            tl.append(fit.item())
        sched.step()
        model.eval()
        with torch.no_grad():
            vl = fit_term(Xva, Yva).item()
        result.history.append((epoch, float(np.mean(tl)), vl))
        if vl < result.best_val_loss:
            result.weights, result.best_epoch, result.best_val_loss = model.export(), epoch, vl
        bar.set_postfix(train=f"{np.mean(tl):.4f}", val=f"{vl:.4f}", best=result.best_epoch)
        result.elapsed_s = time.monotonic() - t0
        if on_epoch is not None:
            on_epoch(result)
        if (stop is not None and stop()) or (
                max_minutes and time.monotonic() - t0 > 60 * max_minutes):
            break
    result.elapsed_s = time.monotonic() - t0
    return result
