"""`nmpc_node`: the LSTM-NMPC. Answers state k (/nmpc/state) and reference k+1 (/reference) with
command k+1 on /engine/command, and publishes /nmpc/status and /diagnostics every cycle.

Weights, bounds and solver settings are parameters (params file or `param set` live); a bad value
is refused with the reason. On a solver failure, a refused/NaN state or a blown budget the node
sends the last good command (or the safe one), says why in its status and resets its warm start.
"""
from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
from rcl_interfaces.msg import SetParametersResult

from engine_common import msgs, qos, topics
from engine_common.graph import GraphNode, Param, ReadyAnnouncer, declare_params, run_node
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.lockstep import LockstepJoin
from engine_interfaces.msg import ActuatorCommand, ControllerStatus, LstmState, TorqueReference

from .config import ConfigError, NmpcConfig
from .lstm.artifact import ArtifactError, load_artifact
from .lstm.evaluate import DEFAULT_ARTIFACT

_DEFAULT = NmpcConfig()
CONFIG_PARAMS = tuple(Param(f.name, getattr(_DEFAULT, f.name), f"NMPC setting (docs/nmpc.md)")
                      for f in fields(NmpcConfig))
PARAMS = (
    Param("artifact", str(DEFAULT_ARTIFACT), "LSTM model artifact folder", read_only=True),
    Param("budget_ms", 0.0, "real-time mode: wall-clock budget per solve, 0 for none "
          "(lockstep runs are capped by max_sqp_iter only)", (0.0, 10_000.0)),
    Param("safe_fq_mg", 30.0, "safe command sent when no good one exists yet", (FQ_MG.lo, FQ_MG.hi)),
    Param("safe_soi_cad_atdc", 6.0, "safe command: SOI", (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi)),
    Param("safe_vgt_pct", 85.0, "safe command: VGT", (VGT_PCT.lo, VGT_PCT.hi)),
    Param("fail_cycles", [], "fault injection for tests: make the solver fail at these cycles"),
) + CONFIG_PARAMS


class NmpcNode(GraphNode):
    def __init__(self):
        super().__init__("nmpc_node")
        from .ocp import NmpcCore
        self._core_cls = NmpcCore
        p = declare_params(self, PARAMS)
        self.p = p
        try:
            self.art = load_artifact(p["artifact"])
            self.cfg = NmpcConfig(**{f.name: p[f.name] for f in fields(NmpcConfig)})
            self.fail_cycles = {int(c) for c in p["fail_cycles"]}
        except (ArtifactError, ConfigError, ValueError) as exc:
            self.get_logger().error(f"refused: {exc}")
            self.finish(2)
            return
        self.core = NmpcCore(self.art, self.cfg)
        self.safe = np.array([p["safe_fq_mg"], p["safe_soi_cad_atdc"], p["safe_vgt_pct"]])
        self.last_good: np.ndarray | None = None
        self.last_status = None
        self.join = LockstepJoin({"state": 1, "reference": 0})
        self.pub = self.create_publisher(ActuatorCommand, topics.COMMAND, qos.LOCKSTEP)
        self.pub_status = self.create_publisher(ControllerStatus, topics.NMPC_STATUS, qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(msgs.DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.create_subscription(LstmState, topics.NMPC_STATE,
                                 lambda m: self.on_input("state", m), qos.LOCKSTEP)
        self.create_subscription(TorqueReference, topics.REFERENCE,
                                 lambda m: self.on_input("reference", m), qos.LOCKSTEP)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.announcer = ReadyAnnouncer(self, "controller", [topics.NMPC_STATE, topics.REFERENCE])
        self.exit_when_run_done()
        self.get_logger().info(f"LSTM model {self.art.identity}; solver {self.cfg.solver} "
                               f"({self.core.prob.compiled_how}); horizon {self.cfg.horizon}/"
                               f"{self.cfg.control_horizon}")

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
            self.cfg, self.core = cfg, core
            self.get_logger().info(f"NMPC settings changed: {changes}")
        self.p.update(others)     # budget and safe command are read at every cycle
        self.safe = np.array([self.p["safe_fq_mg"], self.p["safe_soi_cad_atdc"],
                              self.p["safe_vgt_pct"]])
        return SetParametersResult(successful=True)

    def on_input(self, stream: str, msg) -> None:
        res = self.join.offer(stream, msg.cycle, msg)
        if res.action == "repeat":
            cmd, status = res.output
            self.pub.publish(cmd)
            self.pub_status.publish(status)
        elif res.action == "compute":
            self.control(res.cycle, res.inputs["state"], res.inputs["reference"])

    def control(self, k1: int, state: LstmState, ref: TorqueReference) -> None:
        t = msgs.seconds(state.header.stamp)
        t_ref = [ref.torque_ref_nm]
        if self.cfg.use_preview:
            t_ref += list(ref.torque_ref_preview_nm)
        bias = (state.torque_bias_nm, state.p_man_bias_pa, state.nox_bias_ppm)
        x = np.asarray(state.x, dtype=float)
        reason, result, solve_ms = "", None, 0.0
        if state.refused or x.size != self.core.prob.art.arch.n_x or not np.all(np.isfinite(x)):
            reason = f"state {state.cycle} refused ({state.reason or 'bad state'}): holding"
        elif k1 in self.fail_cycles:
            reason = "injected solver failure: holding"
        else:
            budget = self.p["budget_ms"] * 1e-3 or None
            result = self.core.solve(x, self.last_good, t_ref, bias, ref.speed_rpm, budget)
            solve_ms = result.solve_time_ms
            if not result.ok:
                reason, result = f"solver failed ({result.reason}): holding", None
            elif budget and solve_ms > 1e3 * budget:
                reason, result = f"budget blown ({solve_ms:.1f} ms): holding", None
        held = result is None
        if held:
            self.core.reset_warm_start()
            u = self.last_good if self.last_good is not None else self.safe
            level = ControllerStatus.WARN
        else:
            u = result.u
            self.last_good = u
            level = ControllerStatus.OK
            if result.reason:          # a usable answer with a caveat (e.g. a later QP failed)
                level, reason = ControllerStatus.WARN, result.reason
        cmd = msgs.command(k1, *u, "nmpc", t)
        status = msgs.controller_status(
            k1, "nmpc", level, reason, t, held=held, calibration=self.art.identity,
            solve_time_ms=solve_ms,
            iterations=result.iterations if result else 0,
            cost=result.cost if result else math.nan, slack=result.slack if result else math.nan,
            predicted_torque_nm=float(result.predicted_torque_nm[0]) if result else math.nan,
            predicted_nox_ppm=float(result.predicted_nox_ppm[0]) if result else math.nan)
        self.join.answered(k1, (cmd, status))
        self.pub.publish(cmd)
        self.pub_status.publish(status)
        key = (level, reason.split(" (")[0])
        if key != self.last_status:   # log on changes only
            self.last_status = key
            # rclpy fixes a call site's severity: one call site per level
            if held:
                self.get_logger().warn(f"cycle {k1}: {reason}")
            else:
                self.get_logger().info(f"cycle {k1}: solving normally")
        self.pub_diag.publish(msgs.diagnostics(
            "nmpc_node: LSTM-NMPC", self.art.identity, level, reason or "ok",
            {"cycle": k1, "solve_time_ms": f"{status.solve_time_ms:.3f}",
             "iterations": status.iterations, "status": result.status if result else "held"}, t))


def main(args=None) -> int:
    return run_node(NmpcNode, args, prog="nmpc_node", description=__doc__.strip(), params=PARAMS)
