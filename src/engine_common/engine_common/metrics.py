"""Metrics, defined once (DESIGN "Metrics"), used by evaluation, comparison and tests."""
from __future__ import annotations

import numpy as np


def rmse(y_true, y_pred) -> np.ndarray:
    y_true, y_pred = np.asarray(y_true, float), np.asarray(y_pred, float)
    return np.sqrt(np.mean((y_pred - y_true) ** 2, axis=0))


def nrmse_pct(y_true, y_pred) -> np.ndarray:
    """NRMSE [%] = 100 * RMSE / (max - min of the true signal), per column."""
    y_true = np.asarray(y_true, float)
    span = y_true.max(axis=0) - y_true.min(axis=0)
    return 100.0 * rmse(y_true, y_pred) / np.where(span > 0, span, np.nan)


def load_error_pct(torque_nm, torque_ref_nm) -> float:
    """100 * sum |T_out - T_ref| / sum T_ref."""
    t, r = np.asarray(torque_nm, float), np.asarray(torque_ref_nm, float)
    return float(100.0 * np.abs(t - r).sum() / r.sum())


def change_vs_benchmark_pct(x, x_bm) -> float:
    """100 * (X - X_BM) / X_BM (NOx, FQ)."""
    return float(100.0 * (x - x_bm) / x_bm)


def load_error_change_points(load_err_pct, load_err_bm_pct) -> float:
    """Load error change in percentage points, BM - X, as the paper's table gives it."""
    return float(load_err_bm_pct - load_err_pct)
