"""`engine-mpc run`: the main job. For each profile and controller, run the closed-loop graph
(engine_common.loopgraph, the graph of closed_loop.launch.yaml; lockstep, recorded by
bag_recorder into OUT/<profile>_<controller>/), then compare the bags (OUT/comparison/).

Every run starts from the same steady state: the benchmark ECU's map command at the profile's
row 0.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from benchmark_ecu_node.ecu import BenchmarkEcu
from benchmark_ecu_node.maps import load_maps
from engine_common import auth, lockstep, loopgraph, outcome, topics
from ros_tools import launch
from engine_common.ament import package_share
from engine_common.bag import BagError, BagReader
from engine_common.loopgraph import closed_loop_graph, controllers, graph_options
from engine_common.procgraph import default_domain, warm
from engine_interfaces.msg import SupervisorStatus
from engine_sim_node.reference import UNSEEN, ProfileError, load

from .compare import last_status, main as compare_main, run_outcome

# the paper's two and the held-out one its weights were never tuned on (docs/results.md)
DEFAULT_PROFILES = ("paper_1500", "paper_1200", UNSEEN)
# set in the runs --jobs starts: they leave the job's count lines to the parent
CHILD_ENV = "ENGINE_MPC_RUN_CHILD"


def launch_file() -> Path:
    """closed_loop.launch.yaml as installed (share/engine_mpc/launch)."""
    return package_share("engine_mpc") / "launch" / "closed_loop.launch.yaml"


def main_job_controllers() -> list[str]:
    return [n for n, s in controllers().items() if s.in_main_job]


class RunError(Exception):
    """A run that cannot start or did not finish; the message says which and why."""


class DegradedRun(Exception):
    """A run that finished, but not cleanly (fallback cycles, misses, rejected commands)."""

    def __init__(self, bag: Path, text: str):
        super().__init__(f"{bag.name}: the run is {text}")
        self.bag = bag


def option_value(v: str | None) -> str:
    """An option as the run's nodes get it: a path that exists made absolute (the nodes may run
    elsewhere), anything else as given (a committed model's name: paper, speed_aware)."""
    if not v:
        return ""
    return str(Path(v).resolve()) if Path(v).exists() else v


def unavailable(controller: str, options: dict | None = None) -> str:
    """Why a controller cannot run here ('' when it can)."""
    try:
        spec = loopgraph.controller(controller)
    except loopgraph.UnknownController as exc:
        return str(exc)
    return spec.why_unavailable({k: v for k, v in (options or {}).items() if k in spec.options})


def start_point(profile: str, cycles: int, maps_file: str = "") -> tuple[float, float, float, float]:
    """(speed, FQ, SOI, VGT): the benchmark ECU's command at the profile's row 0."""
    prof = load(profile, cycles=cycles or None)
    n0, t0 = float(prof.speed_rpm[0]), float(prof.torque_ref_nm[0])
    fq, soi, vgt = BenchmarkEcu(load_maps(maps_file or None)).command(n0, t0)
    return n0, float(fq), float(soi), float(vgt)


def run_name(profile: str, controller: str) -> str:
    return f"{Path(profile).stem if profile.endswith('.csv') else profile}_{controller}"


class _Progress:
    """Follows the run's cycle and prints a line every 10 % (or every 15 s) from a background
    thread. It hears the supervisor's status (about once a second, and at the last cycle)
    through the launcher's watch (`launch.run(follow=...)`: no participant of its own), not the
    measurement: a reader of every measurement is one more destination of the loop's busiest
    writer and a process woken every cycle (without it a lockstep ECU run took 0.88-0.96 of the
    time: BENCHMARKS.md, "Three costs of a run, made smaller"). A run whose cycle stops advancing
    (engine_common.lockstep.StallWatch) it hands to `on_stall`."""

    def __init__(self, label: str, total: int, out, stall_s: float = 0.0, on_stall=None):
        self.label, self.total, self.out = label, total, out
        self.last_k = -1
        # no new cycle for stall_s (> 0) calls on_stall, once
        self.stall, self.on_stall = lockstep.StallWatch(stall_s), on_stall
        self._stop = threading.Event()

    def follow(self) -> dict:
        """launch.run's `follow`."""
        return {topics.SUPERVISOR_STATUS: (SupervisorStatus, self._on)}

    def _on(self, m) -> None:
        self.last_k = max(self.last_k, int(m.cycle))
        self.stall.saw(int(m.cycle), time.monotonic())

    def start(self) -> "_Progress":
        self.t0 = time.monotonic()
        self._reporter = threading.Thread(target=self._report, daemon=True)
        self._reporter.start()
        return self

    def _line(self, pct: int) -> None:
        print(f"[run] {self.label}: cycle {max(self.last_k, 0)}/{self.total} ({pct} %, "
              f"{time.monotonic() - self.t0:.0f} s)", file=self.out, flush=True)

    def _report(self) -> None:
        shown, t_shown = 0, time.monotonic()
        while not self._stop.wait(0.5):
            # a graph without the supervisor (a launch file's) is never heard, never judged
            if self.stall.stalled(time.monotonic()):
                self.on_stall()
            pct = int(100 * max(self.last_k, 0) / max(self.total, 1))
            if pct >= shown + 10 or (time.monotonic() - t_shown > 15 and self.last_k > 0):
                shown, t_shown = pct - pct % 10, time.monotonic()
                self._line(pct)
        # a run shorter than one report period still ends with where it got to
        pct = int(100 * max(self.last_k, 0) / max(self.total, 1))
        if pct > shown or shown == 0:
            self._line(pct)

    def stop(self, final: int | None = None) -> None:
        """`final`: the run's last cycle as its bag says (a listener that joined late, or a run
        shorter than discovery, may not have heard it)."""
        if final is not None:
            self.last_k = max(self.last_k, final)
        self._stop.set()
        self._reporter.join(5.0)


def run_one(profile: str, controller: str, out_dir: Path, cycles: int = 0, domain_id: int = 0,
            options: dict | None = None, launch_path: Path | None = None,
            timeout_s: float = 1800.0, out=sys.stderr, live: dict | None = None,
            stall_s: float = lockstep.STALL_S) -> Path:
    """One closed-loop run, recorded into out_dir/<profile>_<controller>; returns the bag.
    The graph is engine_common.loopgraph's; `launch_path`: a launch file's instead. live: the
    live view's host and port (the graph gains its bridge). stall_s: stop the run when no new
    cycle came for that long (0: never)."""
    options = dict(options or {})
    name = run_name(profile, controller)
    bag = out_dir / name
    if bag.exists():
        shutil.rmtree(bag)
    logs = out_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    total = load(profile, cycles=cycles or None).cycles
    speed, fq, soi, vgt = start_point(profile, cycles, options.get("maps_file", ""))
    try:
        spec = loopgraph.controller(controller)
        if launch_path is None:
            graph = closed_loop_graph(spec, profile, (speed, fq, soi, vgt), cycles=cycles,
                                      bag=str(bag), options={k: v for k, v in options.items()
                                                             if k in graph_options(spec)},
                                      live=live)
            desc = launch.from_specs(graph.nodes, f"loopgraph:{controller}")
        else:
            given = dict(controller=controller, profile=profile, cycles=str(cycles),
                         bag=str(bag), speed_rpm=repr(speed), fq_mg=repr(fq),
                         soi_cad_atdc=repr(soi), vgt_pct=repr(vgt),
                         **{k: str(v) for k, v in options.items()
                            if v and k in graph_options(spec)})
            if live is not None:
                given.update(live="true", live_host=str(live["host"]), live_port=str(live["port"]))
            os.environ[auth.KEY_ENV] = auth.new_key()   # the file's $(env ...) reads it
            desc = launch.load(launch_path, given)
    except (launch.LaunchError, ValueError, KeyError) as exc:
        raise RunError(f"{name}: {exc}") from None
    print(f"[run] {name}: {total} cycles, start {fq:.2f} mg / {soi:.2f} CAD / {vgt:.1f} % at "
          f"{speed:.0f} rpm (domain {domain_id}, log {logs / (name + '.log')})", file=out, flush=True)
    t0 = time.monotonic()
    timed_out = threading.Event()
    why_stopped = [""]

    def time_out(why: str = f"no end of run after {timeout_s:.0f} s") -> None:
        if not timed_out.is_set():
            why_stopped[0] = why
            timed_out.set()
            os.kill(os.getpid(), 15)

    progress = _Progress(name, total, out, stall_s, lambda: time_out(
        f"no new cycle for {stall_s:.0f} s (the graph stalled after cycle "
        f"{progress.last_k})")).start()
    with open(logs / f"{name}.log", "w") as log:
        watchdog = threading.Timer(timeout_s, time_out)
        watchdog.daemon = True
        watchdog.start()
        try:
            rc = launch.run(desc, domain_id, grace_s=10.0, out=log, follow=progress.follow())
        finally:
            watchdog.cancel()
            progress.stop(final_cycle(bag))
    if rc == 130 and not timed_out.is_set():
        raise KeyboardInterrupt    # Ctrl-C stops the whole job, not only this run
    if timed_out.is_set():
        raise RunError(f"{name}: {why_stopped[0]}: stopped (the bag keeps what was recorded; "
                       f"the nodes' output: {logs / (name + '.log')})")
    result, text = bag_outcome(bag)
    if rc == 1 and result == outcome.DEGRADED:
        raise DegradedRun(bag, text)   # the launch fails a run with misses: it did finish
    if rc != 0:
        tail = (logs / f"{name}.log").read_text().splitlines()[-15:]
        raise RunError(f"{name}: the launch ended with code {rc}; last lines of "
                       f"{logs / (name + '.log')}:\n" + "\n".join(tail))
    if result != outcome.DONE:
        raise DegradedRun(bag, text)
    print(f"[run] {name}: done in {time.monotonic() - t0:.0f} s -> {bag}", file=out, flush=True)
    return bag


def final_cycle(bag: Path) -> int | None:
    """The last cycle of the run recorded in `bag` (its final run status), if it has one."""
    try:
        status = last_status(BagReader(bag))
    except (BagError, OSError):
        return None
    return int(status.cycle) if status is not None and status.done else None


def bag_outcome(bag: Path) -> tuple[str, str]:
    """The recorded run's outcome (engine_common.outcome), from its bag."""
    try:
        return run_outcome(BagReader(bag))
    except BagError as exc:
        return outcome.ABORTED, f"aborted (its bag cannot be read: {exc})"


def _run_parallel(args, profiles: list[str], chosen: list[str], domain: int,
                  out: Path) -> tuple[list[Path], list[str]]:
    """Every (profile, controller) run as its own `engine-mpc run` process, args.jobs at a time,
    each in a domain of its own: a run takes a free slot j < jobs and runs in domain + j, so the
    job uses `jobs` domains, whatever its number of runs (a caller can reserve them). Returns
    (bags in the sequential order, failed runs). launch.run owns the process's signals, so a
    run is a process, not a thread."""
    exe = str(Path(sys.executable).parent / "engine-mpc")
    passed = []
    for flag in ("cycles", *loopgraph.all_options(), "launch_file"):
        v = getattr(args, flag)
        if v:
            passed += ["--" + flag.replace("_", "-"), str(v)]
    if args.allow_degraded:
        passed.append("--allow-degraded")
    passed += ["--stall-timeout", repr(args.stall_timeout)]
    todo = [(p, c) for p in profiles for c in chosen]
    running: dict = {}       # (profile, controller) -> (process, slot)
    rcs: dict = {}
    nxt = 0
    try:
        while nxt < len(todo) or running:
            while nxt < len(todo) and len(running) < args.jobs:
                p, c = todo[nxt]
                slot = min(set(range(args.jobs)) - {s for _, s in running.values()})
                print(f"[run] run {nxt + 1}/{len(todo)}: {c} on {p} (domain {domain + slot})",
                      file=sys.stderr, flush=True)
                running[(p, c)] = (subprocess.Popen(
                    [exe, "run", "--profiles", p, "--controllers", c, "--out", str(out),
                     "--no-compare", "--domain-id", str(domain + slot), *passed],
                    env=dict(os.environ, **{CHILD_ENV: "1"})), slot)
                nxt += 1
            time.sleep(0.2)
            for key, (proc, _) in list(running.items()):
                if proc.poll() is not None:
                    rcs[key] = proc.returncode
                    del running[key]
    except KeyboardInterrupt:
        for proc, _ in running.values():
            proc.wait(30)
        raise
    bags = [out / run_name(p, c) for p, c in todo if rcs.get((p, c)) == 0]
    failed = [run_name(p, c) for p, c in todo if rcs.get((p, c)) != 0]
    return bags, failed


def main(argv: list[str] | None = None) -> int:
    """the main job: closed-loop runs of every controller on each profile, then compare"""
    known = main_job_controllers()
    ap = argparse.ArgumentParser(prog="engine-mpc run", description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default=",".join(DEFAULT_PROFILES),
                    help="comma-separated built-in profile names or CSV files "
                         "(default: %(default)s)")
    ap.add_argument("--controllers", default=None,
                    help=f"comma-separated, from {','.join(controllers())} (default: those of "
                         f"{','.join(known)} that are available)")
    ap.add_argument("--out", default="bags/", help="folder of the bags (default: %(default)s)")
    ap.add_argument("--cycles", type=int, default=0, help="cycles per run (0: the whole profile)")
    # each controller's options, as its spec names and explains them
    for opt, text in loopgraph.all_options().items():
        ap.add_argument("--" + opt.replace("_", "-"), dest=opt, default=None,
                        help=text or f"the {opt} option of the controllers that take it")
    ap.add_argument("--launch-file", default=None,
                    help="run this launch file instead of the built graph (default: the built "
                         "graph, the same as share/engine_mpc/launch/closed_loop.launch.yaml)")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the runs (default: ROS_DOMAIN_ID, else one from the pid)")
    ap.add_argument("--compare-out", default=None, help="tables/figures folder (default: OUT/comparison)")
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--live", action="store_true",
                    help="serve each run to Foxglove while it runs (docs/live.md)")
    ap.add_argument("--live-host", default="127.0.0.1",
                    help="live view address (default %(default)s; 0.0.0.0 exposes the graph's "
                         "data to the network)")
    ap.add_argument("--live-port", type=int, default=8765, help="live view port (default %(default)s)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="runs at a time, each graph in its own domain (default 1; lockstep "
                         "results do not depend on it, execution times do: runs side by side "
                         "share the cores)")
    ap.add_argument("--allow-degraded", action="store_true",
                    help="compare runs that finished degraded too (marked in every table); "
                         "without it they are left out and the job exits 1")
    ap.add_argument("--stall-timeout", type=float, default=lockstep.STALL_S, metavar="S",
                    help="stop a run (it fails; the others go on) when no new cycle came for S "
                         "seconds after its first (default %(default)g; 0: never)")
    args = ap.parse_args(argv)
    if args.stall_timeout < 0:
        ap.error("--stall-timeout must be >= 0")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.jobs <= 1:
        # this process launches the graphs: their fork server imports beside the set-up below
        # (with --jobs, each run is a process of its own, which does the same)
        warm(loopgraph.COMMON_NODES, env=os.environ)
    domain = args.domain_id if args.domain_id is not None else default_domain()
    if domain < 0 or domain + max(args.jobs, 1) - 1 > 232:
        print(f"engine-mpc run: error: domain {domain} with --jobs {args.jobs} leaves ROS' "
              "domains 0..232", file=sys.stderr)
        return 2
    options = {o: option_value(getattr(args, o)) for o in loopgraph.all_options()}
    profiles = [p for p in args.profiles.split(",") if p]
    if args.controllers is None:
        chosen = [c for c in known if not unavailable(c, options)]
        for c in known:
            if c not in chosen:
                print(f"[run] skipping {c}: {unavailable(c, options)}", file=sys.stderr)
    else:
        chosen = [c for c in args.controllers.split(",") if c]
        for c in chosen:
            why = unavailable(c, options)
            if why:
                print(f"engine-mpc run: error: cannot run '{c}': {why}", file=sys.stderr)
                return 2
    if not chosen:
        print("engine-mpc run: error: no controller available", file=sys.stderr)
        return 2
    for p in profiles:
        try:
            load(p)
        except ProfileError as exc:
            print(f"engine-mpc run: error: profile '{p}': {exc}", file=sys.stderr)
            return 2
    live = None
    if args.live:
        why = loopgraph.live_port_problem(args.live_host, args.live_port)
        if why:
            print(f"engine-mpc run: error: live view: {why}", file=sys.stderr)
            return 2
        live = dict(host=args.live_host, port=args.live_port)
        print(f"[run] live view: ws://{args.live_host}:{args.live_port} (Foxglove: open "
              "connection; each run reconnects)", file=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bags, failed = [], []
    t0 = time.monotonic()
    total = len(profiles) * len(chosen)
    launch_path = Path(args.launch_file) if args.launch_file else None
    if args.jobs < 1:
        print("engine-mpc run: error: --jobs must be >= 1", file=sys.stderr)
        return 2
    if args.jobs > 1 and live is not None:
        print("engine-mpc run: error: --live serves one run at a time: drop --jobs",
              file=sys.stderr)
        return 2
    if args.jobs > 1 and total > 1:
        try:
            bags, failed = _run_parallel(args, profiles, chosen, domain, out)
        except KeyboardInterrupt:
            print("engine-mpc run: interrupted (the runs under way say aborted in their bags)",
                  file=sys.stderr)
            return 130
    for i, (p, c) in enumerate(((p, c) for p in profiles for c in chosen
                                if args.jobs == 1 or total == 1), start=1):
        if not os.environ.get(CHILD_ENV):
            print(f"[run] run {i}/{total}: {c} on {p}", file=sys.stderr, flush=True)
        try:
            bags.append(run_one(p, c, out, args.cycles, domain, options, launch_path,
                                live=live, stall_s=args.stall_timeout))
        except KeyboardInterrupt:
            print(f"engine-mpc run: interrupted during {run_name(p, c)} (its bag says "
                  "aborted); the remaining runs are not started", file=sys.stderr)
            return 130
        except RunError as exc:   # the other runs still run and are compared
            print(f"engine-mpc run: error: {exc}", file=sys.stderr)
            failed.append(run_name(p, c))
        except DegradedRun as exc:
            if args.allow_degraded:
                print(f"[run] {exc} (compared, marked: --allow-degraded)", file=sys.stderr)
                bags.append(exc.bag)
            else:
                print(f"engine-mpc run: error: {exc}; left out of the comparison "
                      "(--allow-degraded takes it)", file=sys.stderr)
                failed.append(run_name(p, c))
    if not os.environ.get(CHILD_ENV):
        print(f"[run] {total - len(failed)} of {total} run(s) done in "
              f"{time.monotonic() - t0:.0f} s" + (f"; failed: {', '.join(failed)}" if failed
                                                  else ""), file=sys.stderr)
    rc = 1 if failed else 0
    if args.no_compare or not bags:
        return rc
    cmp_out = args.compare_out or str(out / "comparison")
    return compare_main([str(b) for b in bags] + ["--out", cmp_out]
                        + (["--allow-degraded"] if args.allow_degraded else [])) or rc
