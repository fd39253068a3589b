"""The benchmark ECU in the lockstep closed loop: plant + reference + ECU, each its own process.

`python -m benchmark_ecu_node.closed_loop --profile paper_1500` runs one profile and prints the
closed-loop metrics (average NOx, load error, FQ, execution time). Tests use `ecu_graph` and `run`.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from engine_common import metrics, topics
from engine_common.loopgraph import closed_loop_graph
from engine_common.monitor import Collector
from engine_common.procgraph import NodeSpec, ProcessGraph, default_domain
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   TorqueReference)
from engine_sim_node.reference import load

from .ecu import BenchmarkEcu
from .maps import load_maps
from .spec import ECU

ECU_STATUS = ECU.status_topic


def ecu_graph(profile: str, cycles: int, monitor: str, ecu_params: dict | None = None,
              plant_params: dict | None = None) -> list[NodeSpec]:
    """engine_common.loopgraph's closed loop with the ECU, heard by `monitor`; the plant starts
    settled at the ECU's own command for the profile's row 0."""
    prof = load(profile, cycles=cycles or None)
    ecu_params = dict(ecu_params or {})
    maps_file = ecu_params.pop("maps_file", "")
    ecu = BenchmarkEcu(load_maps(maps_file or None))
    n0, t0 = float(prof.speed_rpm[0]), float(prof.torque_ref_nm[0])
    fq, soi, vgt = ecu.command(n0, t0)
    return closed_loop_graph(ECU, profile, (n0, fq, soi, vgt), cycles=cycles,
                             monitors=[monitor], options={"maps_file": maps_file},
                             plant=plant_params,
                             node_params={"benchmark_ecu_node": ecu_params}).nodes


LISTEN = {topics.MEASUREMENT: EngineMeasurement, topics.REFERENCE: TorqueReference,
          topics.COMMAND: ActuatorCommand, ECU_STATUS: ControllerStatus}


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
        """engine_common.metrics' closed-loop summary, and the calibrations heard."""
        s = metrics.run_summary(self.measurements, self.references, self.statuses)
        s["calibration"] = sorted({st.calibration for st in self.statuses.values()})
        return s


def run(domain_id: int, profile: str, cycles: int = 0, ecu_params: dict | None = None,
        timeout: float = 600.0, monitor: str = "ecu_monitor") -> RunResult:
    specs = ecu_graph(profile, cycles, monitor, ecu_params)
    with Collector(domain_id, monitor, listen=LISTEN,
                   # every topic it keeps: a fast run can end before a late match hears any
                   needs=[topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND,
                          ECU_STATUS]) as mon, \
            ProcessGraph(specs, domain_id) as graph:
        status = mon.wait_done(timeout, poll=lambda: _raise_if_dead(graph))
        # the last status may still be on its way when the run ends
        mon.spin_until(lambda: False, 0.3)
        codes = graph.wait(15.0)
        output = dict(graph.output)
        return RunResult(status, codes, output, mon.by_cycle(topics.MEASUREMENT),
                         mon.by_cycle(topics.REFERENCE), mon.by_cycle(topics.COMMAND),
                         mon.by_cycle(ECU_STATUS))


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
    domain = args.domain_id if args.domain_id is not None else default_domain()
    res = run(domain, args.profile, args.cycles,
              dict(maps_file=args.maps_file) if args.maps_file else None)
    if res.status is None:
        print("error: the run did not finish", file=sys.stderr)
        return 1
    s = res.summary()
    print(f"profile {args.profile}: {s['cycles']} cycles, calibration {', '.join(s['calibration'])}")
    print(f"  average NOx {s['avg_nox_ppm']:.1f} ppm (cumulative {s['cum_nox_ppm']:.0f}, "
          f"max {s['max_nox_ppm']:.0f}); load error {s['load_error_pct']:.2f} %; average FQ "
          f"{s['avg_fq_mg']:.2f} mg (cumulative {s['cum_fq_g']:.1f} g); execution "
          f"{1e3 * s['exec_mean_ms']:.1f} us mean, {1e3 * s['exec_max_ms']:.1f} us max")
    print(f"  run: {res.status.cycles} measurements, {res.status.misses} misses, "
          f"{res.status.rejected} rejected ({res.status.reason})")
    return 0 if res.status.misses == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
