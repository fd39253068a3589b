"""Metrics, defined once (docs/design.md, "Metrics"), used by evaluation, comparison and tests.

Every summary of a closed-loop run, from a bag, from what a monitor heard or from a loop of the
pure cores, is `closed_loop_summary`: one set of keys, one p99 rule."""
from __future__ import annotations

import numpy as np

from .limits import NOX_LIMIT_PPM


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


# -- closed-loop comparison; cycles 1..N (0 is the initial steady state), one value per cycle --

def cumulative_nox_ppm(nox_ppm) -> float:
    return float(np.sum(np.asarray(nox_ppm, float)))


def cumulative_fq_g(fq_mg) -> float:
    """Main injection per cylinder per cycle, summed, in g."""
    return float(np.sum(np.asarray(fq_mg, float)) / 1000.0)


def nearest_rank(sorted_values: np.ndarray, q: float) -> float:
    """The q-quantile (0 < q <= 1) of ascending values by the nearest-rank rule."""
    n = sorted_values.size
    return float(sorted_values[min(n - 1, int(np.ceil(q * n)) - 1)])


def exec_time_ms(solve_time_ms) -> dict:
    """Controller compute per cycle: mean, p99 (nearest rank) and max [ms]; NaN when none."""
    t = np.sort(np.asarray(solve_time_ms, float))
    if t.size == 0:
        return {"mean": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"mean": float(t.mean()), "p99": nearest_rank(t, 0.99), "max": float(t[-1])}


def above_limit_pct(nox_ppm, limit_ppm: float) -> float:
    """Share of cycles [%] whose NOx is above the soft limit."""
    nox = np.asarray(nox_ppm, float)
    return float(100.0 * np.mean(nox > limit_ppm)) if nox.size else float("nan")


def closed_loop_summary(torque_nm, torque_ref_nm, nox_ppm, fq_mg, solve_time_ms) -> dict:
    """The paper's table row (Table "Proposed MPC and Imitative MPC results") for one run."""
    nox = np.asarray(nox_ppm, float)
    fq = np.asarray(fq_mg, float)
    ex = exec_time_ms(solve_time_ms)
    return {"cycles": int(nox.size),
            "cum_nox_ppm": cumulative_nox_ppm(nox), "avg_nox_ppm": float(nox.mean()),
            "load_error_pct": load_error_pct(torque_nm, torque_ref_nm),
            "max_nox_ppm": float(nox.max()) if nox.size else float("nan"),
            "above_limit_pct": above_limit_pct(nox, NOX_LIMIT_PPM),
            "cum_fq_g": cumulative_fq_g(fq), "avg_fq_mg": float(fq.mean()),
            "exec_mean_ms": ex["mean"], "exec_p99_ms": ex["p99"], "exec_max_ms": ex["max"]}


def run_summary(measurements: dict, references: dict, statuses: dict,
                cycles: int | None = None) -> dict:
    """`closed_loop_summary` of messages by cycle (EngineMeasurement, TorqueReference,
    ControllerStatus): cycles 1..N, N the last cycle with both a measurement and a reference
    unless given."""
    n = cycles if cycles is not None else max(
        (k for k in measurements if k in references), default=0)
    ks = range(1, n + 1)
    lost = [k for k in ks if k not in measurements or k not in references]
    if lost:
        raise ValueError(f"cycles {lost[:10]} of 1..{n} lack a measurement or a reference")
    m = [measurements[k] for k in ks]
    return closed_loop_summary([x.torque_nm for x in m], [references[k].torque_ref_nm for k in ks],
                               [x.nox_ppm for x in m], [x.fq_mg for x in m],
                               [statuses[k].solve_time_ms for k in ks if k in statuses])


def change_vs_benchmark(row: dict, bm: dict) -> dict:
    """The paper's improvement table: NOx and FQ in % of BM, load error in points (BM - X)."""
    return {"nox_pct": change_vs_benchmark_pct(row["cum_nox_ppm"], bm["cum_nox_ppm"]),
            "fq_pct": change_vs_benchmark_pct(row["cum_fq_g"], bm["cum_fq_g"]),
            "load_error_points": load_error_change_points(row["load_error_pct"],
                                                          bm["load_error_pct"])}
