"""The LSTM state estimator's core: initialisation, propagation, gaps, resets, NaN, bias."""
import math

import numpy as np

from helpers import random_artifact
from nmpc_node.estimator import LstmEstimator
from engine_lstm.numpy_model import NumpyLstm

U0 = (46.0, 2.0, 85.0)


def estimator(alpha=0.5):
    art, _ = random_artifact(11, gain=1.0)
    return LstmEstimator(NumpyLstm(art), alpha), NumpyLstm(art)


def test_first_measurement_initialises_at_the_steady_state():
    est, m = estimator()
    e = est.update(0, U0, 1500.0, (250.0, 2e5, 300.0))
    x_ss, y_ss = m.steady_state(np.array(U0))
    assert e.initialized and "steady state" in e.reason
    assert np.allclose(e.x, x_ss) and np.allclose(e.y_pred, y_ss)


def test_propagates_with_the_applied_inputs():
    est, m = estimator()
    e0 = est.update(0, U0, 1500.0, (250.0, 2e5, 300.0))
    u1 = (60.0, 5.0, 90.0)
    e1 = est.update(1, u1, 1500.0, (260.0, 2e5, 300.0))
    x1, y1 = m.step(e0.x, np.array(u1))
    assert not e1.initialized and np.array_equal(e1.x, x1) and np.array_equal(e1.y_pred, y1)


def test_gap_and_reset_reinitialise():
    est, _ = estimator()
    for k in range(3):
        est.update(k, U0, 1500.0, (250.0, 2e5, 300.0))
    e = est.update(7, U0, 1500.0, (250.0, 2e5, 300.0))
    assert e.initialized and "gap" in e.reason
    e = est.update(0, U0, 1500.0, (250.0, 2e5, 300.0))
    assert e.initialized and "reset" in e.reason
    assert est.initializations == 3


def test_nan_input_is_refused_and_state_held():
    est, _ = estimator()
    e0 = est.update(0, U0, 1500.0, (250.0, 2e5, 300.0))
    e1 = est.update(1, (math.nan, 2.0, 85.0), 1500.0, (250.0, 2e5, 300.0))
    assert e1.refused and np.array_equal(e1.x, e0.x) and np.all(np.isfinite(e1.x))
    e2 = est.update(2, U0, 1500.0, (250.0, 2e5, 300.0))
    assert not e2.refused and not e2.initialized and np.all(np.isfinite(e2.x))


def test_nan_output_holds_the_bias_but_propagates():
    est, m = estimator()
    est.update(0, U0, 1500.0, (250.0, 2e5, 300.0))
    b = est.bias.copy()
    e = est.update(1, U0, 1500.0, (math.nan, 2e5, 300.0))
    assert e.refused and np.array_equal(e.bias, b) and np.all(np.isfinite(e.x))


def test_bias_filter_converges_to_a_constant_offset():
    est, m = estimator(alpha=0.8)
    x, y = m.steady_state(np.array(U0))
    offset = np.array([10.0, -3000.0, 25.0])
    for k in range(200):
        e = est.update(k, U0, 1500.0, y + offset)
    assert np.allclose(e.bias, offset, rtol=1e-6)
