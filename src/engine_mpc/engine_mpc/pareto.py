"""`engine-mpc bench pareto`: NOx against fuel for each MPC across its NOx weight, on each
profile, compared at equal fuel.

Every point is one closed loop of the pure cores (ESM plant, the controller's estimator and
solver with the node's fault policy; the graph's cycle convention and start point, the ECU's
command at row 0): the LPV-MPC on its 1500 rpm model (`lpv`) and on the one scheduled on load and
speed (`lpv_speed`), the LSTM-NMPC on the paper's model and on the speed-aware one,
each NMPC at every horizon asked for (`--horizons 5x1,10x1,...`, P x M). A controller's front is
its points with load error at most `--max-load-error` (1.5 %), the ones no other point of the
same controller beats in both fuel and NOx; the scheduled LPV-MPC's (the reference) is one front
over every horizon and weight it ran with. Two fronts compare at equal fuel: NOx interpolated
linearly in FQ on each, at the fuel of the reference front's points (the LPV-MPC's) where both
fronts reach, never extrapolated. The benchmark ECU is one point per profile (no weight).

Fuel is the average FQ the paper tabulates and the fuel per unit of brake work (FQ summed over
the cycles over the brake work, torque times 4 pi per cycle); NOx the average and the cumulative.
Writes pareto.json (every point), pareto.md (the equal-fuel table) and pareto_<profile>.png.

    engine-mpc bench pareto [--profiles paper_1500,paper_1200,sweep_1800,unseen_sweep]
        [--controllers lpv,nmpc,nmpc_speed] [--horizons 5x1] [--w-nox 0.05,0.1,0.2,0.4,0.8]
        [--jobs 2] [--out docs/results/pareto]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from benchmark_ecu_node.ecu import BenchmarkEcu
from benchmark_ecu_node.maps import load_maps
from engine_common.metrics import closed_loop_summary, nearest_rank
from engine_lstm.artifact import DEFAULT_ARTIFACT, SPEED_ARTIFACT, load_artifact
from engine_sim_node.esm import EngineModel
from engine_sim_node.reference import UNSEEN, load
from lpv_mpc_node.closed_loop import LpvLoop
from lpv_mpc_node.core import LpvConfig
from lpv_mpc_node.model import SPEED_MODEL, load_model
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import ConfigError, NmpcConfig, config_of

from .runner import start_point

PROFILES = ("paper_1500", "paper_1200", "sweep_1800", UNSEEN)
CONTROLLERS = ("lpv", "lpv_speed", "nmpc", "nmpc_speed")
# the LPV-MPCs by model folder: `lpv` here is the 1500 rpm model (None: `load_model`'s default);
# `lpv_speed` the scheduled one, which the controller `lpv` of the graph runs
LPVS = {"lpv": None, "lpv_speed": SPEED_MODEL}
REFERENCE = "lpv_speed"      # the fair linear baseline the others are compared with at equal fuel
MAX_LOAD_ERROR_PCT = 1.5
ECU_FUEL_MARGIN_PCT = 0.5          # the fuel bar: no more than the ECU's plus this
W_NOX = (0.05, 0.1, 0.2, 0.4, 0.8)
LABELS = {"ecu": "benchmark ECU", "lpv": "LPV-MPC (1500 rpm model)",
          "lpv_speed": "LPV-MPC (scheduled on speed)", "nmpc": "LSTM-NMPC (paper model)",
          "nmpc_speed": "LSTM-NMPC (speed-aware)"}


@dataclass(frozen=True)
class Job:
    profile: str
    controller: str              # ecu | lpv | lpv_speed | nmpc | nmpc_speed
    w_nox: float = math.nan
    w_fq: float = math.nan
    w_torque: float = math.nan
    horizon: int = 5
    moves: int = 1
    nmpc_set: tuple = ()         # further NMPC settings, (name, value) pairs

    @property
    def variant(self) -> str:
        """The front this point belongs to: the controller, and its horizon where not 5 x 1."""
        if self.controller == "ecu" or (self.horizon, self.moves) == (5, 1):
            return self.controller
        return f"{self.controller}_P{self.horizon}_M{self.moves}"


def label(variant: str) -> str:
    """A front's name for tables and figures: the controller's, and its horizon where not 5 x 1."""
    base, _, rest = variant.partition("_P")
    if not rest:
        return LABELS.get(variant, variant)
    P, _, M = rest.partition("_M")
    return f"{LABELS.get(base, base)}, P {P}, M {M}"


def brake_work_j(torque_nm) -> float:
    """Brake work over the run: a four-stroke cycle is two revolutions, 4 pi rad."""
    return float(np.sum(np.maximum(np.asarray(torque_nm, float), 0.0)) * 4.0 * math.pi)


def ecu_loop(profile, start) -> dict:
    """The benchmark ECU's feed-forward in the pure loop (its node's default: no corrections):
    command k+1 from reference k+1's speed and demand."""
    ecu = BenchmarkEcu(load_maps())
    plant = EngineModel()
    plant.reset(*start, float(profile.speed_rpm[0]))
    log = {k: [] for k in ("torque_ref", "torque", "nox", "u", "solve_ms")}
    for k1 in range(1, profile.cycles + 1):
        t_ref, speed = float(profile.torque_ref_nm[k1]), float(profile.speed_rpm[k1])
        t0 = time.thread_time()
        u = np.asarray(ecu.command(speed, t_ref), float)
        log["solve_ms"].append(1e3 * (time.thread_time() - t0))
        out = plant.step(*u, speed)
        for key, v in (("torque_ref", t_ref), ("torque", out.torque_nm), ("nox", out.nox_ppm),
                       ("u", u)):
            log[key].append(v)
    return {k: np.asarray(v) for k, v in log.items()}


_cache: dict = {}


def _thread_timed(step, times: list):
    """The controller's step timed in thread CPU (what the solve costs, not what the machine's
    other work adds)."""
    def timed(*args, **kwargs):
        t0 = time.thread_time()
        d = step(*args, **kwargs)
        times.append(1e3 * (time.thread_time() - t0))
        return d
    return timed


def run_point(job: Job) -> dict:
    """One closed loop; the row of the point."""
    prof = load(job.profile)
    start = start_point(job.profile, 0)[1:]
    times: list = []
    if job.controller == "ecu":
        log = ecu_loop(prof, start)
        times = list(log["solve_ms"])
    elif job.controller in LPVS:
        if job.controller not in _cache:
            _cache[job.controller] = load_model(LPVS[job.controller])
        cfg = LpvConfig().replace(w_nox=job.w_nox, w_fq=job.w_fq, w_torque=job.w_torque,
                                  horizon=job.horizon, control_horizon=job.moves)
        loop = LpvLoop(_cache[job.controller], cfg, prof, start)
        loop.ctrl.step = _thread_timed(loop.ctrl.step, times)
        log = loop.run()
    else:
        path = DEFAULT_ARTIFACT if job.controller == "nmpc" else SPEED_ARTIFACT
        if path not in _cache:
            _cache[path] = load_artifact(path)
        # its controller's configuration, with the point's weights and horizon
        cfg = config_of(job.controller).replace(
            w_nox=job.w_nox, w_fq=job.w_fq, w_torque=job.w_torque, horizon=job.horizon,
            control_horizon=job.moves, **dict(job.nmpc_set))
        loop = NmpcLoop(_cache[path], cfg, prof, initial=start)
        loop.ctrl.step = _thread_timed(loop.ctrl.step, times)
        log = loop.run().arrays()
    s = closed_loop_summary(log["torque"], log["torque_ref"], log["nox"], log["u"][:, 0],
                            times)
    t = np.sort(np.asarray(times, float))
    return dict(profile=job.profile, controller=job.controller, variant=job.variant,
                w_nox=job.w_nox, w_fq=job.w_fq, w_torque=job.w_torque, horizon=job.horizon,
                moves=job.moves, nmpc_set=dict(job.nmpc_set),
                avg_fq_mg=s["avg_fq_mg"], avg_nox_ppm=s["avg_nox_ppm"],
                cum_nox_ppm=s["cum_nox_ppm"], load_error_pct=s["load_error_pct"],
                fq_per_work_mg_per_kj=1e3 * float(np.sum(log["u"][:, 0]))
                / brake_work_j(log["torque"]),
                above_limit_pct=s["above_limit_pct"],
                held=int(np.sum(log["held"])) if "held" in log else 0,
                step_cpu_mean_ms=float(t.mean()),
                step_cpu_p999_ms=nearest_rank(t, 0.999))


def front(points: list[dict], max_load_error: float = MAX_LOAD_ERROR_PCT) -> list[dict]:
    """The points within the load-error bar that no other beats in both FQ and NOx, by FQ."""
    ok = sorted((p for p in points if p["load_error_pct"] <= max_load_error),
                key=lambda p: (p["avg_fq_mg"], p["avg_nox_ppm"]))
    out: list[dict] = []
    for p in ok:
        if not out or p["avg_nox_ppm"] < out[-1]["avg_nox_ppm"]:
            out.append(p)
    return out


def nox_at(fr: list[dict], fq: float) -> float:
    """NOx of a front at a fuel, linear between its points; NaN outside its span."""
    if not fr:
        return math.nan
    x = [p["avg_fq_mg"] for p in fr]
    if not x[0] <= fq <= x[-1]:
        return math.nan
    return float(np.interp(fq, x, [p["avg_nox_ppm"] for p in fr]))


def equal_fuel(fronts: dict[str, list[dict]], ecu: dict | None,
               reference: str = REFERENCE, margin_pct: float = ECU_FUEL_MARGIN_PCT) -> list[dict]:
    """Per variant: its NOx against the reference front's at the reference points' fuel (where
    both reach), and at the ECU's fuel plus `margin_pct`, against the ECU's NOx."""
    rows = []
    ref = fronts.get(reference, [])
    for name, fr in fronts.items():
        row = dict(variant=name, points=len(fr))
        if name != reference and ref:
            changes = [100.0 * (nox_at(fr, p["avg_fq_mg"]) / p["avg_nox_ppm"] - 1.0) for p in ref]
            changes = [c for c in changes if math.isfinite(c)]
            row["vs_reference_pct"] = [round(c, 2) for c in changes]
            row["vs_reference_median_pct"] = float(np.median(changes)) if changes else math.nan
        if ecu is not None:
            n = nox_at(fr, ecu["avg_fq_mg"] * (1.0 + margin_pct / 100.0))
            row["nox_at_ecu_fuel_ppm"] = n
            row["vs_ecu_at_its_fuel_pct"] = 100.0 * (n / ecu["avg_nox_ppm"] - 1.0)
        rows.append(row)
    return rows


def plan(profiles, controllers, horizons, w_nox, w_fq, w_torque, lpv_w_torque=None,
         nmpc_set: tuple = (), lpv_horizons=((5, 1),)) -> list[Job]:
    """Every point: the ECU once per profile; the LPV-MPCs at each of `lpv_horizons` with
    `lpv_w_torque` (default: `w_torque`), the NMPCs at each of `horizons`."""
    jobs = [Job(p, "ecu") for p in profiles]
    for p in profiles:
        for c in controllers:
            hs = lpv_horizons if c in LPVS else horizons
            for (P, M) in hs:
                for wt in (lpv_w_torque or w_torque) if c in LPVS else w_torque:
                    for wf in w_fq:
                        for w in w_nox:
                            jobs.append(Job(p, c, w, wf, wt, P, M,
                                            () if c in LPVS else tuple(nmpc_set)))
    return jobs


def markdown(profiles, tables: dict, ecus: dict) -> str:
    lines = ["| profile | controller | points on the front | NOx vs the scheduled LPV-MPC at "
             "equal fuel (median over its front) | NOx at the ECU's fuel + 0.5 % | vs the ECU |",
             "|---|---|---:|---:|---:|---:|"]
    for prof in profiles:
        e = ecus[prof]
        lines.append(f"| {prof} | {LABELS['ecu']} | – | – | {e['avg_nox_ppm']:.1f} ppm at "
                     f"{e['avg_fq_mg']:.2f} mg | – |")
        for r in tables[prof]:
            med = r.get("vs_reference_median_pct")
            lines.append(
                f"| {prof} | {label(r['variant'])} | {r['points']} | "
                + ("–" if med is None else "no overlap" if not math.isfinite(med)
                   else f"{med:+.1f} %") + " | "
                + (f"{r['nox_at_ecu_fuel_ppm']:.1f} ppm" if math.isfinite(r["nox_at_ecu_fuel_ppm"])
                   else "not reached") + " | "
                + (f"{r['vs_ecu_at_its_fuel_pct']:+.1f} %"
                   if math.isfinite(r["vs_ecu_at_its_fuel_pct"]) else "–") + " |")
    return "\n".join(lines) + "\n"


def figure(profile: str, points: list[dict], ecu: dict, path: Path, max_load_error: float):
    # matplotlib is optional and slow to import: only where a figure is drawn
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    variants = sorted({p["variant"] for p in points if p["controller"] != "ecu"})
    for i, v in enumerate(variants):
        pts = sorted((p for p in points if p["variant"] == v), key=lambda p: p["w_nox"])
        color = f"C{i}"
        ok = [p for p in pts if p["load_error_pct"] <= max_load_error]
        bad = [p for p in pts if p["load_error_pct"] > max_load_error]
        fr = front(pts, max_load_error)
        ax.plot([p["avg_fq_mg"] for p in fr], [p["avg_nox_ppm"] for p in fr], "-", color=color,
                label=f"{label(v)} (front)")
        ax.plot([p["avg_fq_mg"] for p in ok], [p["avg_nox_ppm"] for p in ok], "o", color=color)
        ax.plot([p["avg_fq_mg"] for p in bad], [p["avg_nox_ppm"] for p in bad], "x",
                color=color)
        for p in pts:
            ax.annotate(f"{p['w_nox']:g}", (p["avg_fq_mg"], p["avg_nox_ppm"]), fontsize=6,
                        textcoords="offset points", xytext=(3, 3), color=color)
    ax.plot([ecu["avg_fq_mg"]], [ecu["avg_nox_ppm"]], "*", ms=14, color="k",
            label=LABELS["ecu"])
    ax.set_xlabel("average FQ [mg/cycle]")
    ax.set_ylabel("average NOx [ppm]")
    ax.set_title(f"{profile}: NOx against fuel, w_nox swept (x: load error > "
                 f"{max_load_error:g} %)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _value(text: str):
    """A setting's value from the command line: a number where it reads as one (YAML takes
    1e-5 for a string), else YAML's reading (true, a list, ...)."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _horizons(text: str) -> list[tuple[int, int]]:
    out = []
    for item in text.split(","):
        P, sep, M = item.strip().partition("x")
        if not sep or not P.isdigit() or not M.isdigit() or not 1 <= int(M) <= int(P):
            raise ValueError(f"a horizon is PxM with 1 <= M <= P, e.g. 10x2, not {item!r}")
        out.append((int(P), int(M)))
    return out


def main(argv: list[str] | None = None) -> int:
    """NOx against fuel for each MPC across its NOx weight, compared at equal fuel"""
    ap = argparse.ArgumentParser(prog="engine-mpc bench pareto",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--horizons", default="5x1", help="the NMPCs' P x M, e.g. 5x1,10x1,15x3")
    ap.add_argument("--w-nox", default=",".join(f"{w:g}" for w in W_NOX))
    ap.add_argument("--w-fq", default=f"{NmpcConfig().w_fq:g}", help="fuel weights (each with "
                    "every NOx weight)")
    ap.add_argument("--w-torque", default=f"{NmpcConfig().w_torque:g}",
                    help="torque-tracking weights (each with every other weight): a larger one "
                         "buys a front inside the load-error bar")
    ap.add_argument("--lpv-horizons", default="5x1", help="the LPV-MPCs' P x M")
    ap.add_argument("--lpv-w-torque", default="1,2,4",
                    help="the LPV-MPCs' torque weights (default %(default)s: at the NMPC's "
                         "weight its load error is over the bar)")
    ap.add_argument("--nmpc-set", action="append", default=[], metavar="NAME=VALUE",
                    help="an NMPC setting for every NMPC point (e.g. max_sqp_iter=3), repeatable")
    ap.add_argument("--max-load-error", type=float, default=MAX_LOAD_ERROR_PCT)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--out", default="build/pareto")
    a = ap.parse_args(argv)
    try:
        profiles = [p for p in a.profiles.split(",") if p]
        for p in profiles:
            load(p)
        controllers = [c for c in a.controllers.split(",") if c]
        unknown = set(controllers) - set(CONTROLLERS)
        if unknown:
            raise ValueError(f"unknown controller(s) {sorted(unknown)}: use "
                             f"{', '.join(CONTROLLERS)}")
        nmpc_set = []
        for item in a.nmpc_set:
            name, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"--nmpc-set takes NAME=VALUE, not {item!r}")
            nmpc_set.append((name, _value(value)))
        NmpcConfig().replace(**dict(nmpc_set))       # an unknown or bad setting is refused here
        jobs = plan(profiles, controllers, _horizons(a.horizons), _floats(a.w_nox),
                    _floats(a.w_fq), _floats(a.w_torque), _floats(a.lpv_w_torque),
                    tuple(nmpc_set), _horizons(a.lpv_horizons))
    except (ValueError, TypeError, ConfigError) as exc:    # TypeError: a setting of the wrong type
        print(f"engine-mpc bench pareto: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    print(f"{len(jobs)} closed loops on {a.jobs} worker(s)", file=sys.stderr, flush=True)
    points = []
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        for job, row in zip(jobs, pool.map(run_point, jobs)):
            points.append(row)
            print(f"  {job.profile} {job.variant} w_nox {job.w_nox:g} w_fq {job.w_fq:g} "
                  f"w_torque {job.w_torque:g}: FQ "
                  f"{row['avg_fq_mg']:.3f} mg, NOx {row['avg_nox_ppm']:.1f} ppm, load error "
                  f"{row['load_error_pct']:.2f} %", file=sys.stderr, flush=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tables, ecus = {}, {}
    for prof in profiles:
        pts = [p for p in points if p["profile"] == prof]
        ecus[prof] = next(p for p in pts if p["controller"] == "ecu")
        fronts = {v: front([p for p in pts if p["variant"] == v], a.max_load_error)
                  for v in sorted({p["variant"] for p in pts if p["controller"] != "ecu"})}
        # the linear baseline at its best: one front over every horizon and weight it ran with
        if any(p["controller"] == REFERENCE for p in pts):
            fronts[REFERENCE] = front([p for p in pts if p["controller"] == REFERENCE],
                                      a.max_load_error)
        tables[prof] = equal_fuel(fronts, ecus[prof])
        figure(prof, pts, ecus[prof], out / f"pareto_{prof}.png", a.max_load_error)
    res = dict(command="engine-mpc bench pareto " + " ".join(argv if argv is not None
                                                             else sys.argv[1:]),
               date=time.strftime("%Y-%m-%d"), machine=f"{platform.node()} "
               f"({os.cpu_count()} CPUs, Python {platform.python_version()})",
               max_load_error_pct=a.max_load_error, wall_s=round(time.monotonic() - t0, 1),
               points=points, equal_fuel=tables)
    (out / "pareto.json").write_text(json.dumps(res, indent=1) + "\n")
    md = markdown(profiles, tables, ecus)
    (out / "pareto.md").write_text(md)
    print(md)
    print(f"{len(points)} points in {res['wall_s']} s -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
