"""`engine-mpc eval-imitation`: train and validation NRMSE [%] of the policy per output, open loop
over the recorded inputs (teacher-forced features from the table exported from the bags, the
policy's own recurrent state from zero at each sequence start). `--closed-loop PROFILE` also runs
the imitation graph and the NMPC graph on PROFILE and compares NOx, load error and FQ.
"""
from __future__ import annotations

import argparse
import json
import sys

from engine_common.metrics import closed_loop_summary
from engine_common.procgraph import default_domain
from engine_lstm.artifact import DEFAULT_ARTIFACT, load_artifact
from engine_sim_node.reference import load
from nmpc_node.closed_loop import NmpcLoop
from nmpc_node.config import NmpcConfig

from .graphs import run_graph
from .policy import DEFAULT_POLICY, PolicyError, load_policy
from .train import DEFAULT_TABLE, load_table, split_nrmse

PAPER = {"train": {"fq": 2.12, "soi": 4.55, "vgt": 4.90},
         "validation": {"fq": 2.47, "soi": 9.98, "vgt": 12.46}}


def core_loop(profile: str, cycles: int | None, use_preview: bool) -> dict:
    """The NMPC's closed loop of the pure cores (nmpc_node.closed_loop; the graph's cycle
    convention and cores, no DDS), summarised as every closed-loop run is."""
    prof = load(profile, cycles=cycles)
    log = NmpcLoop(load_artifact(DEFAULT_ARTIFACT), NmpcConfig(use_preview=use_preview),
                   prof).run().arrays()
    s = closed_loop_summary(log["torque"], log["torque_ref"], log["nox"], log["u"][:, 0],
                            log["solve_ms"])
    return dict(s, how="pure-core loop")


def closed_loop(profile: str, cycles: int | None, domain: int, policy: str) -> dict:
    imi, *_ = run_graph("imitation", profile, cycles, domain, policy=policy)
    imi["how"] = "lockstep graph"
    try:
        nmpc, *_ = run_graph("nmpc", profile, cycles, domain + 1)
        nmpc["how"] = "lockstep graph"
    except RuntimeError as exc:   # the graph failed: the same cores without DDS, and say so
        print(f"warning: {exc}; NMPC figures from the pure-core loop instead", file=sys.stderr)
        nmpc = core_loop(profile, cycles, use_preview=True)
        nmpc["how"] = f"pure-core loop (the graph failed: {str(exc)[:120]})"
    teacher = core_loop(profile, cycles, use_preview=False)
    return {"profile": profile, "imitation": imi, "nmpc": nmpc, "teacher_no_preview": teacher,
            "nox_change_pct": 100.0 * (imi["avg_nox_ppm"] - nmpc["avg_nox_ppm"])
            / nmpc["avg_nox_ppm"],
            "load_error_change_points": imi["load_error_pct"] - nmpc["load_error_pct"],
            "fq_change_pct": 100.0 * (imi["avg_fq_mg"] - nmpc["avg_fq_mg"]) / nmpc["avg_fq_mg"]}


def main(argv: list[str] | None = None) -> int:
    """NRMSE of the imitation policy; closed loop against the NMPC"""
    ap = argparse.ArgumentParser(prog="engine-mpc eval-imitation", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_TABLE), help="table from collect-imitation")
    ap.add_argument("--policy", default=str(DEFAULT_POLICY), help="policy artifact folder")
    ap.add_argument("--closed-loop", metavar="PROFILE", default="",
                    help="also run imitation and NMPC graphs on this profile (e.g. paper_1500)")
    ap.add_argument("--cycles", type=int, default=0, help="closed loop: first N cycles (0: all)")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        art = load_policy(a.policy)
        tab = load_table(a.data)
    except (PolicyError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res = split_nrmse(art, tab)
    out = dict(res, policy=art.identity, rows={"train": int((~tab.validation).sum()),
                                               "validation": int(tab.validation.sum())})
    if a.closed_loop:
        domain = a.domain_id if a.domain_id is not None else default_domain(60, 40)
        try:
            out["closed_loop"] = closed_loop(a.closed_loop, a.cycles or None, domain, a.policy)
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"policy {art.identity}: NRMSE [%] (paper in brackets)")
    print("| split | FQ | SOI | VGT |\n|---|---|---|---|")
    for split in ("train", "validation"):
        r, p = res[split], PAPER[split]
        cells = [("constant" if r[k] is None else f"{r[k]:.2f}") + f" ({p[k]:.2f})"
                 for k in ("fq", "soi", "vgt")]
        print(f"| {split} | " + " | ".join(cells) + " |")
    if a.closed_loop:
        c = out["closed_loop"]
        print(f"\nclosed loop on {c['profile']} ({c['imitation']['cycles']} cycles)")
        print("| controller | avg NOx ppm | load error % | avg FQ mg | exec mean ms |")
        print("|---|---|---|---|---|")
        for name in ("nmpc", "teacher_no_preview", "imitation"):
            m = c[name]
            print(f"| {name} | {m['avg_nox_ppm']:.1f} | {m['load_error_pct']:.2f} | "
                  f"{m['avg_fq_mg']:.2f} | {m['exec_mean_ms']:.3f} |")
        print(f"imitation vs NMPC: NOx {c['nox_change_pct']:+.2f} %, load error "
              f"{c['load_error_change_points']:+.2f} points, FQ {c['fq_change_pct']:+.2f} %")
    return 0
