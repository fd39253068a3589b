"""DAgger rounds for the imitation policy (`collect-imitation --dagger N`).

Round 0 is the recorded table of the NMPC driving (collect-imitation). Each round r >= 1 trains
a policy on the table so far, runs that clone in the closed loop of the pure cores (ESM plant,
LSTM estimator of the teacher's model, the NMPC with the node's fault policy,
nmpc_node.closed_loop) on random profiles not used before, labels every state the clone visits
with the NMPC's answer there (solved from the estimator's state of the clone's run, with the
clone's applied command as the move penalty's reference), adds those rows and trains again.
The clone drives, so the rows are the states the clone reaches, which the teacher's own runs do
not show it. The same rows, the same table format: `train-imitation` reads the aggregate.
"""
from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from engine_common import metrics
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import NmpcConfig, config_of

from .core import ImitationCore
from .features import features
from .policy import PolicyArchitecture
from .segments import START, profile_for_seconds
from .train import train

# the random profiles of round r, segment i: seeds no round-0 segment uses (those are seed + i
# and their retries seed + i + 1000 j)
SEED_BASE = 50_000


def round_seed(seed: int, rnd: int, i: int) -> int:
    return SEED_BASE + seed + 100 * rnd + i


def rollout(policy, lstm_art, profile, start, cfg=None):
    """The clone drives one profile; returns (rows dict, summary of the run)."""
    cfg = replace(cfg or NmpcConfig(), use_preview=False)   # the teacher sees reference k+1
    loop = NmpcLoop(lstm_art, cfg, profile, initial=start)
    clone = ImitationCore(policy)

    def drive(k1, out, t_ref, speed):
        return clone.step(out.torque_nm, out.nox_ppm, out.p_man_pa, t_ref, speed).u
    log = loop.run(drive=drive)
    meas = np.array(log.meas)
    x = np.column_stack(features(meas[:, 0], meas[:, 1], meas[:, 2], np.array(log.torque_ref),
                                 np.array(log.speed)))
    y = np.array(log.label)
    u = np.array(log.u)
    summary = metrics.closed_loop_summary(log.torque, log.torque_ref, log.nox, u[:, 0], [])
    summary["label_gap"] = {n: float(np.mean(np.abs(u[:, i] - y[:, i])))
                            for i, n in enumerate(("fq_mg", "soi_cad_atdc", "vgt_pct"))}
    return dict(x=x, y=y, held=np.array(log.held), speed=np.array(log.speed)), summary


def aggregate(table: dict, rows: list[dict], durations: list[float], train_fraction: float):
    """table plus the rows of one round: new segments after the table's; the last part of the
    round's engine time validates, as in round 0."""
    seg0 = int(table["segment"].max()) + 1
    t0 = float(table["time_s"].max())
    total = sum(durations)
    out = {k: [np.asarray(v)] for k, v in table.items()}
    t_start = 0.0
    for j, (r, dur) in enumerate(zip(rows, durations)):
        n = len(r["x"])
        t_rel = t_start + np.cumsum(120.0 / r["speed"]) - 120.0 / r["speed"]
        val = t_rel >= train_fraction * total
        seg = np.full(n, seg0 + j)
        out["x"].append(r["x"])
        out["y"].append(r["y"])
        out["time_s"].append(t0 + t_rel)
        out["segment"].append(seg)
        out["sequence"].append(2 * seg + val.astype(int))
        out["cycle"].append(np.arange(n))
        out["validation"].append(val)
        out["held"].append(r["held"])
        t_start += dur
    return {k: np.concatenate(v) for k, v in out.items()}


def run_rounds(table_path: Path, out: Path, rounds: int, lstm_art, seconds: float,
               segment_seconds: float, seed: int, train_fraction: float, policy_out: Path,
               train_kwargs: dict, log=print, cfg=None) -> list[dict]:
    """The DAgger rounds after round 0 (table_path); writes each round's table and policy under
    `out` and the final policy to policy_out; returns the per-round report. cfg: the teacher's
    NMPC settings (its controller's configuration, nmpc_node.config.config_of)."""
    d = np.load(table_path, allow_pickle=False)
    settings = json.loads(str(d["settings_json"]))
    if cfg is None:      # the teacher that recorded the table (its identity names it)
        cfg = config_of(settings.get("teacher", {}).get("controller", "nmpc"))
    table = {k: d[k] for k in d.files if k != "settings_json"}
    out.mkdir(parents=True, exist_ok=True)
    arch = PolicyArchitecture(train_kwargs.pop("n_fc", 32), train_kwargs.pop("n_lstm", 32))
    report = []
    path = table_path
    for rnd in range(1, rounds + 2):
        t0 = time.monotonic()
        final = rnd == rounds + 1
        pol_dir = policy_out if final else out / f"policy_round{rnd - 1}"
        pol = train(str(path), str(pol_dir), arch, progress=False, **train_kwargs)
        entry = dict(round=rnd - 1, table=str(path), rows=int(len(table["x"])),
                     policy=str(pol_dir), policy_identity=pol.identity,
                     train_s=round(time.monotonic() - t0, 1),
                     validation_nrmse_pct=pol.metrics["nrmse_pct"]["validation"])
        log(f"[dagger] round {rnd - 1}: policy {pol.identity} trained on {entry['rows']} rows "
            f"in {entry['train_s']:.0f} s")
        if final:
            report.append(entry)
            break
        n_seg = int(np.ceil(seconds / segment_seconds - 1e-9))
        rows, durs, runs = [], [], []
        t1 = time.monotonic()
        for i in range(n_seg):
            s = round_seed(seed, rnd, i)
            prof, dur = profile_for_seconds(min(segment_seconds, seconds - i * segment_seconds), s)
            r, summary = rollout(pol, lstm_art, prof, START, cfg)
            rows.append(r)
            durs.append(dur)
            runs.append(dict(seed=s, cycles=prof.cycles, avg_nox_ppm=summary["avg_nox_ppm"],
                             load_error_pct=summary["load_error_pct"],
                             label_gap=summary["label_gap"], held=int(r["held"].sum())))
        table = aggregate(table, rows, durs, train_fraction)
        path = out / f"imitation_table_round{rnd}.npz"
        s2 = dict(settings, dagger_round=rnd, rows=int(len(table["x"])),
                  validation_rows=int(table["validation"].sum()))
        np.savez(path, settings_json=json.dumps(s2), **table)
        entry.update(rollouts=runs, rollout_s=round(time.monotonic() - t1, 1))
        gap = np.mean([r["label_gap"]["fq_mg"] for r in runs])
        log(f"[dagger] round {rnd}: the clone drove {sum(r['cycles'] for r in runs)} cycles "
            f"({entry['rollout_s']:.0f} s); mean |FQ - teacher| {gap:.2f} mg; table {path}")
        report.append(entry)
        (out / "dagger.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "dagger.json").write_text(json.dumps(report, indent=1) + "\n")
    return report

