"""`engine-mpc collect-imitation`: run the LSTM-NMPC on the `random` profile as a lockstep graph
(plant, reference, estimator, NMPC, bag_recorder; one process each), record every run as a bag,
and export the policy's training table from the bags.

The run is cut into segments of `--segment-seconds` engine time, one bag each, each from the
plant's steady state: a segment whose bag is complete and was recorded by the same teacher (LSTM
hash, the hash of the NMPC's commands on a fixed loop, preview) is kept on a re-run (resumable; `collect.json` is written after
every segment). A segment whose graph fails is re-run on another seed (`--retries`), and the
failure is recorded. Rows are split by engine time: the first 80 % (1600 of 2000 s) train, the
rest validate, as in the paper.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from engine_common import lockstep, topics
from engine_common.bag import BagError, BagReader
from engine_common.loopgraph import closed_loop_graph
from engine_common.monitor import Collector
from engine_common.procgraph import ProcessGraph, default_domain
from engine_common.progress import bar as progress_bar
from engine_interfaces.msg import EngineMeasurement
from engine_lstm.artifact import ArtifactError, load_artifact
from engine_sim_node.reference import load as load_profile
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import config_of

from .dagger import run_rounds
from .features import FEATURE_NAMES, OUTPUT_NAMES, features
from .segments import START, profile_for_seconds
from .train import DEFAULTS

# The teacher gets what the policy gets: reference k+1 only (no preview). With a preview the NMPC
# moves up to 4 cycles before a torque step, which no function of the policy's inputs can
# reproduce (docs/imitation.md: the clone's error concentrates there).
COLLECT_PREVIEW = 0
# the teachers: the NMPC on the paper's model, or on the speed-aware one: the graph option that
# names its model, and the committed model it runs when none is named
TEACHERS = {"nmpc": "artifact", "nmpc_speed": "speed_artifact"}
TEACHER_MODELS = {"nmpc": "paper", "nmpc_speed": "speed_aware"}


def recorded(teacher: str = "nmpc") -> list[str]:
    """What a segment's bag holds. The labels are the teacher's own commands: where the
    supervisor forwarded the fallback ECU's (the NMPC held), the row is flagged held either
    way."""
    return [topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND,
            topics.controller_command(teacher), topics.controller_status(teacher),
            topics.RUN_STATUS, topics.SUPERVISOR_STATUS]
TABLE = "imitation_table.npz"


def graph_specs(bag_dir: Path, cycles: int, seed: int, speed0: float, artifact: str = "",
                preview: int = COLLECT_PREVIEW, teacher: str = "nmpc"):
    """engine_common.loopgraph's NMPC closed loop on the seeded `random` profile, recorded."""
    return closed_loop_graph(teacher, "random", (speed0, *START), cycles=cycles,
                             bag=str(bag_dir), record=recorded(teacher),
                             options={TEACHERS[teacher]: artifact}, preview=preview,
                             reference={"seed": seed}).nodes


def bag_is_complete(bag_dir: Path, cycles: int) -> bool:
    try:
        r = BagReader(bag_dir)
    except BagError:
        return False
    if not r.complete:
        return False
    meas = r.by_cycle(topics.MEASUREMENT)
    return len(meas) == cycles + 1 and max(meas) == cycles


class _GraphEnded(Exception):
    pass


def record_segment(bag_dir: Path, cycles: int, seed: int, speed0: float, domain: int,
                   timeout_s: float, progress: bool, artifact: str = "",
                   preview: int = COLLECT_PREVIEW, teacher: str = "nmpc",
                   stall_s: float = lockstep.STALL_S) -> float:
    """Run one segment's graph; returns its wall time. Raises RuntimeError on a failed run, and
    on a graph whose cycle stopped advancing for `stall_s` (a hung node): it is retried."""
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    specs = graph_specs(bag_dir, cycles, seed, speed0, artifact, preview, teacher)
    t0 = time.monotonic()
    bar = progress_bar(total=cycles, desc=bag_dir.name, unit="cycle", disable=not progress)
    with Collector(domain, "collect_progress", {topics.MEASUREMENT: EngineMeasurement},
                   needs=[]) as mon, ProcessGraph(specs, domain) as g:
        seen = [0]
        ended_at = [None]
        stall = lockstep.StallWatch(stall_s)

        def count():
            msgs = mon.messages[topics.MEASUREMENT]
            if msgs:
                seen[0] = max(seen[0], msgs[-1].cycle)
                stall.saw(msgs[-1].cycle, time.monotonic())
                msgs.clear()
            if stall.stalled(time.monotonic()):
                raise RuntimeError(f"segment {bag_dir.name}: no new cycle for {stall_s:.0f} s "
                                   f"(the graph stalled after cycle {seen[0]})")
            bar.update(max(0, min(seen[0], cycles) - bar.n))
            dead = g.died()
            if dead:
                raise RuntimeError(f"node(s) died: {dead}: "
                                   + " | ".join(g.output[dead[0]][-5:]))
            # every node gone but no run status heard (e.g. a missed latched sample): do not
            # wait for the timeout; the bag check below decides whether the segment is whole
            if all(c is not None for c in g.poll().values()):
                ended_at[0] = ended_at[0] or time.monotonic()
                if time.monotonic() - ended_at[0] > 5.0:
                    raise _GraphEnded()
        try:
            status = mon.wait_done(timeout_s, poll=count)
        except _GraphEnded:
            status = None
            if bag_is_complete(bag_dir, cycles):
                bar.close()
                return time.monotonic() - t0
            raise RuntimeError(f"segment {bag_dir.name}: every node exited without a run "
                               "status and the bag is incomplete")
        if status is None:
            raise RuntimeError(f"segment {bag_dir.name} did not finish in {timeout_s:.0f} s")
        codes = g.wait(60.0)
    bar.close()
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad or status.misses:
        raise RuntimeError(f"segment {bag_dir.name}: exit codes {bad}, misses {status.misses}")
    return time.monotonic() - t0


def export_table(bags: list[Path], train_seconds: float,
                 teacher: str = "nmpc") -> dict[str, np.ndarray]:
    """Rows k of every bag: features of measurement k and reference k+1 -> command k+1."""
    X, Y, T, SEG, CYC, HELD = [], [], [], [], [], []
    t_offset = 0.0
    for i, bag in enumerate(bags):
        r = BagReader(bag)
        meas = r.by_cycle(topics.MEASUREMENT)
        refs = r.by_cycle(topics.REFERENCE)
        mine = topics.controller_command(teacher)
        own = mine if mine in r.topics else topics.COMMAND   # older bags
        cmds = {c: m for c, m in r.by_cycle(own).items()}
        status = r.by_cycle(topics.controller_status(teacher))
        n = max(meas)
        missing = [k for k in range(1, n + 1) if k not in refs or k not in cmds] + \
                  [k for k in range(n) if k not in meas]
        if missing:
            raise BagError(f"{bag}: cycles missing from the recording: {missing[:10]}")
        k = np.arange(n)
        m = [meas[j] for j in k]
        f = features(np.array([x.torque_nm for x in m]), np.array([x.nox_ppm for x in m]),
                     np.array([x.p_man_pa for x in m]),
                     np.array([refs[j + 1].torque_ref_nm for j in k]),
                     np.array([refs[j + 1].speed_rpm for j in k]))
        X.append(np.column_stack(f))
        Y.append(np.array([(cmds[j + 1].fq_mg, cmds[j + 1].soi_cad_atdc, cmds[j + 1].vgt_pct)
                           for j in k]))
        t = np.array([x.header.stamp.sec + 1e-9 * x.header.stamp.nanosec for x in m])
        T.append(t_offset + t)
        t_offset += float(meas[n].header.stamp.sec + 1e-9 * meas[n].header.stamp.nanosec)
        SEG.append(np.full(n, i))
        CYC.append(k)
        HELD.append(np.array([bool(status[j + 1].held) if j + 1 in status else False
                              for j in k]))
    t = np.concatenate(T)
    val = t >= train_seconds
    seg = np.concatenate(SEG)
    return dict(x=np.concatenate(X), y=np.concatenate(Y), time_s=t, segment=seg,
                # a sequence never straddles the split: training windows stay on one side
                sequence=2 * seg + val.astype(int), cycle=np.concatenate(CYC),
                validation=val, held=np.concatenate(HELD))


# The teacher's identity is what it does: its commands on this closed loop (pure cores, the
# `random` profile, speed changes included, from START) stand for everything that computes them
IDENTITY_CYCLES = 60
IDENTITY_SEED = 20261224


def teacher_identity(artifact: str = "", teacher: str = "nmpc") -> dict:
    """What the recorded commands depend on: the LSTM model's identity and a hash of the NMPC's
    commands over a fixed closed loop (`nmpc_node.closed_loop.NmpcLoop`: the node's core, fault
    policy and estimator on the engine model, the settings the graph runs, reference k+1 only).
    A change of anything that computes them (the problem, a solver, the model's arithmetic, the
    plant) changes the hash; a file moved or a comment edited does not. A re-run with the same
    identity records the same data: the lockstep graph is deterministic (docs/design.md,
    "Numerics")."""
    try:
        art = load_artifact(artifact or TEACHER_MODELS[teacher])
    except ValueError:
        out = {"lstm": "", "nmpc_behaviour_sha256": ""}
    else:
        prof = load_profile("random", cycles=IDENTITY_CYCLES, seed=IDENTITY_SEED)
        cfg = config_of(teacher).replace(use_preview=False)
        log = NmpcLoop(art, cfg, prof, initial=START).run()
        h = hashlib.sha256()
        for part in (log.label, log.held, log.status):
            h.update(repr([np.asarray(v).tolist() for v in part]).encode())
        out = {"lstm": art.identity, "nmpc_behaviour_sha256": h.hexdigest()[:16]}
    if teacher != "nmpc":
        out["controller"] = teacher
    return out


def main(argv: list[str] | None = None) -> int:
    """run the NMPC graph on random references, record bags, export the table"""
    ap = argparse.ArgumentParser(prog="engine-mpc collect-imitation", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=2000.0, help="engine time to run [s]")
    ap.add_argument("--segment-seconds", type=float, default=400.0,
                    help="engine time per recorded segment (one bag each) [s]")
    ap.add_argument("--train-fraction", type=float, default=0.8,
                    help="the first part of the engine time that trains (default 0.8: 1600 s)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first segment's profile "
                    "(segment i uses seed + i)")
    ap.add_argument("--out", default="bags/imitation", help="folder for the bags and the table")
    ap.add_argument("--export-only", action="store_true", help="only export the table from the "
                    "bags already recorded")
    ap.add_argument("--artifact", default="", help="the NMPC's LSTM model folder (default: the "
                    "committed model)")
    ap.add_argument("--teacher", choices=sorted(TEACHERS), default="nmpc",
                    help="the NMPC to clone: nmpc (paper model) or nmpc_speed (speed-aware "
                         "model); --artifact is its model")
    ap.add_argument("--dagger", type=int, default=0, metavar="N",
                    help="after the recorded table, N DAgger rounds: train, let the clone drive "
                         "(pure cores), label its states with the NMPC, aggregate; the last "
                         "policy goes to --policy-out (docs/imitation.md)")
    ap.add_argument("--policy-out", default="",
                    help="with --dagger: the final policy's folder (required)")
    ap.add_argument("--dagger-seconds", type=float, default=0.0,
                    help="engine time the clone drives per DAgger round (default: --seconds)")
    for k in ("epochs", "window", "stride", "warmup"):
        ap.add_argument(f"--train-{k}", type=int, default=0,
                        help=f"with --dagger: the training's {k} (default: train-imitation's)")
    ap.add_argument("--preview", type=int, default=COLLECT_PREVIEW,
                    help="reference preview sent to the NMPC (default 0: the teacher sees what "
                    "the policy sees)")
    ap.add_argument("--retries", type=int, default=2, help="a segment whose graph fails (a node "
                    "died) is re-run this many times on another seed (seed + 1000 j)")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=7200.0, help="per segment [s]")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.seconds <= 0 or a.segment_seconds <= 0 or not 0 < a.train_fraction < 1:
        print("error: seconds and segment-seconds must be > 0, train-fraction in (0, 1)",
              file=sys.stderr)
        return 2
    if a.dagger < 0 or (a.dagger and not a.policy_out):
        print("error: --dagger N needs N >= 0 and --policy-out DIR", file=sys.stderr)
        return 2
    try:
        lstm_art = load_artifact(a.artifact or TEACHER_MODELS[a.teacher])
    except ArtifactError as exc:
        print(f"error: the teacher's model: {exc}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    n_seg = int(np.ceil(a.seconds / a.segment_seconds - 1e-9))
    domain = a.domain_id if a.domain_id is not None else default_domain(150, 50)
    teacher = teacher_identity(a.artifact, a.teacher)
    log = {"seconds": a.seconds, "segment_seconds": a.segment_seconds, "seed": a.seed,
           "preview": a.preview, "teacher": teacher, "segments": []}
    state = out / "collect.json"
    old = json.loads(state.read_text()) if state.exists() else {}
    done = {e["bag"]: e for e in old.get("segments", []) if "bag" in e}
    plan = []
    for i in range(n_seg):
        secs = min(a.segment_seconds, a.seconds - i * a.segment_seconds)
        bag = out / f"seg_{i:02d}"
        prev = done.get(bag.name, {})
        # a segment the NMPC graph could not finish was re-run on another seed: keep that seed
        seeds = [prev["seed"]] if prev.get("retried_from") is not None else []
        seeds += [s for s in (a.seed + i + 1000 * j for j in range(a.retries + 1))
                  if s not in seeds]
        entry = None
        for seed in seeds:
            prof, dur = profile_for_seconds(secs, seed)
            entry = dict(bag=bag.name, seed=seed, cycles=prof.cycles,
                         engine_seconds=round(dur, 2), teacher=teacher, preview=a.preview)
            if seed != a.seed + i:
                entry["retried_from"] = a.seed + i
            same = all(prev.get(k) == entry[k] for k in ("seed", "cycles", "teacher", "preview"))
            if (same or a.export_only) and bag_is_complete(bag, prof.cycles):
                entry.update(kept=True, **{k: prev[k] for k in ("wall_s", "ms_per_cycle")
                                           if k in prev})
                print(f"{bag.name}: complete ({prof.cycles} cycles), kept", file=sys.stderr)
                break
            if a.export_only:
                print(f"error: {bag} is missing or incomplete", file=sys.stderr)
                return 1
            print(f"{bag.name}: {prof.cycles} cycles = {dur:.1f} s engine time (seed {seed})",
                  file=sys.stderr)
            try:
                wall = record_segment(bag, prof.cycles, seed, float(prof.speed_rpm[0]), domain,
                                      a.timeout, not a.no_progress, a.artifact, a.preview,
                                      a.teacher)
            except RuntimeError as exc:
                print(f"error: {exc}", file=sys.stderr)
                log.setdefault("failures", []).append(
                    {"bag": bag.name, "seed": seed, "error": str(exc)[:300]})
                entry = None
                continue
            entry.update(wall_s=round(wall, 1), ms_per_cycle=round(1e3 * wall / prof.cycles, 2))
            print(f"{bag.name}: recorded in {wall:.0f} s ({entry['ms_per_cycle']} ms/cycle)",
                  file=sys.stderr)
            break
        rest = [e for e in old.get("segments", []) if e.get("bag", "") > bag.name]
        if entry is None:
            print(f"error: {bag.name}: the NMPC graph failed on every seed tried", file=sys.stderr)
            state.write_text(json.dumps(dict(log, segments=log["segments"] + rest), indent=2))
            return 1
        log["segments"].append(entry)
        plan.append((bag, prof, dur, entry["seed"]))
        # progress survives a crash: the next run keeps what is recorded
        state.write_text(json.dumps(dict(log, segments=log["segments"] + rest), indent=2) + "\n")
    total = sum(d for _, _, d, _ in plan)
    table = export_table([b for b, *_ in plan], a.train_fraction * total, a.teacher)
    settings = dict(log, train_seconds=a.train_fraction * total, engine_seconds=total,
                    features=list(FEATURE_NAMES), outputs=list(OUTPUT_NAMES),
                    rows=int(len(table["x"])), validation_rows=int(table["validation"].sum()),
                    held_commands=int(table["held"].sum()))
    np.savez(out / TABLE, settings_json=json.dumps(settings), **table)
    state.write_text(json.dumps(settings, indent=2) + "\n")
    print(f"wrote {out / TABLE}: {settings['rows']} rows ({total:.0f} s engine time), "
          f"{settings['validation_rows']} validation rows, {settings['held_commands']} held "
          f"NMPC commands")
    if a.dagger:
        kw = dict(DEFAULTS, threads=1)
        kw.update({k: getattr(a, f"train_{k}") for k in ("epochs", "window", "stride", "warmup")
                   if getattr(a, f"train_{k}")})
        report = run_rounds(out / TABLE, out / "dagger", a.dagger, lstm_art,
                            a.dagger_seconds or a.seconds, a.segment_seconds, a.seed,
                            a.train_fraction, Path(a.policy_out), kw,
                            log=lambda s: print(s, file=sys.stderr, flush=True),
                            cfg=config_of(a.teacher))
        print(f"wrote {a.policy_out}: DAgger round {report[-1]['round']} policy "
              f"{report[-1]['policy_identity']} ({report[-1]['rows']} rows); rounds in "
              f"{out / 'dagger' / 'dagger.json'}")
    return 0
