"""The benchmark ECU in the lockstep closed loop: plant + reference + ECU, each its own process.

`python -m benchmark_ecu_node.closed_loop --profile paper_1500` runs one profile and prints the
DESIGN metrics (average NOx, load error, FQ, execution time). Tests use `ecu_graph` and `run`.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
from dataclasses import dataclass

from engine_common import metrics, topics
from engine_common.monitor import Collector
from engine_common.procgraph import NodeSpec, ProcessGraph
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   TorqueReference)

from .ecu import BenchmarkEcu
from .maps import load_maps


def ecu_graph(profile: str, cycles: int, monitor: str, ecu_params: dict | None = None,
              plant_params: dict | None = None) -> list[NodeSpec]:
    """The plant starts settled at the ECU's own command for the profile's row 0."""
    from engine_sim_node.reference import load
    prof = load(profile, cycles=cycles or None)
    ecu_params = dict(ecu_params or {})
    ecu = BenchmarkEcu(load_maps(ecu_params.get("maps_file") or None))
    n0, t0 = float(prof.speed_rpm[0]), float(prof.torque_ref_nm[0])
    fq, soi, vgt = ecu.command(n0, t0)
    plant = dict(expected_nodes=["reference_node", "benchmark_ecu_node", monitor],
                 initial_fq_mg=fq, initial_soi_cad_atdc=soi, initial_vgt_pct=vgt,
                 initial_speed_rpm=n0, command_source="ecu", **(plant_params or {}))
    return [NodeSpec("engine_sim_node", "engine_sim_node", plant),
            NodeSpec("reference_node", "reference_node", dict(profile=profile, cycles=cycles)),
            NodeSpec("benchmark_ecu_node", "benchmark_ecu_node", ecu_params)]


LISTEN = {topics.MEASUREMENT: EngineMeasurement, topics.REFERENCE: TorqueReference,
          topics.COMMAND: ActuatorCommand, topics.ECU_STATUS: ControllerStatus}


@dataclass
class RunResult:
    status: object
    codes: dict
    output: dict
    measurements: dict
    references: dict
    commands: dict
    statuses: dict

    def summary(self) -> dict:
        ks = sorted(k for k in self.measurements if k >= 1 and k in self.references)
        nox = [self.measurements[k].nox_ppm for k in ks]
        tq = [self.measurements[k].torque_nm for k in ks]
        ref = [self.references[k].torque_ref_nm for k in ks]
        fq = [self.measurements[k].fq_mg for k in ks]
        st = sorted(s.solve_time_ms for s in self.statuses.values())
        return {"cycles": len(ks), "cumulative_nox_ppm": sum(nox), "average_nox_ppm": statistics.mean(nox),
                "max_nox_ppm": max(nox), "load_error_pct": metrics.load_error_pct(tq, ref),
                "cumulative_fq_g": sum(fq) / 1000.0, "average_fq_mg": statistics.mean(fq),
                "exec_ms_mean": statistics.mean(st) if st else float("nan"),
                "exec_ms_p99": st[int(0.99 * (len(st) - 1))] if st else float("nan"),
                "exec_ms_max": st[-1] if st else float("nan"),
                "calibration": sorted({s.calibration for s in self.statuses.values()})}


def run(domain_id: int, profile: str, cycles: int = 0, ecu_params: dict | None = None,
        timeout: float = 600.0, monitor: str = "ecu_monitor") -> RunResult:
    specs = ecu_graph(profile, cycles, monitor, ecu_params)
    with Collector(domain_id, monitor, listen=LISTEN,
                   needs=[topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND]) as mon, \
            ProcessGraph(specs, domain_id) as graph:
        status = mon.wait_done(timeout, poll=lambda: _raise_if_dead(graph))
        # the last status may still be on its way when the run ends
        mon.spin_until(lambda: False, 0.3)
        codes = graph.wait(15.0)
        output = dict(graph.output)
        return RunResult(status, codes, output, mon.by_cycle(topics.MEASUREMENT),
                         mon.by_cycle(topics.REFERENCE), mon.by_cycle(topics.COMMAND),
                         mon.by_cycle(topics.ECU_STATUS))


def _raise_if_dead(graph: ProcessGraph) -> None:
    dead = graph.died()
    if dead:
        tail = "\n".join(f"[{n}] {line}" for n in dead for line in graph.output[n][-15:])
        raise RuntimeError(f"node(s) died: {', '.join(dead)}\n{tail}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmark_ecu_node.closed_loop",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="paper_1500")
    ap.add_argument("--cycles", type=int, default=0, help="0: the whole profile")
    ap.add_argument("--maps-file", default="")
    ap.add_argument("--domain-id", type=int, default=None)
    args = ap.parse_args(argv)
    domain = args.domain_id if args.domain_id is not None else 100 + os.getpid() % 100
    res = run(domain, args.profile, args.cycles,
              dict(maps_file=args.maps_file) if args.maps_file else None)
    if res.status is None:
        print("error: the run did not finish", file=sys.stderr)
        return 1
    s = res.summary()
    print(f"profile {args.profile}: {s['cycles']} cycles, calibration {', '.join(s['calibration'])}")
    print(f"  average NOx {s['average_nox_ppm']:.1f} ppm (cumulative {s['cumulative_nox_ppm']:.0f}, "
          f"max {s['max_nox_ppm']:.0f}); load error {s['load_error_pct']:.2f} %; average FQ "
          f"{s['average_fq_mg']:.2f} mg (cumulative {s['cumulative_fq_g']:.1f} g); execution "
          f"{1e3 * s['exec_ms_mean']:.1f} us mean, {1e3 * s['exec_ms_max']:.1f} us max")
    print(f"  run: {res.status.cycles} measurements, {res.status.misses} misses, "
          f"{res.status.rejected} rejected ({res.status.reason})")
    return 0 if res.status.misses == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
