"""`engine-mpc demo`: a short lockstep closed loop of the plant, the reference player and a
fixed-command controller, each its own process in an isolated ROS domain."""
from __future__ import annotations

import argparse
import sys

from engine_common import topics
from engine_common.loopgraph import closed_loop_graph, live_port_problem
from engine_common.monitor import Collector
from engine_common.procgraph import NodeSpec, ProcessGraph, default_domain

from .reference import ProfileError, load
from .spec import FIXED


def demo_graph(profile: str, cycles: int, command: tuple[float, float, float], speed_rpm: float,
               extra_plant: dict | None = None, extra_fixed: dict | None = None,
               monitor: str = "demo_monitor", live: dict | None = None) -> list[NodeSpec]:
    """The closed loop of engine_common.loopgraph with the fixed-command controller, started
    settled at `command`, heard by one monitor: the plant alone, so unsupervised (the fixed
    node talks to the plant directly)."""
    fq, soi, vgt = command
    return closed_loop_graph(FIXED, profile, (speed_rpm, fq, soi, vgt), cycles=cycles,
                             monitors=[monitor], plant=extra_plant, supervised=False, live=live,
                             node_params={
                                 "fixed_command_node": dict(fq_mg=fq, soi_cad_atdc=soi,
                                                            vgt_pct=vgt, **(extra_fixed or {}))}
                             ).nodes


def main(argv: list[str] | None = None) -> int:
    """short closed-loop demo of the plant with a fixed command"""
    ap = argparse.ArgumentParser(prog="engine-mpc demo", description=__doc__)
    ap.add_argument("--cycles", type=int, default=300, help="cycles to run (default 300)")
    ap.add_argument("--profile", default="paper_1500", help="reference profile (default paper_1500)")
    ap.add_argument("--fq-mg", type=float, default=46.0)
    ap.add_argument("--soi-cad-atdc", type=float, default=2.0)
    ap.add_argument("--vgt-pct", type=float, default=85.0)
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the graph (default: derived from the process id)")
    ap.add_argument("--every", type=int, default=25, help="print every N-th cycle")
    ap.add_argument("--timeout", type=float, default=300.0, help="give up after this many seconds")
    ap.add_argument("--live", action="store_true",
                    help="serve the plant to Foxglove on ws://127.0.0.1:LIVE_PORT (docs/live.md)")
    ap.add_argument("--live-port", type=int, default=8765)
    ap.add_argument("--realtime", action="store_true",
                    help="run the plant on the wall clock (the pace to watch it live at)")
    args = ap.parse_args(argv)
    try:
        prof = load(args.profile, cycles=args.cycles)
    except ProfileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    domain = args.domain_id if args.domain_id is not None else default_domain()
    cmd = (args.fq_mg, args.soi_cad_atdc, args.vgt_pct)
    print(f"plant demo: fixed command FQ {cmd[0]:g} mg, SOI {cmd[1]:g} CAD aTDC, VGT {cmd[2]:g} %"
          f" against '{prof.name}' for {prof.cycles} cycles (ROS domain {domain}, "
          f"{'real time' if args.realtime else 'lockstep'})")
    live = None
    if args.live:
        why = live_port_problem("127.0.0.1", args.live_port)
        if why:
            print(f"error: live view: {why}", file=sys.stderr)
            return 2
        live = dict(host="127.0.0.1", port=args.live_port)
        print(f"live view: ws://127.0.0.1:{args.live_port} (Foxglove: open connection)")
    specs = demo_graph(args.profile, prof.cycles, cmd, float(prof.speed_rpm[0]), live=live,
                       extra_plant=dict(mode="realtime") if args.realtime else None)
    graph = ProcessGraph(specs, domain, echo=None)
    with Collector(domain, "demo_monitor") as mon, graph:
        printed = set()
        header = f"{'cycle':>6} {'T_ref Nm':>9} {'T_out Nm':>9} {'P_man kPa':>10} {'NOx ppm':>8} " \
                 f"{'lambda':>7} {'BSFC g/kWh':>11}"
        print(header)
        refs = {}

        def show():
            for r in mon.messages[topics.REFERENCE]:
                refs[r.cycle] = r.torque_ref_nm
            for m in mon.messages[topics.MEASUREMENT]:
                if m.cycle in printed or (m.cycle % args.every and m.cycle != prof.cycles):
                    continue
                printed.add(m.cycle)
                print(f"{m.cycle:>6} {refs.get(m.cycle, prof.torque_ref_nm[m.cycle]):>9.1f} {m.torque_nm:>9.1f} "
                      f"{m.p_man_pa / 1e3:>10.1f} {m.nox_ppm:>8.1f} {m.air_lambda:>7.2f} "
                      f"{m.bsfc_g_per_kwh:>11.1f}", flush=True)
            dead = graph.died()
            if dead:
                raise RuntimeError(f"node(s) died: {', '.join(dead)}")
        try:
            status = mon.wait_done(args.timeout, poll=show)
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            for name in graph.died():
                print("\n".join(f"[{name}] {line}" for line in graph.output[name][-20:]),
                      file=sys.stderr)
            return 1
        show()
        if status is None:
            print("error: the run did not finish in time", file=sys.stderr)
            return 1
        print(f"run done: {status.cycles} measurements, {status.misses} misses, "
              f"{status.rejected} rejected commands ({status.reason})")
        print("This is the plant alone on a fixed command; `engine-mpc run` compares the "
              "controllers.")
        return 0 if status.misses == 0 and "final" in status.reason else 1
