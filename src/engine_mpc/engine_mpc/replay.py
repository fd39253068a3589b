"""`engine-mpc replay`: re-run a controller on a recorded run's inputs and diff its commands
against the recorded ones (docs/replay.md).

The controller's part of the closed-loop graph (engine_common.loopgraph.replay_graph: its
estimator too) is fed the bag's measurements and references one cycle at a time, in lockstep, so
the result never depends on the machine's speed; its answers are recorded into OUT/bag/ and
compared: OUT/report.json, report.md and commands.png. Exit status: 0 when every command is
within --tol of the recorded one, 1 when any differs or goes unanswered, 2 on bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from engine_common import loopgraph, numerics
from ros_tools import launch
from engine_common.bag import BagError, BagReader
from engine_common.bag.replay import compare_commands, load_inputs
from ros_tools.launch import LaunchError, parse_set
from engine_common.msgs import command_values
from engine_common.procgraph import default_domain, resolve_executable


PROG = "engine-mpc replay"


class BadInput(Exception):
    """Exit 2 with this one line."""


def declared_params(executable: str, package: str) -> set[str]:
    """The parameters a node declares, from its `--help` (every node of the project lists them
    there): a --set of a name the node does not have would otherwise be ignored silently."""
    exe = resolve_executable(executable, package)
    try:
        text = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return set()
    lines = text.split("\nparameters:\n", 1)[-1].splitlines() if "\nparameters:\n" in text else []
    return {ln.split()[0] for ln in lines if ln.startswith("  ") and ln.strip()}


def parse_sets(items: list[str], nodes) -> dict[str, dict]:
    """--set NODE.PARAM=VALUE (VALUE as YAML) -> {node: {param: value}}, checked against the
    nodes of the graph and the parameters each declares."""
    by_name = {n.name: n for n in nodes}
    out: dict[str, dict] = {}
    known: dict[str, set[str]] = {}
    for item in items:
        try:
            node, param, v = parse_set(item, list(by_name))
        except LaunchError as exc:
            raise BadInput(str(exc)) from None
        if node not in known:
            known[node] = declared_params(by_name[node].executable, by_name[node].package)
        if known[node] and param not in known[node]:
            raise BadInput(f"--set {item}: node '{node}' has no parameter '{param}' "
                           f"(`{by_name[node].executable} --help` lists them)")
        out.setdefault(node, {})[param] = v
    return out


def _log_errors(log: Path) -> str:
    """The first error a node of the graph logged (what went wrong first), else the last line."""
    lines = log.read_text(errors="replace").splitlines() if log.exists() else []
    errs = [ln for ln in lines if ("ERROR" in ln or "error:" in ln or "refused" in ln)
            and not ln.startswith("engine-mpc launch")]
    line = (errs or lines or ["nothing logged"])[0].strip()
    # "[node] [ERROR] [stamp] [node]: text" (a node's log line in the launch log) -> "node: text"
    m = re.match(r"^\[([\w/]+)\] (?:\[[A-Z]+\] \[[\d.]+\] \[[\w/.]+\]: )?(?:error: )?(.*)$", line)
    return f"{m.group(1)}: {m.group(2)}" if m else line


def write_report(report, inputs, replayed: dict, out: Path) -> list[Path]:
    """report.json, report.md and commands.png (recorded and replayed commands, and their
    difference) into `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report.to_dict(), indent=2, default=float) + "\n")
    (out / "report.md").write_text(report.markdown())
    return [out / "report.json", out / "report.md", plot(report, inputs, replayed,
                                                         out / "commands.png")]


def plot(report, inputs, replayed: dict, path: Path) -> Path:
    """Recorded and replayed commands per actuator, and their absolute difference."""
    import matplotlib     # optional and slow to import: only where a figure is drawn
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    cyc = inputs.cycles
    for i, (ax, a) in enumerate(zip(axes, report.actuators)):
        rec = [inputs.recorded.get(c, (math.nan,) * 3)[i] for c in cyc]
        rep = [replayed.get(c, (math.nan,) * 3)[i] for c in cyc]
        ax.plot(cyc, rec, color="0.5", lw=2.2, label="recorded")
        ax.plot(cyc, rep, color="tab:red", lw=0.9, label="replayed")
        ax.set_ylabel(f"{a.label} [{a.unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    ax = axes[3]
    # a log axis shows 1e-15 and 1 alike; an exact match sits on the floor
    floor = min(report.tol, 1e-12) / 10 if report.tol > 0 else 1e-16
    for i, a in enumerate(report.actuators):
        d = [max(abs(inputs.recorded[c][i] - replayed[c][i]), floor)
             if c in inputs.recorded and c in replayed else math.nan for c in cyc]
        ax.plot(cyc, d, lw=0.9, label=f"|Δ{a.label}| [{a.unit}]")
    ax.axhline(report.tol, color="k", ls=":", lw=0.8, label=f"tolerance {report.tol:g}")
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor / 2)
    if report.first_differing is not None:
        for a_ in axes:
            a_.axvline(report.first_differing, color="tab:orange", ls="--", lw=0.8)
    ax.set_ylabel("|difference| (floor: equal)")
    ax.set_xlabel("cycle")
    ax.legend(loc="lower right", fontsize=7, ncol=4, framealpha=0.8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"replay of {report.controller}: {Path(report.bag).name}: {report.verdict()}",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """re-run a controller on a recorded run's inputs and diff its commands (exit 0: same)"""
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                 epilog="exit status: 0 every command within --tol, 1 a command "
                                        "differs or is unanswered, 2 bad input")
    ap.add_argument("bag", help="a recorded closed-loop run (bag folder, e.g. "
                                "bags/reference/paper_1500_nmpc)")
    ap.add_argument("--controller", required=True, help="the controller to re-run (nmpc, "
                    "imitation, ecu, ...): the one whose commands the bag recorded")
    ap.add_argument("--artifact", default="", help="LSTM model artifact (default: the committed one)")
    ap.add_argument("--policy", default="", help="imitation policy (default: the committed one)")
    ap.add_argument("--maps-file", default="", help="ECU maps (default: the committed maps)")
    ap.add_argument("--lpv-model", default="", help="LPV model of the LPV-MPC (default: the "
                    "committed one)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="change a parameter of a controller node for the replay "
                         "(e.g. nmpc_node.w_nox=2.0)")
    ap.add_argument("--tol", type=float, default=1e-9,
                    help="largest absolute difference per actuator that counts as the same "
                         "(default: %(default)g)")
    ap.add_argument("--cycles", type=int, default=0, help="replay only the first N cycles (0: all)")
    ap.add_argument("--out", default=None,
                    help="folder of the report and the replayed bag (default: "
                         "bags/replay/<bag>_<controller>)")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the replay (default: ROS_DOMAIN_ID, else one from the pid)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="give up after this long (s)")
    args = ap.parse_args(argv)
    try:
        return _replay(args)
    except BadInput as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


def numerics_of(bag: Path, replay_bag: Path) -> dict:
    """The recorded bag's numerics fingerprint, the replay's (its own recorder's, else this
    process's), what differs between them, and what that means for a difference."""
    try:
        recorded = numerics.from_custom_data(BagReader(bag).custom_data)
    except BagError:
        recorded = {}
    try:
        now = numerics.from_custom_data(BagReader(replay_bag).custom_data)
    except BagError:
        now = {}
    now = now or numerics.fingerprint()
    return {"recorded": recorded, "now": now,
            "differences": numerics.differences(recorded, now) if recorded else [],
            "explanation": numerics.explain(recorded, now)}


def _replay(args) -> int:
    if not (args.tol >= 0) or args.tol == float("inf"):
        raise BadInput(f"--tol must be a finite number >= 0, got {args.tol}")
    if args.cycles < 0:
        raise BadInput("--cycles must be >= 0")
    try:
        spec = loopgraph.controller(args.controller)
    except loopgraph.UnknownController as exc:
        raise BadInput(str(exc)) from None
    given = {"artifact": args.artifact, "policy": args.policy, "maps_file": args.maps_file,
             "lpv_model": args.lpv_model}
    not_taken = [f"--{k.replace('_', '-')}" for k, v in given.items()
                 if v and k not in spec.options]
    if not_taken:
        raise BadInput(f"controller '{spec.name}' takes no {', '.join(not_taken)} "
                       f"(its options: {', '.join(spec.options) or 'none'})")
    options = {k: str(Path(v).resolve()) for k, v in given.items() if v}
    why = spec.why_unavailable(options)
    if why:
        raise BadInput(f"cannot run '{spec.name}': {why}")
    bag = Path(args.bag)
    try:
        inputs = load_inputs(bag, spec.name, spec.preview, args.cycles)
    except BagError as exc:
        raise BadInput(str(exc)) from None

    out = Path(args.out) if args.out else Path("bags") / "replay" / f"{bag.resolve().name}_{spec.name}"
    replay_bag = out / "bag"
    out.mkdir(parents=True, exist_ok=True)
    if replay_bag.exists():
        shutil.rmtree(replay_bag)
    graph = loopgraph.replay_graph(spec, str(bag.resolve()), str(replay_bag), cycles=args.cycles,
                                   options=options)
    sets = parse_sets(args.set, graph.nodes)
    for n in graph.nodes:
        n.params.update(sets.get(n.name, {}))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = args.domain_id if args.domain_id is not None else default_domain()
    desc = launch.from_specs(graph.nodes, f"replay:{spec.name}",
                             shutdown_on=(loopgraph.REPLAYER,))
    log = out / "replay.log"
    print(f"[replay] {spec.name} on {bag}: {len(inputs.cycles)} cycles (domain {domain}, "
          f"log {log})", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    with open(log, "w") as f:
        watchdog = threading.Timer(args.timeout, lambda: os.kill(os.getpid(), 15))
        watchdog.daemon = True
        watchdog.start()
        try:
            # the launcher's own error lines go to the log: the report says what happened
            with contextlib.redirect_stderr(f):
                rc = launch.run(desc, domain, grace_s=10.0, out=f, fail_fast=True)
        finally:
            watchdog.cancel()
    replayed = {}
    unreadable = ""
    if replay_bag.exists():
        try:
            replayed = {c: command_values(m)
                        for c, m in BagReader(replay_bag).by_cycle(spec.command_topic).items()}
        except BagError as exc:   # nothing replayed then: said in the one error line
            unreadable = f"; the replayed bag: {exc}"
    if not replayed:
        raise BadInput(f"the controller answered no cycle of the replay: {_log_errors(log)} "
                       f"(log: {log}){unreadable}")
    report = compare_commands(inputs, replayed, args.tol)
    report.numerics = numerics_of(bag, replay_bag)
    if not report.ok and not report.unanswered:
        report.notes.append(report.numerics["explanation"])
    report.changes = {f"{n}.{k}": v for n, kv in sets.items() for k, v in kv.items()}
    report.changes.update({f"--{k.replace('_', '-')}": v for k, v in options.items()})
    if rc != 0:
        said = [ln for ln in log.read_text(errors="replace").splitlines()
                if ln.startswith("engine-mpc launch: error:")]
        why = said[-1].split("error: ", 1)[1] if said else f"code {rc}"
        report.notes.append(f"the replay graph failed: {why} (log: {log})")
    files = write_report(report, inputs, replayed, out)
    print(f"[replay] done in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    print(report.summary())
    for a in report.actuators:
        at = "" if a.max_at is None else f" (cycle {a.max_at})"
        print(f"  {a.label:<4} max |diff| {a.max_abs:.3g} {a.unit}{at}, mean "
              f"{a.mean_abs:.3g}, first beyond tolerance: "
              f"{'none' if a.first_over is None else a.first_over}")
    for n in report.notes:
        print(f"  note: {n}")
    print("report: " + ", ".join(str(p) for p in files) + f"; replayed bag: {replay_bag}")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
