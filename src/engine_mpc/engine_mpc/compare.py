"""`engine-mpc compare BAG...`: the paper's closed-loop comparison tables and figures, from bags only.

Each bag is one run (one controller on one profile). Controller identity comes from the commands'
`source` field, the profile from the references' `profile` field. One message per cycle (the
first: lockstep re-sends duplicates); measurements 1..N against references 1..N (measurement 0
is the initial steady state). Every figure is engine_common.metrics.closed_loop_summary's.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine_common import metrics, outcome, topics
from engine_common.bag import BagError, BagReader
from engine_common.limits import NOX_LIMIT_PPM
from engine_common.loopgraph import FALLBACK, controllers

# label, colour and table order of each controller come from its registered ControllerSpec; a
# bag of a controller that is not installed here still compares, under its source name
_SPECS = controllers()
CONTROLLER_ORDER = tuple(_SPECS)
CONTROLLER_LABEL = {n: s.label for n, s in _SPECS.items()}
CONTROLLER_COLOR = {n: s.color for n, s in _SPECS.items() if s.color}
# the paper's zoomed figures (cycles), around a torque step
PAPER_ZOOM = {"paper_1500": (800, 1050), "paper_1200": (450, 650)}
JSON_KEYS = ("controller", "profile", "avg_nox_ppm", "cum_nox_ppm", "load_error_pct", "cum_fq_g",
             "avg_fq_mg", "exec_mean_ms", "exec_max_ms", "outcome")
NEEDED = (topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND)


class CompareError(Exception):
    """A bag that cannot be compared; the message names the bag."""


@dataclass
class Run:
    bag: Path
    controller: str
    profile: str
    speed_rpm: float
    cycle: np.ndarray            # 0..N (0: the initial steady state)
    torque_nm: np.ndarray
    torque_ref_nm: np.ndarray    # NaN at cycle 0
    nox_ppm: np.ndarray
    p_man_pa: np.ndarray
    fq_mg: np.ndarray
    soi_cad_atdc: np.ndarray
    vgt_pct: np.ndarray
    solve_time_ms: np.ndarray    # cycles 1..N that have a status
    summary: dict = field(default_factory=dict)
    outcome: str = outcome.DONE  # engine_common.outcome, from the bag's last run status
    outcome_text: str = "done"

    @property
    def label(self) -> str:
        """The controller's table label; a run that is not clean says so in every table."""
        base = CONTROLLER_LABEL.get(self.controller, self.controller)
        return base if self.outcome == outcome.DONE else f"{base} ({self.outcome})"

    @property
    def n(self) -> int:
        return len(self.cycle) - 1


def last_status(reader: BagReader):
    """The run status a bag ends with: its last final one, else its last (None: it has none)."""
    statuses = [m.msg for m in reader.messages([topics.RUN_STATUS])] \
        if topics.RUN_STATUS in reader.topics else []
    done = [s for s in statuses if s.done]
    return done[-1] if done else (statuses[-1] if statuses else None)


def run_outcome(reader: BagReader) -> tuple[str, str]:
    """(outcome, description) of the run in a bag, from `last_status`."""
    return outcome.of_status(last_status(reader))


def read_run(path: str | Path, allow_degraded: bool = False) -> Run:
    """One run from a bag; CompareError naming the bag when it is missing, corrupt or incomplete,
    or when its run was not clean (degraded runs pass with `allow_degraded`, aborted ones never:
    their cycles would not be the profile's)."""
    path = Path(path)
    try:
        reader = BagReader(path)
        missing = [t for t in NEEDED if t not in reader.topics]
        if missing:
            raise CompareError(f"bag '{path}' lacks topic(s) {', '.join(missing)} "
                               f"(it holds: {', '.join(sorted(reader.topics)) or 'nothing'})")
        result, result_text = run_outcome(reader)
        if result in (outcome.ABORTED, outcome.RUNNING):
            raise CompareError(f"bag '{path}': the run was not completed: {result_text}; an "
                               "aborted run is never compared")
        if result != outcome.DONE and not allow_degraded:
            raise CompareError(f"bag '{path}': the run is {result_text}; compare takes clean "
                               "runs only (--allow-degraded takes it, marked in every table)")
        meas = reader.by_cycle(topics.MEASUREMENT)
        refs = reader.by_cycle(topics.REFERENCE)
        cmds = reader.by_cycle(topics.COMMAND)
        sources = sorted({c.source for c in cmds.values()})
        sup = next(iter(reader.messages([topics.SUPERVISOR_STATUS])), None) \
            if topics.SUPERVISOR_STATUS in reader.topics else None
        if sup is not None and sup.msg.primary:
            controller = sup.msg.primary   # a supervised run is its primary's, fallback or not
        elif len(sources) != 1:
            raise CompareError(f"bag '{path}': commands from {len(sources)} sources "
                               f"({', '.join(sources) or 'none'}); one run is one controller")
        else:
            controller = sources[0]
        status_topic = next((t for t in (topics.controller_status(controller),
                                         topics.CONTROLLER_STATUS) if t in reader.topics), None)
        statuses = reader.by_cycle(status_topic) if status_topic else {}
    except BagError as exc:
        raise CompareError(f"bag '{path}' cannot be read: {exc}") from None
    finals = [k for k, r in refs.items() if r.final]
    if not finals:
        raise CompareError(f"bag '{path}' holds an incomplete run: no final reference "
                           f"(references up to cycle {max(refs, default=0)})")
    n = min(finals)
    lost = [k for k in range(0, n + 1) if k not in meas] + \
           [k for k in range(1, n + 1) if k not in refs]
    if lost:
        raise CompareError(f"bag '{path}' holds an incomplete run: cycles {_ranges(lost)} of "
                           f"0..{n} lack a measurement or reference")
    profiles = sorted({refs[k].profile for k in range(1, n + 1)})
    if len(profiles) != 1:
        raise CompareError(f"bag '{path}': references of {len(profiles)} profiles {profiles}")
    ks = range(0, n + 1)
    col = lambda attr: np.array([getattr(meas[k], attr) for k in ks], float)   # noqa: E731
    run = Run(bag=path, controller=controller, profile=profiles[0],
              speed_rpm=float(np.median([refs[k].speed_rpm for k in range(1, n + 1)])),
              cycle=np.arange(n + 1), torque_nm=col("torque_nm"),
              torque_ref_nm=np.array([math.nan] + [refs[k].torque_ref_nm for k in range(1, n + 1)]),
              nox_ppm=col("nox_ppm"), p_man_pa=col("p_man_pa"), fq_mg=col("fq_mg"),
              soi_cad_atdc=col("soi_cad_atdc"), vgt_pct=col("vgt_pct"),
              solve_time_ms=np.array([statuses[k].solve_time_ms for k in range(1, n + 1)
                                      if k in statuses], float),
              outcome=result, outcome_text=result_text)
    run.summary = metrics.closed_loop_summary(run.torque_nm[1:], run.torque_ref_nm[1:],
                                              run.nox_ppm[1:], run.fq_mg[1:], run.solve_time_ms)
    run.summary.update(controller=controller, profile=run.profile, speed_rpm=run.speed_rpm,
                       bag=str(path), status_cycles=int(run.solve_time_ms.size),
                       outcome=result, outcome_text=result_text)
    return run


def _ranges(ks: list[int]) -> str:
    ks = sorted(set(ks))
    out, start = [], ks[0]
    for a, b in zip(ks, ks[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(out[:5]) + (" ..." if len(out) > 5 else "")


def _controller_key(c: str):
    return (CONTROLLER_ORDER.index(c) if c in CONTROLLER_ORDER else len(CONTROLLER_ORDER), c)


def load_runs(bags: list[str | Path], allow_degraded: bool = False) -> list[Run]:
    runs = [read_run(b, allow_degraded) for b in bags]
    seen: dict[tuple, Path] = {}
    for r in runs:
        key = (r.controller, r.profile)
        if key in seen:
            raise CompareError(f"bags '{seen[key]}' and '{r.bag}' are both {r.controller} on "
                               f"{r.profile}: give one bag per controller and profile")
        seen[key] = r.bag
    profiles = list(dict.fromkeys(r.profile for r in runs))
    return sorted(runs, key=lambda r: (profiles.index(r.profile), _controller_key(r.controller)))


def baselines() -> list[str]:
    """The registered controllers the others are compared against (ControllerSpec.baseline),
    in table order."""
    return [n for n, spec in controllers().items() if spec.baseline is not None]


def changes(runs: list[Run], baseline: str = FALLBACK) -> list[dict]:
    """Change vs `baseline` (the benchmark ECU by default) of the same profile, for every
    controller but the baseline and the baselines before it."""
    order = baselines()
    before = set(order[:order.index(baseline) + 1]) if baseline in order else {baseline}
    bm = {r.profile: r.summary for r in runs if r.controller == baseline}
    out = []
    for r in runs:
        if r.controller not in before and r.profile in bm:
            out.append(dict(controller=r.controller, profile=r.profile, label=r.label,
                            **metrics.change_vs_benchmark(r.summary, bm[r.profile])))
    return out


def _change_table(ch: list[dict], title: str, base: str) -> list[str]:
    lines = [title, "", f"NOx and FQ: 100 (X − {base}) / {base} [%]; load error: {base} − X "
                        "[percentage points].", ""]
    for profile in dict.fromkeys(c["profile"] for c in ch):
        lines += [f"**{profile}**", "", "| controller | NOx [%] | FQ [%] | load error [points] |",
                  "|---|---:|---:|---:|"]
        for c in (c for c in ch if c["profile"] == profile):
            lines.append(f"| {c['label']} | {c['nox_pct']:+.2f} | {c['fq_pct']:+.2f} | "
                         f"{c['load_error_points']:+.2f} |")
        lines.append("")
    return lines


def _f(x: float, digits: int) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def markdown(runs: list[Run]) -> str:
    lines = ["### Closed-loop results (Table \"Proposed MPC and Imitative MPC results\")", ""]
    for profile in dict.fromkeys(r.profile for r in runs):
        rs = [r for r in runs if r.profile == profile]
        lines += [f"**{profile}** ({rs[0].speed_rpm:.0f} rpm, {rs[0].n} cycles)", "",
                  "| controller | cumulative NOx [ppm] | average NOx [ppm] | load error [%] | "
                  "cumulative FQ [g] | average FQ [mg] | exec mean [ms] | exec p99 [ms] | "
                  "exec max [ms] |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in rs:
            s = r.summary
            lines.append(f"| {r.label} | {_f(s['cum_nox_ppm'], 1)} | {_f(s['avg_nox_ppm'], 1)} | "
                         f"{_f(s['load_error_pct'], 2)} | {_f(s['cum_fq_g'], 1)} | "
                         f"{_f(s['avg_fq_mg'], 1)} | {_f(s['exec_mean_ms'], 3)} | "
                         f"{_f(s['exec_p99_ms'], 3)} | {_f(s['exec_max_ms'], 3)} |")
        lines.append("")
    marked = [r for r in runs if r.outcome != outcome.DONE]
    if marked:
        lines += ["Runs that were not clean, taken with --allow-degraded:", ""]
        lines += [f"- {r.label}, {r.profile}: {r.outcome_text} (`{r.bag}`)" for r in marked]
        lines.append("")
    for name in baselines():
        b, ch = controllers()[name].baseline, changes(runs, name)
        if ch:
            lines += _change_table(ch, f"### {b.title}", b.short)
    return "\n".join(lines)


def json_rows(runs: list[Run]) -> list[dict]:
    return [{k: r.summary[k] for k in JSON_KEYS} for r in runs]


def write_csv(runs: list[Run], out: Path) -> list[Path]:
    keys = ["controller", "profile", "speed_rpm", "cycles", "cum_nox_ppm", "avg_nox_ppm",
            "load_error_pct", "cum_fq_g", "avg_fq_mg", "exec_mean_ms", "exec_p99_ms",
            "exec_max_ms", "outcome", "bag"]
    p1 = out / "results.csv"
    with open(p1, "w", newline="") as f:
        w = csv.DictWriter(f, keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(r.summary for r in runs)
    written = [p1]
    for base in baselines():
        rows = changes(runs, base)
        if not rows and base != FALLBACK:
            continue      # no run of this baseline among the bags
        p = out / controllers()[base].baseline.csv
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, ["controller", "profile", "nox_pct", "fq_pct",
                                   "load_error_points"], extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
        written.append(p)
    return written


def zoom_window(profile: str, torque_ref_nm: np.ndarray) -> tuple[int, int]:
    """The paper's window where it fits the run, else around the largest torque step."""
    n = len(torque_ref_nm) - 1
    if profile in PAPER_ZOOM and PAPER_ZOOM[profile][1] <= n:
        return PAPER_ZOOM[profile]
    ref = np.nan_to_num(torque_ref_nm, nan=torque_ref_nm[1] if n else 0.0)
    k = int(np.argmax(np.abs(np.diff(ref)))) + 1 if n > 1 else 0
    lo = max(0, k - max(10, n // 12))
    return lo, min(n, lo + max(40, n // 6))


def figure(runs: list[Run], path: Path, window: tuple[int, int] | None = None) -> Path:
    import matplotlib     # optional and slow to import: only where a figure is drawn
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    panels = [("a) NOx [ppm]", "nox_ppm", 1.0), ("b) P_man [bar]", "p_man_pa", 1e-5),
              ("c) T_out [N m]", "torque_nm", 1.0), ("d) FQ [mg]", "fq_mg", 1.0),
              ("e) SOI [CAD aTDC]", "soi_cad_atdc", 1.0), ("f) VGT [%]", "vgt_pct", 1.0)]
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    lo, hi = window if window else (0, max(r.n for r in runs))
    for ax, (title, attr, scale) in zip(axes.flat, panels):
        for r in runs:
            sl = slice(lo, hi + 1)
            ax.plot(r.cycle[sl], getattr(r, attr)[sl] * scale, lw=1.0,
                    color=CONTROLLER_COLOR.get(r.controller), label=r.label)
        if attr == "torque_nm":
            r = runs[0]
            ax.plot(r.cycle[lo:hi + 1], r.torque_ref_nm[lo:hi + 1], "--", color="tab:red",
                    lw=1.0, label="reference")
        if attr == "nox_ppm":
            ax.axhline(NOX_LIMIT_PPM, ls=":", color="tab:red", lw=0.8)
        ax.set_ylabel(title)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("engine cycle")
    axes[0, 0].legend(fontsize=8, loc="upper left")
    axes[1, 0].legend(fontsize=8, loc="lower right")
    r = runs[0]
    fig.suptitle(f"Controller comparison, {r.profile} ({r.speed_rpm:.0f} rpm)"
                 + (f", cycles {lo}–{hi}" if window else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(runs: list[Run], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "results.md"]
    files[0].write_text(markdown(runs) + "\n")
    files += write_csv(runs, out)
    (out / "results.json").write_text(json.dumps(json_rows(runs), indent=1) + "\n")
    files.append(out / "results.json")
    for profile in dict.fromkeys(r.profile for r in runs):
        rs = [r for r in runs if r.profile == profile]
        stem = Path(profile).stem
        files.append(figure(rs, out / f"{stem}.png"))
        files.append(figure(rs, out / f"{stem}_zoom.png", zoom_window(profile, rs[0].torque_ref_nm)))
    return files


def compare(bags: list[str | Path], out: str | Path | None,
            allow_degraded: bool = False) -> tuple[list[Run], list[Path]]:
    runs = load_runs(bags, allow_degraded)
    files = write_outputs(runs, Path(out)) if out is not None else []
    return runs, files


def main(argv: list[str] | None = None) -> int:
    """the paper's comparison tables and figures from closed-loop bags"""
    ap = argparse.ArgumentParser(prog="engine-mpc compare", description=__doc__.split("\n\n")[0],
                                 epilog="Writes results.md, results.csv, change_vs_benchmark.csv "
                                        "(and change_vs_lpv.csv with an LPV-MPC run), "
                                        "results.json and per profile PROFILE.png and "
                                        "PROFILE_zoom.png into --out.")
    ap.add_argument("bags", nargs="+", metavar="BAG", help="bag folders (or .mcap files), one run each")
    ap.add_argument("--out", default=None,
                    help="folder for the tables and figures (default: comparison/ beside the "
                         "first bag)")
    ap.add_argument("--no-files", action="store_true", help="print only, write nothing")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON instead of markdown")
    ap.add_argument("--allow-degraded", action="store_true",
                    help="compare runs that were degraded (fallback cycles, misses, rejected "
                         "commands) too, marked in every table; aborted runs are never compared")
    args = ap.parse_args(argv)
    out = None if args.no_files else Path(args.out or Path(args.bags[0]).resolve().parent / "comparison")
    try:
        runs, files = compare(args.bags, out, args.allow_degraded)
    except CompareError as exc:
        print(f"engine-mpc compare: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(json_rows(runs), indent=1))
    else:
        print(markdown(runs))
        if files:
            print(f"wrote {len(files)} files to {out}", file=sys.stderr)
    return 0
