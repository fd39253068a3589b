"""`engine-mpc reproduce`: the paper's pipeline from nothing, resumable. Steps: datagen ->
train-model -> calibrate-ecu -> the speed-aware model (datagen over 1000-2000 rpm, training) ->
the speed specialists (1200 and 1800 rpm; not with --quick) -> identify-lpv (and scheduled on speed) -> imitation data
and training -> run + compare.

A step is skipped when its outputs exist and its stamp (a hash of its command, its input files
and the source code of the package that implements it) is current. Without --quick the steps
write the committed artifacts (LSTM model, ECU maps, bags/); --quick uses tiny sizes and writes
only into a scratch folder.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from benchmark_ecu_node.maps import default_maps_path
from engine_lstm.artifact import DEFAULT_ARTIFACT, SPEED_ARTIFACT
from imitation_node.policy import DEFAULT_POLICY, SPEED_POLICY
from lpv_mpc_node.model import DEFAULT_MODEL, SPEED_MODEL

from .cli import commands

# The workspace the pipeline writes into (data/, bags/, build/, docs/): the folder it is run
# from, as `engine-mpc run` writes bags/ there. The committed model, maps and policy are written
# where their packages load them from (a source checkout: src/).
REPO = Path.cwd()
QUICK_OUT = Path("build") / "reproduce-quick"


def _code(module: str) -> Path:
    """The source folder (or file) of a module, wherever its package is installed."""
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        raise RuntimeError(f"module {module} is not installed")
    origin = Path(spec.origin)
    return origin.parent if origin.name == "__init__.py" else origin


@dataclass
class Step:
    name: str
    argv: list[str]                                   # engine-mpc subcommand and its arguments
    outputs: list[Path]
    inputs: list[Path] = field(default_factory=list)  # files whose content the result depends on
    code: list[Path] = field(default_factory=list)    # source folders whose change invalidates it


def _hash_path(h, p: Path) -> None:
    if p.is_dir():
        for f in sorted(q for q in p.rglob("*") if q.is_file() and "__pycache__" not in q.parts
                        and not q.name.endswith(".pyc")):
            h.update(str(f.relative_to(p)).encode())
            h.update(f.read_bytes())
    elif p.exists():
        h.update(p.read_bytes())
    else:
        h.update(b"<missing>")


def stamp_of(step: Step) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(step.argv).encode())
    for p in step.inputs + step.code:
        h.update(str(p).encode())
        _hash_path(h, p)
    return h.hexdigest()[:16]


def plan(quick: bool, out: Path) -> list[Step]:
    """The pipeline's steps; quick: tiny sizes, everything under out."""
    COMMANDS = commands()
    esm_code = [_code("engine_sim_node")]
    lstm_code = [_code("engine_lstm")]
    ecu_code = [_code(f"benchmark_ecu_node.{m}") for m in ("calibrate", "ecu", "maps")] + [
        _code("engine_sim_node.esm")]
    graph_code = [_code(m) for m in ("engine_common", "ros_tools", "engine_sim_node",
                                     "engine_lstm", "benchmark_ecu_node", "nmpc_node",
                                     "imitation_node", "engine_mpc")]
    lpv = "identify-lpv" in COMMANDS
    if lpv:
        graph_code.append(_code("lpv_mpc_node"))
        lpv_code = [_code(f"lpv_mpc_node.{m}") for m in ("model", "identify")]
    if quick:
        data, art = out / "esm_dataset.npz", out / "lstm"
        maps, bags = out / "ecu_maps.yaml", out / "bags"
        datagen = ["datagen", "--cycles", "2000", "--segment-cycles", "500", "--seed", "0",
                   "--out", str(data), "--no-progress"]
        train = ["train-model", "--data", str(data), "--out", str(art), "--epochs", "40",
                 "--window", "100", "--stride", "25", "--warmup", "20", "--lr", "0.005",
                 "--threads", "1",
                 "--no-progress"]
        calib = ["calibrate-ecu", "--coarse", "--out", str(maps), "--no-png"]
        run = ["run", "--cycles", "60", "--out", str(bags), "--artifact", str(art),
               "--maps-file", str(maps), "--jobs", "2"]
        lpv_model = out / "lpv"
        identify = ["identify-lpv", "--data", str(data), "--out", str(lpv_model),
                    "--lstm-artifact", str(art)]
    else:
        data, art = REPO / "data" / "esm_dataset.npz", Path(DEFAULT_ARTIFACT)
        maps, bags = default_maps_path(), REPO / "bags"
        datagen = ["datagen", "--seed", "0", "--out", str(data), "--no-progress"]
        train = ["train-model", "--data", str(data), "--out", str(art), "--threads", "2"]
        calib = ["calibrate-ecu"]
        run = ["run", "--out", str(bags)]
        if lpv:
            lpv_model = Path(DEFAULT_MODEL)
            identify = ["identify-lpv", "--data", str(data), "--out", str(lpv_model)]
    steps = [Step("datagen", datagen, [data], [], esm_code),
             Step("train-model", train, [art / "model.json"], [data], lstm_code),
             Step("calibrate-ecu", calib, [maps], [], ecu_code)]
    # the speed-aware model: datagen's speed schedule over 1000-2000 rpm, speed as a 4th input
    if quick:
        sdata, sart = out / "esm_speed.npz", out / "lstm_speed"
        sgen = ["datagen", "--cycles", "2000", "--segment-cycles", "500", "--seed", "0",
                "--speed-range", "1000", "2000", "--out", str(sdata), "--no-progress"]
        strain = ["train-model", "--data", str(sdata), "--out", str(sart), "--speed-input"] + \
            train[train.index("--out") + 2:]
    else:
        sdata, sart = REPO / "data" / "esm_speed.npz", Path(SPEED_ARTIFACT)
        sgen = ["datagen", "--seed", "0", "--cycles", "160000", "--speed-range", "1000", "2000",
                "--out", str(sdata), "--no-progress"]
        strain = ["train-model", "--data", str(sdata), "--out", str(sart), "--speed-input",
                  "--threads", "1"]
    steps += [Step("datagen-speed", sgen, [sdata], [], esm_code),
              Step("train-model-speed", strain, [sart / "model.json"], [sdata], lstm_code)]
    run += ["--speed-artifact", str(sart)]
    # the speed specialists (benchmark models of `bench sweep`): the paper's recipe at one
    # speed; not in --quick, whose runs do not use them
    if not quick:
        for n in (1200, 1800):
            d, a_n = REPO / "data" / f"esm_{n}.npz", DEFAULT_ARTIFACT.parent / f"specialist_{n}"
            steps += [Step(f"datagen-{n}", ["datagen", "--seed", "0", "--speed-rpm", str(n),
                                            "--out", str(d), "--no-progress"], [d], [], esm_code),
                      Step(f"train-model-{n}", ["train-model", "--data", str(d), "--out",
                                                str(a_n), "--threads", "1"],
                           [a_n / "model.json"], [d], lstm_code)]
    lpv_inputs = []
    if lpv:
        # the LPV model: the same data set as the LSTM; its validation compares with the LSTM
        steps.append(Step("identify-lpv", identify, [lpv_model / "model.json"],
                          [data, art / "model.json", art / "weights.npz"], lpv_code))
        # the LPV model scheduled on load and speed, on the speed-aware LSTM's data set: the
        # fair linear baseline, the main job's LPV-MPC (and `engine-mpc bench pareto`'s)
        slpv = out / "lpv_speed" if quick else Path(SPEED_MODEL)
        steps.append(Step("identify-lpv-speed",
                          ["identify-lpv", "--data", str(sdata), "--speed-degree", "1", "--out",
                           str(slpv), "--lstm-artifact", str(sart)], [slpv / "model.json"],
                          [sdata, sart / "model.json", sart / "weights.npz"], lpv_code))
        run += ["--lpv-model", str(slpv)]
        lpv_inputs = [slpv / "model.json"]
    # the imitation pipeline (src/imitation_node): NMPC runs on random references, then training
    if "collect-imitation" in COMMANDS and "train-imitation" in COMMANDS:
        idir = out / "imitation" if quick else REPO / "bags" / "imitation"
        table = idir / "imitation_table.npz"
        if quick:
            policy = out / "policy"
            collect = ["collect-imitation", "--seconds", "20", "--segment-seconds", "10",
                       "--out", str(idir), "--artifact", str(art), "--no-progress"]
            train_i = ["train-imitation", "--data", str(table), "--out", str(policy),
                       "--epochs", "3", "--window", "40", "--stride", "10", "--warmup", "10",
                       "--no-progress"]
        else:
            policy = Path(DEFAULT_POLICY)
            collect = ["collect-imitation", "--out", str(idir), "--artifact", str(art)]
            train_i = ["train-imitation", "--data", str(table), "--out", str(policy)]
        imit_code = [_code("imitation_node")]
        steps += [Step("collect-imitation", collect, [table],
                       [art / "model.json", art / "weights.npz"], imit_code + graph_code),
                  Step("train-imitation", train_i, [policy / "policy.json"], [table],
                       imit_code + lstm_code)]
        run += ["--policy", str(policy)]
        run_inputs = [policy / "policy.json", policy / "weights.npz"]
        # the clone of the default NMPC (nmpc_speed): its recorded table, then DAgger rounds
        sdir = out / "imitation_speed" if quick else REPO / "bags" / "imitation_speed"
        if quick:
            spolicy = out / "policy_speed"
            dag = ["--seconds", "20", "--segment-seconds", "10", "--dagger", "1",
                   "--train-epochs", "3", "--train-window", "40", "--train-stride", "10",
                   "--train-warmup", "10", "--no-progress"]
        else:
            # the committed clone's rounds (docs/imitation.md, "DAgger")
            spolicy, dag = Path(SPEED_POLICY), ["--dagger", "1", "--dagger-seconds", "1000",
                                                "--train-epochs", "200"]
        steps.append(Step("dagger-imitation-speed",
                          ["collect-imitation", "--teacher", "nmpc_speed", "--out", str(sdir),
                           "--artifact", str(sart), "--policy-out", str(spolicy)] + dag,
                          [spolicy / "policy.json"], [sart / "model.json", sart / "weights.npz"],
                          imit_code + graph_code + lstm_code))
        run += ["--speed-policy", str(spolicy)]
        run_inputs += [spolicy / "policy.json", spolicy / "weights.npz"]
    else:
        run_inputs = []
    steps.append(Step("run", run, [bags / "comparison" / "results.md"],
                      [art / "model.json", art / "weights.npz", sart / "model.json",
                       sart / "weights.npz", maps] + run_inputs + lpv_inputs,
                      graph_code))
    return steps


def execute(steps: list[Step], stamps: Path, force: bool = False, out=sys.stderr) -> int:
    stamps.mkdir(parents=True, exist_ok=True)
    exe = str(Path(sys.executable).parent / "engine-mpc")
    t_all = time.monotonic()
    for i, s in enumerate(steps, start=1):
        stamp_file = stamps / f"{s.name}.stamp"
        want = stamp_of(s)
        current = stamp_file.exists() and stamp_file.read_text().strip() == want
        if current and all(p.exists() for p in s.outputs) and not force:
            print(f"[reproduce] {i}/{len(steps)} {s.name}: current, skipped", file=out, flush=True)
            continue
        print(f"[reproduce] {i}/{len(steps)} {s.name}: engine-mpc {' '.join(s.argv)}", file=out,
              flush=True)
        t0 = time.monotonic()
        stamp_file.unlink(missing_ok=True)
        rc = subprocess.call([exe, *s.argv])
        if rc != 0:
            print(f"engine-mpc reproduce: error: step {s.name} failed (exit code {rc})",
                  file=sys.stderr)
            return 1
        missing = [str(p) for p in s.outputs if not p.exists()]
        if missing:
            print(f"engine-mpc reproduce: error: step {s.name} did not write {', '.join(missing)}",
                  file=sys.stderr)
            return 1
        stamp_file.write_text(stamp_of(s) + "\n")   # inputs may be outputs of this very step
        print(f"[reproduce] {s.name}: done in {time.monotonic() - t0:.0f} s", file=out, flush=True)
    print(f"[reproduce] pipeline complete in {time.monotonic() - t_all:.0f} s", file=out)
    return 0


def main(argv: list[str] | None = None) -> int:
    """rebuild every artifact from nothing: data, model, ECU maps, runs (resumable)"""
    ap = argparse.ArgumentParser(prog="engine-mpc reproduce", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="tiny sizes (2,000 cycles, 40 short epochs, coarse maps, 60-cycle runs) into a "
                         "scratch folder")
    ap.add_argument("--out", default=None,
                    help=f"scratch folder of --quick (default: {QUICK_OUT}); the "
                         "full pipeline keeps its stamps here (default: build/reproduce)")
    ap.add_argument("--force", action="store_true", help="rerun every step")
    ap.add_argument("--dry-run", action="store_true", help="show the steps and whether each is current")
    args = ap.parse_args(argv)
    out = Path(args.out or (REPO / QUICK_OUT if args.quick else REPO / "build" / "reproduce")).resolve()
    if args.quick:
        committed = [REPO / "src", REPO / "bags" / "reference", REPO / "docs"] + [
            _code(m).resolve() for m in ("engine_sim_node", "engine_lstm", "benchmark_ecu_node",
                                         "nmpc_node", "imitation_node")]
        if any(out == c or c in out.parents for c in committed):
            print(f"engine-mpc reproduce: error: --quick writes into a scratch folder, not into "
                  f"{out}", file=sys.stderr)
            return 2
    out.mkdir(parents=True, exist_ok=True)
    steps = plan(args.quick, out)
    if args.dry_run:
        for s in steps:
            f = out / ".stamps" / f"{s.name}.stamp"
            ok = f.exists() and f.read_text().strip() == stamp_of(s) and all(p.exists() for p in s.outputs)
            print(f"{s.name:18s} {'current' if ok else 'to run':8s} engine-mpc {' '.join(s.argv)}")
        return 0
    return execute(steps, out / ".stamps", args.force)
