"""`benchmark_ecu_node`: the benchmark ECU, a feed-forward map controller in the lockstep graph.

Command k+1 = maps(speed and torque demand of reference k+1), sent once it holds measurement k
and reference k+1 (pure feed-forward: the measurement only paces the loop and, with the
intake-temperature correction on, gives the manifold temperature). Publishes /engine/command
(source "ecu"), /ecu/status (solve time, the maps' hash as `calibration`) and /diagnostics.
"""
from __future__ import annotations

import time

from engine_common import topics
from engine_common.controller import Control, LockstepController, Stream
from engine_common.graph import Param, declare_params, run_node
from engine_interfaces.msg import EngineMeasurement, TorqueReference

from .ecu import P_AMB_REF_PA, SOI_PER_K, BenchmarkEcu, Corrections
from .maps import MapError, load_maps

PARAMS = (
    Param("maps_file", "", "calibration map file (YAML); empty: the committed maps",
          read_only=True),
    Param("intake_temperature_correction", False,
          "retard/advance SOI with the measured intake-manifold temperature vs. calibration"),
    Param("soi_per_k", SOI_PER_K, "intake-temperature correction gain [CAD per K]", (0.0, 1.0)),
    Param("ambient_pressure_correction", False,
          "scale the full-load FQ with ambient pressure (smoke limit at altitude)"),
    Param("ambient_pressure_pa", P_AMB_REF_PA, "ambient pressure (barometric sensor) [Pa]",
          (50_000.0, 110_000.0)),
    Param("source", "ecu", "source field of the commands"),
)


class BenchmarkEcuNode(LockstepController):
    def __init__(self):
        super().__init__("benchmark_ecu_node", "ecu", {
            "measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 1),
            "reference": Stream(topics.REFERENCE, TorqueReference, 0)}, what="feed-forward maps")
        p = declare_params(self, PARAMS)
        try:
            maps = load_maps(p["maps_file"] or None)
        except MapError as exc:
            self.get_logger().error(f"maps refused: {exc}")
            self.finish(2)
            return
        corr = Corrections(intake_temperature=p["intake_temperature_correction"],
                           ambient_pressure=p["ambient_pressure_correction"],
                           soi_per_k=p["soi_per_k"])
        self.core = BenchmarkEcu(maps, corr)
        self.p_amb = p["ambient_pressure_pa"]
        self.source = p["source"]
        self.calibration = self.core.calibration
        self.start_lockstep()
        on = [n for n, f in (("intake temperature", corr.intake_temperature),
                             ("ambient pressure", corr.ambient_pressure)) if f]
        # printed, not only logged: every result names the calibration it was measured against
        print(f"benchmark ECU: calibration {maps.hash} ({maps.path}); corrections: "
              f"{', '.join(on) or 'off'}", flush=True)

    def compute(self, cycle: int, inputs: dict) -> Control:
        meas, ref = inputs["measurement"], inputs["reference"]
        t0 = time.perf_counter()
        fq, soi, vgt = self.core.command(ref.speed_rpm, ref.torque_ref_nm, meas.t_man_k,
                                         self.p_amb)
        solve_ms = (time.perf_counter() - t0) * 1e3
        return Control((fq, soi, vgt), status=dict(solve_time_ms=solve_ms),
                       diagnostics={"solve_time_ms": f"{solve_ms:.4f}", "fq_mg": f"{fq:.3f}",
                                    "soi_cad_atdc": f"{soi:.3f}", "vgt_pct": f"{vgt:.3f}"})


def main(args=None) -> int:
    return run_node(BenchmarkEcuNode, args, prog="benchmark_ecu_node",
                    description=__doc__.strip(), params=PARAMS)
