"""Training-data generation from the ESM with APRBS excitation (paper: 100,000 cycles, first 80 %
train, last 20 % validation).

The data set is made of independent segments run together in one BatchEngineModel (one engine per
segment). Each segment starts at the steady state of its own first (random) input and is then
driven by an amplitude-modulated pseudo-random binary sequence (APRBS): every input is held for a
log-uniform random number of cycles in [hold_min, hold_max] and jumps to a level drawn uniformly
from its actuator range, independently of the other inputs. Rows are ordered segment by segment, so
the first 80 % of rows are the first 80 % of segments.

With a speed range (`--speed-range LO HI`) the dynamometer speed of each segment follows its own
schedule: held levels (log-uniform hold lengths) joined by ramps at a rate drawn per ramp from
`--speed-rate` [rpm/s], the rates a dynamometer can follow (it cannot step). The speed draws come
from a generator of their own, so the FQ/SOI/VGT sequences of a seed are the same with and without
a schedule.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from engine_common.limits import FQ_MG, SOI_CAD_ATDC, SPEED_RPM, VGT_PCT
from engine_common.progress import bar as progress_bar

from .esm import BatchEngineModel, EngineParams, OUTPUT_NAMES

DATAGEN_VERSION = "1.0"   # the file format; a speed schedule adds settings["speed_schedule"]
INPUT_NAMES = ("fq_mg", "soi_cad_atdc", "vgt_pct")
Y_NAMES = ("torque_nm", "p_man_pa", "nox_ppm")
EXTRA_NAMES = tuple(k for k in OUTPUT_NAMES
                    if k not in Y_NAMES and k not in INPUT_NAMES and k != "speed_rpm")
RANGES = (FQ_MG, SOI_CAD_ATDC, VGT_PCT)


def aprbs(n_cycles: int, rng: np.random.Generator, lo: float, hi: float, hold_min: int = 2,
          hold_max: int = 50):
    """One APRBS channel: (values (n,), hold lengths list). Hold lengths are log-uniform integers
    in [hold_min, hold_max]; the last hold is cut at n_cycles."""
    vals = np.empty(n_cycles)
    holds = []
    k = 0
    lmin, lmax = math.log(hold_min), math.log(hold_max + 1)
    while k < n_cycles:
        h = int(math.floor(math.exp(rng.uniform(lmin, lmax))))
        h = min(max(h, hold_min), hold_max)
        level = rng.uniform(lo, hi)
        e = min(n_cycles, k + h)
        vals[k:e] = level
        holds.append(e - k)
        k = e
    return vals, holds


def aprbs_inputs(n_cycles: int, rng: np.random.Generator, hold_min: int = 2, hold_max: int = 50):
    """(n_cycles, 3) inputs [fq_mg, soi_cad_atdc, vgt_pct], each channel independent."""
    cols = [aprbs(n_cycles, rng, r.lo, r.hi, hold_min, hold_max)[0] for r in RANGES]
    return np.stack(cols, axis=1)


def speed_schedule(n_cycles: int, rng: np.random.Generator, lo: float, hi: float,
                   hold_min: int = 50, hold_max: int = 400, rate_min: float = 50.0,
                   rate_max: float = 400.0) -> np.ndarray:
    """(n_cycles,) dynamometer speed [rpm]: a level uniform in [lo, hi] held for a log-uniform
    number of cycles in [hold_min, hold_max], then a ramp to the next level at a rate uniform in
    [rate_min, rate_max] rpm/s. A cycle lasts 120/n s (4 strokes), so a ramp's step per cycle
    shrinks as the speed falls, as a dynamometer's does."""
    if not (SPEED_RPM.lo <= lo < hi <= SPEED_RPM.hi):
        raise ValueError(f"speed range {lo:g}-{hi:g} rpm must lie inside "
                         f"{SPEED_RPM.lo:g}-{SPEED_RPM.hi:g} rpm with lo < hi")
    if not (0 < rate_min <= rate_max) or not (1 <= hold_min <= hold_max):
        raise ValueError("speed rates must be 0 < min <= max and holds 1 <= min <= max")
    out = np.empty(n_cycles)
    k, n = 0, rng.uniform(lo, hi)
    lmin, lmax = math.log(hold_min), math.log(hold_max + 1)
    while k < n_cycles:
        h = min(max(int(math.floor(math.exp(rng.uniform(lmin, lmax)))), hold_min), hold_max)
        e = min(n_cycles, k + h)
        out[k:e] = n
        k = e
        target, rate = rng.uniform(lo, hi), rng.uniform(rate_min, rate_max)
        while k < n_cycles and n != target:
            step = rate * 120.0 / n          # rpm per cycle at this speed
            n = min(n + step, target) if target > n else max(n - step, target)
            out[k] = n
            k += 1
    return out


def segment_lengths(cycles: int, segment_cycles: int):
    n_seg = max(1, int(math.ceil(cycles / segment_cycles)))
    lens = [segment_cycles] * (n_seg - 1) + [cycles - segment_cycles * (n_seg - 1)]
    return lens


def generate(cycles: int = 100_000, seed: int = 0, speed_rpm: float = 1500.0,
             segment_cycles: int = 2500, noise: bool = False, params: EngineParams | None = None,
             hold_min: int = 2, hold_max: int = 50, progress: bool = False,
             speed_range: tuple[float, float] | None = None,
             speed_hold: tuple[int, int] = (50, 400),
             speed_rate: tuple[float, float] = (50.0, 400.0)) -> dict:
    """Generate the data set in memory; returns the dict that main() saves as .npz. With
    speed_range, each segment's speed follows speed_schedule() instead of speed_rpm."""
    if cycles < 1 or segment_cycles < 1:
        raise ValueError("cycles and segment_cycles must be >= 1")
    lens = segment_lengths(cycles, segment_cycles)
    n_seg = len(lens)
    lmax = max(lens)
    rng = np.random.default_rng(seed)
    seg_inputs = [aprbs_inputs(lmax, rng, hold_min, hold_max) for _ in range(n_seg)]
    u_all = np.stack(seg_inputs, axis=0)  # (n_seg, lmax, 3)
    model = BatchEngineModel(n_seg, params=params, noise=noise,
                             seed=None if seed is None else seed + 1_000_003)
    if speed_range is None:
        n_all = np.full((n_seg, lmax), float(speed_rpm))
    else:
        # a generator of its own (seed, 1): the actuator sequences do not depend on the schedule
        srng = np.random.default_rng([0 if seed is None else seed, 1])
        n_all = np.stack([speed_schedule(lmax, srng, *speed_range, *speed_hold, *speed_rate)
                          for _ in range(n_seg)])
    model.reset(u_all[:, 0, 0], u_all[:, 0, 1], u_all[:, 0, 2], n_all[:, 0])
    y = np.empty((n_seg, lmax, len(Y_NAMES)))
    extra = np.empty((n_seg, lmax, len(EXTRA_NAMES)))
    it = range(lmax)
    bar = None
    if progress:
        try:
            bar = progress_bar(total=lmax * n_seg, unit="cyc", unit_scale=True, desc="datagen",
                               mininterval=0.5)
        except ImportError:  # pragma: no cover
            bar = None
    for k in it:
        o = model.step(u_all[:, k, 0], u_all[:, k, 1], u_all[:, k, 2], n_all[:, k])
        for j, name in enumerate(Y_NAMES):
            y[:, k, j] = getattr(o, name)
        for j, name in enumerate(EXTRA_NAMES):
            extra[:, k, j] = getattr(o, name)
        if bar is not None:
            bar.update(n_seg)
    if bar is not None:
        bar.close()
    rows_u, rows_y, rows_x, rows_seg, rows_cyc, rows_n = [], [], [], [], [], []
    for s, L in enumerate(lens):
        rows_n.append(n_all[s, :L])
        rows_u.append(u_all[s, :L])
        rows_y.append(y[s, :L])
        rows_x.append(extra[s, :L])
        rows_seg.append(np.full(L, s, dtype=np.int32))
        rows_cyc.append(np.arange(L, dtype=np.int32))
    settings = dict(version=DATAGEN_VERSION, cycles=int(cycles), seed=seed, speed_rpm=float(speed_rpm),
                    segment_cycles=int(segment_cycles), n_segments=n_seg, noise=bool(noise),
                    hold_min=int(hold_min), hold_max=int(hold_max),
                    input_ranges={n: [r.lo, r.hi] for n, r in zip(INPUT_NAMES, RANGES)},
                    split="first 80 % of rows (= first 80 % of segments) train, last 20 % validation",
                    params=(params or EngineParams()).to_dict())
    if speed_range is not None:
        settings["speed_schedule"] = dict(range_rpm=[float(v) for v in speed_range],
                                          hold_cycles=[int(v) for v in speed_hold],
                                          rate_rpm_per_s=[float(v) for v in speed_rate])
        settings["speed_rpm"] = None
    return dict(u=np.concatenate(rows_u), y=np.concatenate(rows_y), extra=np.concatenate(rows_x),
                extra_names=np.array(EXTRA_NAMES), speed_rpm=np.concatenate(rows_n),
                cycle=np.concatenate(rows_cyc), segment=np.concatenate(rows_seg),
                input_names=np.array(INPUT_NAMES), output_names=np.array(Y_NAMES),
                settings_json=np.array(json.dumps(settings)))


def save(data: dict, path: str) -> None:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    np.savez_compressed(path, **data)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="engine-mpc datagen",
        description="Generate the LSTM training/validation data set from the physics ESM with APRBS "
                    "excitation of FQ, SOI and VGT (each input held 2-50 cycles, log-uniform; levels "
                    "uniform over the actuator box). Rows: segments in order; first 80 %% train, "
                    "last 20 %% validation.")
    ap.add_argument("--cycles", type=int, default=100_000, help="total engine cycles (rows), default 100000")
    ap.add_argument("--seed", type=int, default=0, help="random seed (inputs and noise), default 0")
    ap.add_argument("--out", default="data/esm_dataset.npz", help="output .npz (default data/esm_dataset.npz)")
    ap.add_argument("--speed-rpm", type=float, default=1500.0, help="dyno speed [rpm], default 1500")
    ap.add_argument("--speed-range", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="vary the dyno speed over [LO, HI] rpm per segment: held levels joined "
                         "by ramps (replaces --speed-rpm)")
    ap.add_argument("--speed-hold", type=int, nargs=2, metavar=("MIN", "MAX"), default=(50, 400),
                    help="speed hold lengths [cycles], log-uniform (default 50 400)")
    ap.add_argument("--speed-rate", type=float, nargs=2, metavar=("MIN", "MAX"),
                    default=(50.0, 400.0), help="speed ramp rates [rpm/s] (default 50 400)")
    ap.add_argument("--segment-cycles", type=int, default=2500,
                    help="cycles per independent segment (one engine each), default 2500")
    ap.add_argument("--noise", action="store_true", help="add seeded measurement noise (torque, P_man, NOx)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv=None) -> int:
    """APRBS data set from the engine simulation model"""
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        data = generate(cycles=args.cycles, seed=args.seed, speed_rpm=args.speed_rpm,
                        segment_cycles=args.segment_cycles, noise=args.noise,
                        progress=not args.no_progress,
                        speed_range=tuple(args.speed_range) if args.speed_range else None,
                        speed_hold=tuple(args.speed_hold), speed_rate=tuple(args.speed_rate))
    except ValueError as exc:
        print(f"engine-mpc datagen: error: {exc}", file=sys.stderr)
        return 2
    save(data, args.out)
    dt = time.perf_counter() - t0
    n = data["u"].shape[0]
    print(f"wrote {args.out}: {n} cycles in {int(data['segment'].max()) + 1} segments, "
          f"{dt:.1f} s ({n / max(dt, 1e-9):.0f} cycles/s)", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
