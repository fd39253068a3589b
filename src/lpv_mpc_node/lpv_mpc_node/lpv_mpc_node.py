"""`lpv_mpc_node`: the LPV-MPC. Answers measurement k (/engine/measurement) and reference k+1
(/reference, with its preview) with command k+1 on /controller/lpv/command, and publishes
/lpv/status every cycle and /diagnostics (msgs.DiagnosticsRate: 1 Hz and on a change).

Each cycle it freezes the LPV model at the measured load, predicts the horizon from the measured
history (with the filtered output bias, offset-free as the NMPC), and solves the NMPC's problem
as one QP. On a failed QP or a refused measurement it sends the last good command (or the safe
one), says why in its status. Weights and bounds are parameters, tunable live.
"""
from __future__ import annotations

import time
from dataclasses import fields

import numpy as np
from rcl_interfaces.msg import SetParametersResult

from engine_common import topics
from engine_common.controller import (Control, LockstepController, Stream, safe_command,
                                      safe_command_params)
from engine_common.graph import Param, declare_params, run_node
from engine_common.levels import Level
from engine_interfaces.msg import EngineMeasurement, TorqueReference

from .core import SCHEDULED, ConfigError, LpvConfig, LpvController, LpvEstimator, LpvMpcCore
from .model import CONTROLLER_MODEL, LpvModelError, load_model

_DEFAULT = SCHEDULED     # the controller's configuration: the settings' defaults
CONFIG_PARAMS = tuple(Param(f.name, getattr(_DEFAULT, f.name), f.metadata["doc"],
                            f.metadata["range"], live=True) for f in fields(LpvConfig))
PARAMS = (
    Param("lpv_model", "", "LPV model folder (empty: the committed one scheduled on load and "
          "speed)", read_only=True),
    *safe_command_params(live=True),
    Param("fail_cycles", [], "fault injection for tests: make the QP fail at these cycles"),
) + CONFIG_PARAMS


class LpvMpcNode(LockstepController):
    normal = "solving normally"

    def __init__(self):
        super().__init__("lpv_mpc_node", "lpv", {
            "measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 1),
            "reference": Stream(topics.REFERENCE, TorqueReference, 0)}, what="LPV-MPC")
        self._core_cls = LpvMpcCore
        p = self.p = declare_params(self, PARAMS)
        try:
            self.model = load_model(p["lpv_model"] or CONTROLLER_MODEL)
            self.cfg = LpvConfig(**{f.name: p[f.name] for f in fields(LpvConfig)})
            fail_cycles = [int(c) for c in p["fail_cycles"]]
        except (LpvModelError, ConfigError, ValueError) as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        self.est = LpvEstimator(self.model, self.cfg.bias_filter)
        self.ctrl = LpvController(LpvMpcCore(self.model, self.cfg), self._safe(), fail_cycles)
        self.calibration = self.model.identity()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.start_lockstep()
        s = self.model.structure
        self.get_logger().info(f"LPV model {self.calibration} (ARX na={s.na} nb={s.nb}, degree "
                               f"{s.degree} in load); QP {self.cfg.qp_solver}; horizon "
                               f"{self.cfg.horizon}/{self.cfg.control_horizon}")

    def _safe(self):
        return safe_command(self.p)

    def on_set_parameters(self, params) -> SetParametersResult:
        names = {f.name for f in fields(LpvConfig)}
        changes = {q.name: q.value for q in params if q.name in names}
        others = {q.name: q.value for q in params if q.name not in names and q.name in self.p}
        if changes:
            try:
                cfg = self.cfg.replace(**changes)
                core = self._core_cls(self.model, cfg)
            except (ConfigError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.cfg, self.ctrl.core = cfg, core
            self.est.alpha = cfg.bias_filter
            self.get_logger().info(f"LPV-MPC settings changed: {changes}")
        self.p.update(others)
        self.ctrl.safe = np.asarray(self._safe(), float)
        return SetParametersResult(successful=True)

    def compute(self, cycle: int, inputs: dict) -> Control:
        m, ref = inputs["measurement"], inputs["reference"]
        t0 = time.perf_counter()
        hist = self.est.update(m.cycle, (m.fq_mg, m.soi_cad_atdc, m.vgt_pct),
                               (m.torque_nm, m.p_man_pa, m.nox_ppm), m.speed_rpm)
        applied = None if m.cycle == 0 else (m.fq_mg, m.soi_cad_atdc, m.vgt_pct)
        t_ref = [ref.torque_ref_nm] + (list(ref.torque_ref_preview_nm) if self.cfg.use_preview
                                       else [])
        d = self.ctrl.step(cycle, hist, t_ref, applied=applied)
        # the whole cycle's compute: history, prediction, QP
        d.solve_time_ms = 1e3 * (time.perf_counter() - t0)
        level = Level.WARN if d.warn else Level.OK
        return Control(tuple(float(v) for v in d.u), level, d.reason,
                       LpvController.status_fields(d),
                       {"solve_time_ms": f"{d.solve_time_ms:.3f}",
                        "status": d.result.status if d.result else "held"})


def main(args=None) -> int:
    return run_node(LpvMpcNode, args, prog="lpv_mpc_node", description=__doc__.strip(),
                    params=PARAMS)
