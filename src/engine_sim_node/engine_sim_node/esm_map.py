"""Steady-state map of the ESM over speed x FQ x SOI x VGT (batch form)."""
from __future__ import annotations

import argparse
import csv
import itertools
import sys
import time

import numpy as np

from .esm import BatchEngineModel, EngineParams

DEFAULT_SPEEDS = (1200.0, 1500.0, 1800.0)
DEFAULT_FQS = (10.0, 20.0, 30.0, 46.0, 60.0, 80.0)
DEFAULT_SOIS = (-2.0, 2.0, 6.0, 11.0)
DEFAULT_VGTS = (70.0, 85.0, 100.0)

COLUMNS = ("speed_rpm", "fq_mg", "soi_cad_atdc", "vgt_pct", "torque_nm", "bsfc_g_per_kwh",
           "brake_efficiency", "p_man_pa", "p_exh_pa", "nox_ppm", "air_lambda", "p_max_pa",
           "ca50_cad_atdc", "t_exh_k", "turbo_speed_rpm", "imep_pa", "fmep_pa", "pmep_pa")
FORMATS = {"speed_rpm": "%6.0f", "fq_mg": "%5.1f", "soi_cad_atdc": "%5.1f", "vgt_pct": "%5.1f",
           "torque_nm": "%7.1f", "bsfc_g_per_kwh": "%6.1f", "brake_efficiency": "%6.3f",
           "p_man_pa": "%8.0f", "p_exh_pa": "%8.0f", "nox_ppm": "%7.1f", "air_lambda": "%5.2f",
           "p_max_pa": "%9.0f", "ca50_cad_atdc": "%5.1f", "t_exh_k": "%6.1f",
           "turbo_speed_rpm": "%7.0f", "imep_pa": "%8.0f", "fmep_pa": "%7.0f", "pmep_pa": "%7.0f"}


def steady_map(speeds=DEFAULT_SPEEDS, fqs=DEFAULT_FQS, sois=DEFAULT_SOIS, vgts=DEFAULT_VGTS,
               params: EngineParams | None = None) -> dict:
    """Steady-state table: dict column -> (N,) array over the full grid (speed-major order)."""
    grid = np.array(list(itertools.product(speeds, fqs, sois, vgts)), dtype=float)
    m = BatchEngineModel(grid.shape[0], params=params)
    out, _, converged = m.steady_state_with_state(grid[:, 1], grid[:, 2], grid[:, 3], grid[:, 0])
    d = out.to_dict()
    table = {c: np.asarray(d[c], dtype=float) for c in COLUMNS}
    table["nox_ppm"] = np.asarray(d["nox_cyl_ppm"], dtype=float)  # settled sensor = engine-out
    table["converged"] = converged.astype(bool)
    return table


def format_table(table: dict) -> str:
    lines = [" ".join(c for c in COLUMNS)]
    n = len(table["speed_rpm"])
    for i in range(n):
        lines.append(" ".join(FORMATS[c] % table[c][i] for c in COLUMNS))
    return "\n".join(lines)


def write_csv(table: dict, path: str) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(COLUMNS) + ["converged"])
        for i in range(len(table["speed_rpm"])):
            w.writerow([repr(float(table[c][i])) for c in COLUMNS] + [int(table["converged"][i])])


def _floats(s: str):
    return tuple(float(x) for x in s.split(",") if x.strip())


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="engine-mpc esm-map",
        description="Print (and optionally write as CSV) the ESM steady-state map over a grid "
                    "speed x FQ x SOI x VGT: torque, BSFC, efficiency, P_man, NOx, lambda, ...")
    ap.add_argument("--speeds", type=_floats, default=DEFAULT_SPEEDS,
                    help="comma-separated speeds [rpm] (default 1200,1500,1800)")
    ap.add_argument("--fq", type=_floats, default=DEFAULT_FQS,
                    help="comma-separated main FQ [mg/cycle/cyl] (default 10,20,30,46,60,80)")
    ap.add_argument("--soi", type=_floats, default=DEFAULT_SOIS,
                    help="comma-separated main SOI [CAD aTDC] (default -2,2,6,11)")
    ap.add_argument("--vgt", type=_floats, default=DEFAULT_VGTS,
                    help="comma-separated VGT rate [%%], 100 = vanes closed (default 70,85,100)")
    ap.add_argument("--csv", metavar="FILE", default=None, help="also write the table to FILE as CSV")
    ap.add_argument("--quiet", action="store_true", help="do not print the table")
    return ap


def main(argv=None) -> int:
    """steady-state map of the engine simulation model"""
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    table = steady_map(args.speeds, args.fq, args.soi, args.vgt)
    dt = time.perf_counter() - t0
    if not args.quiet:
        print(format_table(table))
    if args.csv:
        write_csv(table, args.csv)
    n = len(table["speed_rpm"])
    nc = int(np.sum(~table["converged"]))
    print(f"{n} steady-state points in {dt:.1f} s" + (f", {nc} NOT converged" if nc else ""),
          file=sys.stderr)
    return 0 if nc == 0 else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
