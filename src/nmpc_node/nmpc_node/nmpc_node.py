"""`nmpc_node`: the LSTM-NMPC. Answers state k (/nmpc/state), measurement k and reference k+1
(/reference) with command k+1 on /controller/nmpc/command, and publishes /nmpc/status every
cycle and /diagnostics at 1 Hz and on a change of level. The move penalty starts from the
command the plant applied at k (the measurement says which), so taking over from the fallback
ECU is bumpless.

Weights, bounds and solver settings are parameters (params file or `param set` live); a bad value
is refused with the reason. On a solver failure, a refused/NaN state or a blown budget the node
sends the last good command (or the safe one), says why in its status and resets its warm start.
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np
from rcl_interfaces.msg import SetParametersResult

from engine_common import topics
from engine_common.controller import (Control, LockstepController, Stream, safe_command,
                                      safe_command_params)
from engine_common.graph import Param, declare_params, run_node
from engine_common.levels import Level
from engine_interfaces.msg import EngineMeasurement, LstmState, TorqueReference
from engine_lstm.artifact import ArtifactError, load_artifact

from .config import ConfigError, NmpcConfig, config_of
from .names import STATE
from .controller import NmpcController


def params_of(cfg: NmpcConfig) -> tuple:
    """The node's parameters, the settings' defaults those of `cfg` (its controller's)."""
    return (
        Param("artifact", "", "LSTM model artifact folder (empty: the committed model)",
              read_only=True),
        Param("budget_ms", 0.0, "real-time mode: wall-clock budget per solve, 0 for none "
              "(lockstep runs are capped by max_sqp_iter only)", (0.0, 10_000.0), live=True),
        *safe_command_params(live=True),
        Param("fail_cycles", [], "fault injection for tests: make the solver fail at these "
              "cycles"),
    ) + tuple(Param(f.name, getattr(cfg, f.name), f.metadata["doc"], f.metadata["range"],
                    live=True) for f in fields(NmpcConfig))


PARAMS = params_of(config_of("nmpc"))
SPEED_PARAMS = params_of(config_of("nmpc_speed"))


class NmpcNode(LockstepController):
    normal = "solving normally"
    CONTROLLER = "nmpc"    # command source and status topic /<name>/status
    MODEL = "paper"        # the committed model run when `artifact` is empty
    PARAMS = PARAMS        # its settings' defaults: its controller's configuration

    def __init__(self):
        super().__init__("nmpc_node", self.CONTROLLER, {
            "state": Stream(STATE, LstmState, 1),
            "measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 1),
            "reference": Stream(topics.REFERENCE, TorqueReference, 0)}, what="LSTM-NMPC")
        # the core (CasADi) loads with the node, not with --help
        from .core import NmpcCore
        self._core_cls = NmpcCore
        p = declare_params(self, self.PARAMS)
        self.p = p
        try:
            self.art = load_artifact(p["artifact"] or self.MODEL)
            self.cfg = NmpcConfig(**{f.name: p[f.name] for f in fields(NmpcConfig)})
            fail_cycles = [int(c) for c in p["fail_cycles"]]
        except (ArtifactError, ConfigError, ValueError) as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        self.ctrl = NmpcController(NmpcCore(self.art, self.cfg), self._safe(), p["budget_ms"],
                                   fail_cycles)
        self.calibration = self.art.identity
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.start_lockstep()
        core = self.ctrl.core
        if core.solver_note:
            self.get_logger().warn(core.solver_note)
        self.get_logger().info(f"LSTM model {self.art.identity}; solver {core.solver_used} "
                               f"({core.prob.compiled_how}); horizon {self.cfg.horizon}/"
                               f"{self.cfg.control_horizon}")

    def _safe(self):
        return safe_command(self.p)

    # -- live tuning: validate on a copy, swap only when the whole change is good -----------
    def on_set_parameters(self, params) -> SetParametersResult:
        names = {f.name for f in fields(NmpcConfig)}
        changes = {q.name: q.value for q in params if q.name in names}
        others = {q.name: q.value for q in params if q.name not in names and q.name in self.p}
        if changes:
            try:
                cfg = self.cfg.replace(**changes)
                core = self._core_cls(self.art, cfg)
            except (ConfigError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.cfg, self.ctrl.core = cfg, core
            self.get_logger().info(f"NMPC settings changed: {changes}")
            if core.solver_note:
                self.get_logger().warn(core.solver_note)
        self.p.update(others)     # budget and safe command apply from the next cycle
        self.ctrl.budget_ms = self.p["budget_ms"]
        self.ctrl.safe = np.asarray(self._safe(), float)
        return SetParametersResult(successful=True)

    def compute(self, cycle: int, inputs: dict) -> Control:
        state, ref, meas = inputs["state"], inputs["reference"], inputs["measurement"]
        applied = None if meas.cycle == 0 else (meas.fq_mg, meas.soi_cad_atdc, meas.vgt_pct)
        t_ref = [ref.torque_ref_nm]
        if self.cfg.use_preview:
            t_ref += list(ref.torque_ref_preview_nm)
        # the speed over the horizon: the preview where the reference has one (bags recorded
        # before TorqueReference version 2 have none: the speed is held)
        speed = [ref.speed_rpm] + (list(ref.speed_preview_rpm) if self.cfg.use_preview else [])
        bias = (state.torque_bias_nm, state.p_man_bias_pa, state.nox_bias_ppm)
        d = self.ctrl.step(cycle, state.x, t_ref, bias, speed, state.refused,
                           state.reason, state.cycle, applied=applied)
        level = Level.WARN if d.warn else Level.OK
        return Control(tuple(d.u), level, d.reason, NmpcController.status_fields(d),
                       {"solve_time_ms": f"{d.solve_time_ms:.3f}",
                        "iterations": d.result.iterations if d.result else 0,
                        "status": d.result.status if d.result else "held"})


class SpeedAwareNmpcNode(NmpcNode):
    """The controller `nmpc_speed`, the default NMPC: the same node, on the speed-aware model
    and the default configuration (config.DEFAULT)."""
    CONTROLLER = "nmpc_speed"
    MODEL = "speed_aware"
    PARAMS = SPEED_PARAMS


def main(args=None) -> int:
    return run_node(NmpcNode, args, prog="nmpc_node", description=__doc__.strip(), params=PARAMS)


def main_speed(args=None) -> int:
    return run_node(SpeedAwareNmpcNode, args, prog="nmpc_speed_node",
                    description=__doc__.strip(), params=SPEED_PARAMS)
