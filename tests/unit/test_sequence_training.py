"""The sequence-training loop both trainers use: which checkpoint it keeps, when it stops, what
it refuses, and that a seed fixes the run."""
import numpy as np
import pytest
import torch
from torch import nn

from engine_lstm.artifact import Architecture
from engine_lstm.sequence_training import FitResult, fit_sequences, split_windows, zscore
from engine_lstm.torch_model import Level

N_SEQ, SEQ_LEN = 3, 120


class Tiny(nn.Module):
    """One small LSTM level; in eval mode its output is shifted by `val_offset`, so that a test
    can choose which epoch validates best."""

    def __init__(self, val_offset=0.0):
        super().__init__()
        self.net = Level(3, 2, Architecture(n_fc=4, n_lstm=3))
        self.val_offset = val_offset

    def forward(self, x, state=None):
        y, state = self.net(x, state)
        return (y if self.training else y + self.val_offset), state

    def l2(self):
        return sum((w ** 2).sum() for w in self.net.weights_only())

    def export(self):
        return self.net.export()


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((N_SEQ * SEQ_LEN, 3))
    Y = np.column_stack([np.cumsum(X[:, 0]) * 0.1, X[:, 1] * X[:, 2]])
    seq = np.repeat(np.arange(N_SEQ), SEQ_LEN)
    val = seq == N_SEQ - 1
    tr, va = split_windows(~val, val, seq, 30, 10)
    return X, Y, tr, va


def fit(data, make_model=Tiny, **kw):
    X, Y, tr, va = data
    settings = dict(window=30, warmup=5, epochs=4, batch=4, lr=0.01, lr_drop_period=2,
                    lr_drop_factor=0.5, beta1=0.9, beta2=0.99, l2=0.1, seed=0, progress=False)
    return fit_sequences(make_model, X, Y, tr, va, **{**settings, **kw})


def same_weights(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_keeps_the_weights_of_the_epoch_of_least_validation_loss(data):
    offsets = [3.0, 0.0, 2.0, 5.0]      # epoch 1 validates best, whatever training does
    models, snapshots = [], []

    def make():
        models.append(Tiny(val_offset=offsets[0]))
        return models[-1]

    def on_epoch(result):
        snapshots.append(models[0].export())
        if result.epochs_run < len(offsets):
            models[0].val_offset = offsets[result.epochs_run]

    res = fit(data, make_model=make, on_epoch=on_epoch)
    val = [h[2] for h in res.history]
    assert [h[0] for h in res.history] == [0, 1, 2, 3] and res.epochs_run == 4
    assert res.best_epoch == 1 == int(np.argmin(val)) and res.best_val_loss == min(val)
    assert same_weights(res.weights, snapshots[1])
    assert not same_weights(res.weights, snapshots[-1])   # training went on after the best


@pytest.mark.parametrize("how", ["max_minutes", "stop"])
def test_time_limit_or_stop_request_ends_after_the_epoch_and_keeps_the_best(data, how):
    seen = []

    def on_epoch(result):
        assert isinstance(result, FitResult)
        seen.append(result.epochs_run)

    kw = (dict(max_minutes=1e-9) if how == "max_minutes"
          else dict(stop=lambda: len(seen) >= 2))
    res = fit(data, epochs=50, on_epoch=on_epoch, **kw)
    n = 1 if how == "max_minutes" else 2
    assert seen == list(range(1, n + 1)) and res.epochs_run == n
    assert res.weights is not None and 0 <= res.best_epoch < n
    assert res.best_val_loss == min(h[2] for h in res.history)
    assert res.elapsed_s > 0


def test_same_seed_same_run_other_seed_other_run(data):
    a, b, c = fit(data, epochs=2), fit(data, epochs=2), fit(data, epochs=2, seed=1)
    assert a.history == b.history and same_weights(a.weights, b.weights)
    assert a.history != c.history and not same_weights(a.weights, c.weights)


def test_history_records_the_given_fit_term_without_the_penalty(data):
    # a huge L2 weight is trained on, but the train loss recorded is the fit term alone, on the
    # scale of the validation loss
    res = fit(data, epochs=1, l2=1e6, loss=lambda p, t: ((p[..., :1] - t[..., :1]) ** 2).mean())
    _, train_loss, val_loss = res.history[0]
    assert train_loss < 10 * val_loss + 10


def test_refusals_say_why(data):
    X, Y, tr, va = data
    with pytest.raises(ValueError, match="warm-up must be shorter than the window"):
        fit(data, warmup=30)
    with pytest.raises(ValueError, match="no windows"):
        fit_sequences(Tiny, X, Y, tr[:0], va, window=30, warmup=5, epochs=1, batch=4, lr=0.01,
                      lr_drop_period=2, lr_drop_factor=0.5, beta1=0.9, beta2=0.99, l2=0.1,
                      seed=0, progress=False)
    seq = np.repeat(np.arange(N_SEQ), SEQ_LEN)
    with pytest.raises(ValueError, match="table too small for windows of 500 cycles"):
        split_windows(seq < 2, seq == 2, seq, 500, 10, "table")


def test_zscore_uses_the_training_rows_and_keeps_constant_columns_finite():
    a = np.array([[1.0, 7.0], [3.0, 7.0], [100.0, 7.0]])
    mean, std = zscore(a, np.array([True, True, False]))
    assert np.array_equal(mean, [2.0, 7.0]) and np.array_equal(std, [1.0, 1.0])
    assert torch.isfinite(torch.as_tensor((a - mean) / std)).all()
