"""`engine-mpc run`: the main job. For each profile and controller, launch the closed-loop graph
(ros_ws/launch/closed_loop.launch.yaml, lockstep, recorded by bag_recorder into
OUT/<profile>_<controller>/), then compare the bags (OUT/comparison/).

Every run starts from the same steady state: the benchmark ECU's map command at the profile's
row 0.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import sys
import threading
import time
from pathlib import Path

from . import launch

REPO = Path(__file__).resolve().parents[3]
LAUNCH_FILE = REPO / "ros_ws" / "launch" / "closed_loop.launch.yaml"
CONTROLLERS = ("ecu", "nmpc", "imitation")
DEFAULT_PROFILES = ("paper_1500", "paper_1200")


class RunError(Exception):
    """A run that cannot start or did not finish; the message says which and why."""


def default_artifact() -> Path:
    from nmpc_node.lstm.evaluate import DEFAULT_ARTIFACT
    return Path(DEFAULT_ARTIFACT)


def default_policy() -> Path:
    from imitation_node.policy import DEFAULT_POLICY
    return Path(DEFAULT_POLICY)


def unavailable(controller: str, artifact: Path | None = None, policy: Path | None = None) -> str:
    """Why a controller cannot run here ('' when it can)."""
    def exe(name: str) -> bool:
        try:
            launch.resolve_executable(name)
            return True
        except FileNotFoundError:
            return False
    if controller == "ecu":
        return "" if exe("benchmark_ecu_node") else "benchmark_ecu_node is not installed"
    if controller == "nmpc":
        if not (exe("nmpc_node") and exe("state_estimator_node")):
            return "nmpc_node / state_estimator_node are not installed"
        art = artifact or default_artifact()
        return "" if (art / "model.json").exists() else f"no LSTM model artifact at {art}"
    if controller == "imitation":
        if not exe("imitation_node") or importlib.util.find_spec("imitation_node") is None \
                or importlib.util.find_spec("imitation_node.imitation_node") is None:
            return "the imitation controller (src/imitation_node: imitation_node) is not built yet"
        pol = policy or default_policy()
        return "" if (pol / "policy.json").exists() else f"no imitation policy artifact at {pol}"
    return f"unknown controller '{controller}' (known: {', '.join(CONTROLLERS)})"


def start_point(profile: str, cycles: int, maps_file: str = "") -> tuple[float, float, float, float]:
    """(speed, FQ, SOI, VGT): the benchmark ECU's command at the profile's row 0."""
    from benchmark_ecu_node.ecu import BenchmarkEcu
    from benchmark_ecu_node.maps import load_maps
    from engine_sim_node.reference import load
    prof = load(profile, cycles=cycles or None)
    n0, t0 = float(prof.speed_rpm[0]), float(prof.torque_ref_nm[0])
    fq, soi, vgt = BenchmarkEcu(load_maps(maps_file or None)).command(n0, t0)
    return n0, float(fq), float(soi), float(vgt)


def run_name(profile: str, controller: str) -> str:
    return f"{Path(profile).stem if profile.endswith('.csv') else profile}_{controller}"


class _Progress:
    """Counts measurements in the run's domain from a background thread and prints a line every
    10 % (or every 15 s)."""

    def __init__(self, domain_id: int, label: str, total: int, out):
        self.label, self.total, self.out = label, total, out
        self.count, self.last_k = 0, -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, args=(domain_id,), daemon=True)

    def _spin(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from engine_interfaces.msg import EngineMeasurement

        from . import qos, topics
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        node = rclpy.create_node("run_progress", context=ctx)
        node.create_subscription(EngineMeasurement, topics.MEASUREMENT, self._on, qos.LOCKSTEP)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            while not self._stop.is_set():
                ex.spin_once(timeout_sec=0.1)
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    def _on(self, m) -> None:
        self.last_k = max(self.last_k, int(m.cycle))

    def start(self) -> "_Progress":
        self._thread.start()
        self.t0 = time.monotonic()
        threading.Thread(target=self._report, daemon=True).start()
        return self

    def _report(self) -> None:
        shown, t_shown = 0, time.monotonic()
        while not self._stop.wait(0.5):
            pct = int(100 * max(self.last_k, 0) / max(self.total, 1))
            if pct >= shown + 10 or (time.monotonic() - t_shown > 15 and self.last_k > 0):
                shown, t_shown = pct - pct % 10, time.monotonic()
                print(f"[run] {self.label}: cycle {max(self.last_k, 0)}/{self.total} ({pct} %, "
                      f"{time.monotonic() - self.t0:.0f} s)", file=self.out, flush=True)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def run_one(profile: str, controller: str, out_dir: Path, cycles: int = 0, domain_id: int = 0,
            artifact: Path | None = None, maps_file: str = "", launch_file: Path = LAUNCH_FILE,
            policy: Path | None = None,
            timeout_s: float = 1800.0, out=sys.stderr) -> Path:
    """Launch one closed-loop run, recorded into out_dir/<profile>_<controller>; returns the bag."""
    from engine_sim_node.reference import load
    name = run_name(profile, controller)
    bag = out_dir / name
    if bag.exists():
        shutil.rmtree(bag)
    logs = out_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    total = load(profile, cycles=cycles or None).cycles
    speed, fq, soi, vgt = start_point(profile, cycles, maps_file)
    given = dict(controller=controller, profile=profile, cycles=str(cycles), bag=str(bag),
                 speed_rpm=repr(speed), fq_mg=repr(fq), soi_cad_atdc=repr(soi), vgt_pct=repr(vgt),
                 maps_file=maps_file)
    if artifact is not None:
        given["artifact"] = str(artifact)
    if policy is not None:
        given["policy"] = str(policy)
    try:
        desc = launch.load(launch_file, given)
    except launch.LaunchError as exc:
        raise RunError(f"{name}: {exc}") from None
    print(f"[run] {name}: {total} cycles, start {fq:.2f} mg / {soi:.2f} CAD / {vgt:.1f} % at "
          f"{speed:.0f} rpm (domain {domain_id}, log {logs / (name + '.log')})", file=out, flush=True)
    t0 = time.monotonic()
    progress = _Progress(domain_id, name, total, out).start()
    with open(logs / f"{name}.log", "w") as log:
        watchdog = threading.Timer(timeout_s, lambda: os.kill(os.getpid(), 15))
        watchdog.daemon = True
        watchdog.start()
        try:
            rc = launch.run(desc, domain_id, grace_s=10.0, out=log)
        finally:
            watchdog.cancel()
            progress.stop()
    if rc != 0:
        tail = (logs / f"{name}.log").read_text().splitlines()[-15:]
        raise RunError(f"{name}: the launch ended with code {rc}; last lines of "
                       f"{logs / (name + '.log')}:\n" + "\n".join(tail))
    print(f"[run] {name}: done in {time.monotonic() - t0:.0f} s -> {bag}", file=out, flush=True)
    return bag


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="engine-mpc run", description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", default=",".join(DEFAULT_PROFILES),
                    help="comma-separated built-in profile names or CSV files "
                         "(default: %(default)s)")
    ap.add_argument("--controllers", default=None,
                    help="comma-separated, from ecu,nmpc,imitation (default: those available)")
    ap.add_argument("--out", default="bags/", help="folder of the bags (default: %(default)s)")
    ap.add_argument("--cycles", type=int, default=0, help="cycles per run (0: the whole profile)")
    ap.add_argument("--artifact", default=None, help="LSTM model artifact (default: the committed one)")
    ap.add_argument("--policy", default=None,
                    help="imitation policy artifact (default: the committed one)")
    ap.add_argument("--maps-file", default="", help="ECU map file (default: the committed maps)")
    ap.add_argument("--launch-file", default=str(LAUNCH_FILE))
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the runs (default: ROS_DOMAIN_ID, else one from the pid)")
    ap.add_argument("--compare-out", default=None, help="tables/figures folder (default: OUT/comparison)")
    ap.add_argument("--no-compare", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get("ROS_DOMAIN_ID") or 100 + os.getpid() % 100)
    artifact = Path(args.artifact).resolve() if args.artifact else None
    policy = Path(args.policy).resolve() if args.policy else None
    profiles = [p for p in args.profiles.split(",") if p]
    if args.controllers is None:
        controllers = [c for c in CONTROLLERS if not unavailable(c, artifact, policy)]
        for c in CONTROLLERS:
            if c not in controllers:
                print(f"[run] skipping {c}: {unavailable(c, artifact, policy)}", file=sys.stderr)
    else:
        controllers = [c for c in args.controllers.split(",") if c]
        for c in controllers:
            why = unavailable(c, artifact, policy)
            if why:
                print(f"engine-mpc run: error: cannot run '{c}': {why}", file=sys.stderr)
                return 2
    if not controllers:
        print("engine-mpc run: error: no controller available", file=sys.stderr)
        return 2
    from engine_sim_node.reference import ProfileError, load
    for p in profiles:
        try:
            load(p)
        except ProfileError as exc:
            print(f"engine-mpc run: error: profile '{p}': {exc}", file=sys.stderr)
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bags, failed = [], []
    t0 = time.monotonic()
    total = len(profiles) * len(controllers)
    for i, (p, c) in enumerate(((p, c) for p in profiles for c in controllers), start=1):
        print(f"[run] run {i}/{total}: {c} on {p}", file=sys.stderr, flush=True)
        try:
            bags.append(run_one(p, c, out, args.cycles, domain, artifact, args.maps_file,
                                Path(args.launch_file), policy))
        except RunError as exc:   # the other runs still run and are compared
            print(f"engine-mpc run: error: {exc}", file=sys.stderr)
            failed.append(run_name(p, c))
    print(f"[run] {total - len(failed)} of {total} run(s) done in {time.monotonic() - t0:.0f} s"
          + (f"; failed: {', '.join(failed)}" if failed else ""), file=sys.stderr)
    rc = 1 if failed else 0
    if args.no_compare or not bags:
        return rc
    from .compare import main as compare_main
    cmp_out = args.compare_out or str(out / "comparison")
    return compare_main([str(b) for b in bags] + ["--out", cmp_out]) or rc
