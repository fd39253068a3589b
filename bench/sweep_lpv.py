"""The LPV-MPC's NOx weight at the NMPC's fuel (docs/lpv_mpc.md, "A fair comparison").

The paper compares its LSTM-NMPC with the LPV-MPC at about equal fuel. This sweeps the
LPV-MPC's `w_nox` on paper_1500 (pure cores: ESM plant, LPV history and QP; the graph's cycle
convention and start point), bisects to the weight whose average FQ lies within 0.5 % of the
NMPC's (read from the NMPC's bag: the same metric as `engine-mpc compare`), and sweeps the
NMPC's own `w_nox` for its NOx–fuel curve. Writes the points (JSON) and the Pareto figure.

    python bench/sweep_lpv.py [--nmpc-bag bags/reference/paper_1500_nmpc] [--out docs/results]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.metrics import closed_loop_summary, run_summary
from engine_mpc.runner import start_point
from engine_sim_node.reference import load
from lpv_mpc_node.closed_loop import LpvLoop, summary
from lpv_mpc_node.core import LpvConfig
from lpv_mpc_node.model import load_model

PROFILE = "paper_1500"


def lpv_point(model, prof, start, w_nox: float) -> dict:
    log = LpvLoop(model, LpvConfig(w_nox=w_nox), prof, start).run()
    s = summary(log)
    return dict(w_nox=w_nox, avg_fq_mg=s["avg_fq_mg"], avg_nox_ppm=s["avg_nox_ppm"],
                cum_nox_ppm=s["cum_nox_ppm"], load_error_pct=s["load_error_pct"],
                held=int(np.sum(log["held"])),
                above_500=float(np.mean(log["nox"] > 500.0)))


def nmpc_point(prof, start, w_nox: float) -> dict:
    from engine_lstm.artifact import DEFAULT_ARTIFACT, load_artifact
    from nmpc_node.closed_loop import NmpcLoop
    from nmpc_node.config import NmpcConfig
    log = NmpcLoop(load_artifact(DEFAULT_ARTIFACT), NmpcConfig(w_nox=w_nox), prof,
                   initial=start).run().arrays()
    s = closed_loop_summary(log["torque"], log["torque_ref"], log["nox"], log["u"][:, 0],
                            log["solve_ms"])
    return dict(w_nox=w_nox, avg_fq_mg=s["avg_fq_mg"], avg_nox_ppm=s["avg_nox_ppm"],
                cum_nox_ppm=s["cum_nox_ppm"], load_error_pct=s["load_error_pct"])


def bag_point(bag: str) -> dict:
    r = BagReader(bag)
    src = next(t for t in (topics.controller_status("nmpc"), topics.CONTROLLER_STATUS)
               if t in r.topics)
    s = run_summary(r.by_cycle(topics.MEASUREMENT), r.by_cycle(topics.REFERENCE),
                    r.by_cycle(src))
    return dict(avg_fq_mg=s["avg_fq_mg"], avg_nox_ppm=s["avg_nox_ppm"],
                cum_nox_ppm=s["cum_nox_ppm"], load_error_pct=s["load_error_pct"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nmpc-bag", default="bags/reference/paper_1500_nmpc")
    ap.add_argument("--grid", default="0.05,0.1,0.2,0.4,0.8,1.6", help="w_nox values swept")
    ap.add_argument("--nmpc-grid", default="0.1,0.2,0.4,0.8", help="the NMPC's w_nox values")
    ap.add_argument("--tol-pct", type=float, default=0.25, help="FQ match to reach (%)")
    ap.add_argument("--out", default="docs/results")
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    prof = load(PROFILE)
    start = start_point(PROFILE, 0)[1:]     # the graph's: the ECU's command at row 0
    model = load_model()
    target = bag_point(a.nmpc_bag)
    print(f"NMPC ({a.nmpc_bag}): FQ {target['avg_fq_mg']:.3f} mg, NOx "
          f"{target['avg_nox_ppm']:.1f} ppm", file=sys.stderr)
    pts = []
    for w in (float(x) for x in a.grid.split(",")):
        pts.append(lpv_point(model, prof, start, w))
        print(f"  lpv w_nox {w:g}: FQ {pts[-1]['avg_fq_mg']:.3f}, NOx "
              f"{pts[-1]['avg_nox_ppm']:.1f}, load error {pts[-1]['load_error_pct']:.2f} %",
              file=sys.stderr)
    # bisect in log(w) between the two grid points whose FQ brackets the NMPC's
    ordered = sorted(pts, key=lambda p: p["w_nox"])
    fq = target["avg_fq_mg"]
    pair = next(((p, q) for p, q in zip(ordered, ordered[1:])
                 if (p["avg_fq_mg"] - fq) * (q["avg_fq_mg"] - fq) <= 0), None)
    matched = None
    if pair is None:
        print("no grid interval brackets the NMPC's fuel: widen --grid", file=sys.stderr)
    else:
        lo, hi = pair
        for _ in range(12):
            if abs(lo["avg_fq_mg"] / fq - 1) * 100 <= a.tol_pct:
                matched = lo
                break
            if abs(hi["avg_fq_mg"] / fq - 1) * 100 <= a.tol_pct:
                matched = hi
                break
            w = math.exp(0.5 * (math.log(lo["w_nox"]) + math.log(hi["w_nox"])))
            mid = lpv_point(model, prof, start, round(w, 4))
            pts.append(mid)
            print(f"  lpv w_nox {mid['w_nox']:g}: FQ {mid['avg_fq_mg']:.3f}", file=sys.stderr)
            if (lo["avg_fq_mg"] - fq) * (mid["avg_fq_mg"] - fq) <= 0:
                hi = mid
            else:
                lo = mid
    nmpc_pts = [nmpc_point(prof, start, float(w)) for w in a.nmpc_grid.split(",") if w]
    res = dict(profile=PROFILE, start=start, lpv_model=model.identity(), nmpc_bag=a.nmpc_bag,
               nmpc=target, lpv_sweep=sorted(pts, key=lambda p: p["w_nox"]),
               nmpc_sweep=nmpc_pts, matched=matched,
               machine=f"{platform.machine()}, {platform.system()}",
               wall_s=round(time.monotonic() - t0, 1))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "lpv_sweep.json").write_text(json.dumps(res, indent=1) + "\n")
    figure(res, out / "lpv_pareto.png")
    print(json.dumps(dict(matched=matched, nmpc=target), indent=1))
    return 0 if matched else 1


def figure(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    lp = res["lpv_sweep"]
    ax.plot([p["avg_fq_mg"] for p in lp], [p["avg_nox_ppm"] for p in lp], "o-",
            color="tab:green", label="LPV-MPC, w_nox swept")
    for p in lp:
        ax.annotate(f"{p['w_nox']:g}", (p["avg_fq_mg"], p["avg_nox_ppm"]), fontsize=7,
                    textcoords="offset points", xytext=(4, 3))
    npts = res["nmpc_sweep"]
    ax.plot([p["avg_fq_mg"] for p in npts], [p["avg_nox_ppm"] for p in npts], "s--",
            color="tab:blue", label="LSTM-NMPC, w_nox swept")
    for p in npts:
        ax.annotate(f"{p['w_nox']:g}", (p["avg_fq_mg"], p["avg_nox_ppm"]), fontsize=7,
                    textcoords="offset points", xytext=(4, -9))
    n = res["nmpc"]
    ax.plot([n["avg_fq_mg"]], [n["avg_nox_ppm"]], "*", ms=14, color="tab:blue",
            label="LSTM-NMPC (committed run)")
    if res["matched"]:
        m = res["matched"]
        ax.plot([m["avg_fq_mg"]], [m["avg_nox_ppm"]], "*", ms=14, color="tab:green",
                label=f"LPV-MPC at the NMPC's fuel (w_nox {m['w_nox']:g})")
    ax.set_xlabel("average FQ [mg]")
    ax.set_ylabel("average NOx [ppm]")
    ax.set_title(f"NOx against fuel, {res['profile']} (closed loop, ESM)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
