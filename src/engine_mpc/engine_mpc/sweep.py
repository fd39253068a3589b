"""`engine-mpc bench sweep`: the controllers across the operating range. For each sweep profile
(paper_1500's torque steps scaled to 1000-2000 rpm, engine_sim_node.reference.SWEEP) it runs the
closed-loop graph with the benchmark ECU, the LPV-MPC, the LSTM-NMPC in the paper's configuration,
the default LSTM-NMPC (speed-aware), both imitation clones and, where one is committed, the
NMPC on a specialist model trained at that speed only (the yardstick: what an NMPC can take out of
this engine there). Writes a table (NOx and FQ change vs the ECU, load error, share of cycles
above the soft NOx limit) as markdown and JSON, and a figure of NOx reduction against speed.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from benchmark_ecu_node.maps import load_maps
from engine_common import metrics, outcome
from engine_common.limits import NOX_LIMIT_PPM
from engine_common.loopgraph import controller, controllers, graph_options
from engine_common.procgraph import default_domain
from engine_lstm.artifact import DEFAULT_ARTIFACT, load_artifact
from engine_sim_node.reference import SWEEP_SPEEDS_RPM, builtin_path, load, scaled_profile

from .compare import CompareError, read_run
from .runner import DegradedRun, RunError, bag_outcome, run_one, unavailable



def specialist_artifacts() -> dict[int, Path]:
    """Committed specialist models by speed (engine_lstm/models/specialist_<rpm>)."""
    out = {}
    for d in sorted(DEFAULT_ARTIFACT.parent.glob("specialist_*")):
        if (d / "model.json").exists():
            out[int(d.name.split("_")[1])] = d
    return out


def torque_range(maps, speed_rpm: float) -> tuple[float, float]:
    """(min load, full load) torque of the ECU's calibration at a speed, interpolated."""
    doc = maps.doc
    lo = np.interp(speed_rpm, doc["min_load"]["speed_rpm"], doc["min_load"]["torque_nm"])
    hi = np.interp(speed_rpm, doc["full_load"]["speed_rpm"], doc["full_load"]["torque_nm"])
    return float(lo), float(hi)


def sweep_profiles(maps=None) -> dict[str, "object"]:
    """The sweep profiles from paper_1500 and the ECU's torque range per speed."""
    maps = maps or load_maps()
    base = load("paper_1500")
    base_range = torque_range(maps, float(base.speed_rpm[0]))
    return {f"sweep_{n}": scaled_profile(base, float(n), f"sweep_{n}", base_range,
                                         torque_range(maps, float(n)))
            for n in SWEEP_SPEEDS_RPM}


def write_profiles(folder: Path | None = None) -> list[Path]:
    out = []
    for name, prof in sweep_profiles().items():
        path = (folder / f"{name}.csv") if folder else builtin_path(name)
        prof.to_csv(path)
        out.append(path)
    return out


# the rows of the sweep: (row key, controller, options, label); specialists are added per speed.
# The main job's controllers and the paper's clone
ROWS = (("ecu", "ecu", {}, None), ("lpv", "lpv", {}, None), ("nmpc", "nmpc", {}, None),
        ("nmpc_speed", "nmpc_speed", {}, None), ("imitation", "imitation", {}, None),
        ("imitation_speed", "imitation_speed", {}, None))


def plan(speeds, rows, specialists: dict[int, Path], with_specialists: bool = True):
    """(profile, row key, controller, options, label, bag subfolder) of every run."""
    out = []
    for n in speeds:
        prof = f"sweep_{n}"
        for key, ctrl, opts, label in rows:
            out.append((prof, key, ctrl, opts, label or controller(ctrl).label, ""))
        if with_specialists and n in specialists:
            out.append((prof, "specialist", "nmpc", {"artifact": f"specialist_{n}"},
                        f"LSTM-NMPC ({n} rpm specialist)", "specialist"))
    return out


def table_rows(results: list[dict]) -> list[dict]:
    """Change vs the ECU at the same speed for every non-ECU row."""
    ecu = {r["speed_rpm"]: r for r in results if r["row"] == "ecu"}
    out = []
    for r in results:
        bm = ecu.get(r["speed_rpm"])
        row = dict(r)
        if bm is not None and r["row"] != "ecu":
            row.update(metrics.change_vs_benchmark(r, bm))
        out.append(row)
    return out


def markdown(rows: list[dict]) -> str:
    lines = ["| speed [rpm] | controller | NOx vs ECU [%] | FQ vs ECU [%] | load error [%] | "
             f"cycles above {NOX_LIMIT_PPM:g} ppm [%] | max NOx [ppm] | avg NOx [ppm] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        nox = f"{r['nox_pct']:+.1f}" if "nox_pct" in r else "–"
        fq = f"{r['fq_pct']:+.2f}" if "fq_pct" in r else "–"
        lines.append(f"| {r['speed_rpm']:.0f} | {r['label']} | {nox} | {fq} | "
                     f"{r['load_error_pct']:.2f} | {r['above_limit_pct']:.1f} | "
                     f"{r['max_nox_ppm']:.0f} | {r['avg_nox_ppm']:.1f} |")
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> Path:
    import matplotlib     # optional and slow to import: only where a figure is drawn
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    colors = {n: s.color for n, s in controllers().items() if s.color}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key in dict.fromkeys(r["row"] for r in rows if "nox_pct" in r):
        pts = sorted((r["speed_rpm"], -r["nox_pct"], r["label"]) for r in rows
                     if r["row"] == key and "nox_pct" in r)
        style = dict(marker="s", ls="none", ms=8, color="k") if key == "specialist" else \
            dict(marker="o", color=colors.get(key))
        ax.plot([p[0] for p in pts], [p[1] for p in pts],
                label="LSTM-NMPC (specialist at its speed)" if key == "specialist" else pts[0][2],
                **style)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("NOx reduction vs benchmark ECU [%]")
    ax.set_title("Speed sweep: paper_1500's torque steps at each speed")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """closed loop across the speed range: every controller on sweep_1000..sweep_2000"""
    ap = argparse.ArgumentParser(prog="engine-mpc bench sweep",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--speeds", default=",".join(str(n) for n in SWEEP_SPEEDS_RPM),
                    help="comma-separated sweep speeds (default: %(default)s)")
    ap.add_argument("--controllers", default=",".join(k for k, *_ in ROWS),
                    help="rows besides the specialists (default: %(default)s)")
    ap.add_argument("--no-specialists", action="store_true")
    ap.add_argument("--artifact", default="", help="model of the paper-model NMPC row")
    ap.add_argument("--speed-artifact", default="", help="model of the speed-aware NMPC row")
    ap.add_argument("--policy", default="", help="policy of the imitation row")
    ap.add_argument("--cycles", type=int, default=0, help="cycles per run (0: the whole profile)")
    ap.add_argument("--out", default="bags/sweep", help="bags (default: %(default)s)")
    ap.add_argument("--reuse", action="store_true",
                    help="keep a run whose bag is already there and complete")
    ap.add_argument("--figure", default="", help="PNG of NOx reduction against speed")
    ap.add_argument("--json", default="", help="write the rows as JSON here")
    ap.add_argument("--write-profiles", action="store_true",
                    help="regenerate the committed sweep profiles from the ECU maps and exit")
    a = ap.parse_args(argv)
    if a.write_profiles:
        for p in write_profiles():
            print(f"wrote {p}")
        return 0
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = default_domain()
    try:
        speeds = [int(v) for v in a.speeds.split(",") if v]
    except ValueError:
        print(f"engine-mpc bench sweep: error: --speeds: not integers: {a.speeds}", file=sys.stderr)
        return 2
    bad = [n for n in speeds if n not in SWEEP_SPEEDS_RPM]
    if bad:
        print(f"engine-mpc bench sweep: error: no sweep profile at {bad} rpm (there are "
              f"{', '.join(map(str, SWEEP_SPEEDS_RPM))})", file=sys.stderr)
        return 2
    wanted = [c for c in a.controllers.split(",") if c]
    rows = [r for r in ROWS if r[0] in wanted] + [(c, c, {}, None) for c in wanted
                                                  if c not in {r[0] for r in ROWS}]
    given = {k: v for k, v in (("artifact", a.artifact), ("speed_artifact", a.speed_artifact),
                               ("policy", a.policy)) if v}
    rows = [(k, c, dict(given, **o), lab) for k, c, o, lab in rows]
    for key, ctrl, opts, _ in rows:
        why = unavailable(ctrl, opts)
        if why:
            print(f"engine-mpc bench sweep: error: cannot run '{ctrl}': {why}", file=sys.stderr)
            return 2
    runs = plan(speeds, rows, specialist_artifacts(), not a.no_specialists)
    out = Path(a.out)
    results, failed, t0 = [], [], time.monotonic()
    for i, (prof, key, ctrl, opts, label, sub) in enumerate(runs, start=1):
        folder = out / sub if sub else out
        bag = folder / f"{prof}_{ctrl}"
        print(f"[sweep] {i}/{len(runs)}: {label} on {prof}", file=sys.stderr, flush=True)
        try:
            if not (a.reuse and bag.exists() and _complete(bag)):
                run_one(prof, ctrl, folder, a.cycles, domain,
                        {k: v for k, v in opts.items() if k in graph_options(controller(ctrl))})
            run = read_run(bag)
        except (RunError, DegradedRun, CompareError) as exc:
            print(f"engine-mpc bench sweep: error: {exc}", file=sys.stderr)
            failed.append(f"{prof}_{key}")
            continue
        except KeyboardInterrupt:
            print(f"engine-mpc bench sweep: interrupted during {bag.name}; the finished runs "
                  "are kept (--reuse takes them up again)", file=sys.stderr)
            return 130
        results.append(dict(run.summary, row=key, label=label, speed_rpm=float(prof.split("_")[1]),
                            artifact=opts.get("artifact", "")))
    # the paper's model is the specialist of its own training speed: its row stands for it
    own = float(load_artifact(a.artifact or "paper").training.get("datagen", {})
                .get("speed_rpm") or 0.0)
    have = {r["speed_rpm"] for r in results if r["row"] == "specialist"}
    for r in list(results):
        if r["row"] == "nmpc" and r["speed_rpm"] == own and own not in have:
            results.append(dict(r, row="specialist",
                                label=f"LSTM-NMPC ({own:.0f} rpm specialist = the paper model)"))
    results.sort(key=lambda r: r["speed_rpm"])
    rows_out = table_rows(results)
    print(markdown(rows_out))
    doc = dict(command="engine-mpc bench sweep " + " ".join(argv if argv is not None
                                                           else sys.argv[1:]),
               cycles=a.cycles or "whole profile", rows=rows_out, failed=failed,
               wall_s=round(time.monotonic() - t0, 1))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(doc, indent=1, default=str) + "\n")
    if a.figure:
        print(f"figure: {figure(rows_out, Path(a.figure))}", file=sys.stderr)
    print(f"[sweep] {len(runs) - len(failed)} of {len(runs)} run(s) in "
          f"{time.monotonic() - t0:.0f} s"
          + (f"; failed: {', '.join(failed)}" if failed else ""), file=sys.stderr)
    return 1 if failed else 0


def _complete(bag: Path) -> bool:
    return bag_outcome(bag)[0] == outcome.DONE
