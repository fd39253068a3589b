"""`imitation_node`: the imitative LSTM-NMPC. Answers measurement k (/engine/measurement) and
reference k+1 (/reference) with command k+1 on /engine/command (source "imitation"), and publishes
/imitation/status every cycle: the core's execution time, the policy's hash, and whether the
output was clipped to the actuator bounds or held on a non-finite input.
"""
from __future__ import annotations

import time

from engine_common import msgs, qos, topics
from engine_common.graph import GraphNode, Param, ReadyAnnouncer, declare_params, run_node
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_common.lockstep import LockstepJoin
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   TorqueReference)

from .policy import DEFAULT_POLICY, PolicyError, load_policy

PARAMS = (
    Param("policy", str(DEFAULT_POLICY), "imitation policy artifact folder", read_only=True),
    Param("source", "imitation", "source field of the commands", read_only=True),
    Param("safe_fq_mg", 30.0, "safe command sent on a non-finite input before any good one",
          (FQ_MG.lo, FQ_MG.hi)),
    Param("safe_soi_cad_atdc", 6.0, "safe command: SOI", (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi)),
    Param("safe_vgt_pct", 85.0, "safe command: VGT", (VGT_PCT.lo, VGT_PCT.hi)),
)


class ImitationNode(GraphNode):
    def __init__(self):
        super().__init__("imitation_node")
        from .core import ImitationCore
        p = declare_params(self, PARAMS)
        try:
            art = load_policy(p["policy"])
        except PolicyError as exc:
            self.get_logger().error(f"policy refused: {exc}")
            self.finish(2)
            return
        self.core = ImitationCore(art, (p["safe_fq_mg"], p["safe_soi_cad_atdc"],
                                        p["safe_vgt_pct"]))
        self.source = p["source"]
        self.last_reason = None
        self.join = LockstepJoin({"measurement": 1, "reference": 0})
        self.pub = self.create_publisher(ActuatorCommand, topics.COMMAND, qos.LOCKSTEP)
        self.pub_status = self.create_publisher(ControllerStatus, topics.IMITATION_STATUS,
                                                qos.LOCKSTEP)
        self.create_subscription(EngineMeasurement, topics.MEASUREMENT,
                                 lambda m: self.on_input("measurement", m), qos.LOCKSTEP)
        self.create_subscription(TorqueReference, topics.REFERENCE,
                                 lambda m: self.on_input("reference", m), qos.LOCKSTEP)
        self.announcer = ReadyAnnouncer(self, "controller", [topics.MEASUREMENT, topics.REFERENCE])
        self.exit_when_run_done()
        self.get_logger().info(f"imitation policy {self.core.identity} "
                               f"(FC {art.arch.n_fc}, LSTM {art.arch.n_lstm})")

    def on_input(self, stream: str, msg) -> None:
        res = self.join.offer(stream, msg.cycle, msg)
        if res.action == "repeat":
            cmd, status = res.output
            self.pub.publish(cmd)
            self.pub_status.publish(status)
        elif res.action == "compute":
            self.control(res.cycle, res.inputs["measurement"], res.inputs["reference"])

    def control(self, k1: int, m: EngineMeasurement, ref: TorqueReference) -> None:
        t = msgs.seconds(m.header.stamp)
        t0 = time.perf_counter()
        r = self.core.step(m.torque_nm, m.nox_ppm, m.p_man_pa, ref.torque_ref_nm, ref.speed_rpm)
        exec_ms = 1e3 * (time.perf_counter() - t0)
        level = ControllerStatus.WARN if (r.held or r.clipped) else ControllerStatus.OK
        cmd = msgs.command(k1, *r.u, self.source, t)
        status = msgs.controller_status(k1, "imitation", level, r.reason, t, held=r.held,
                                        clipped=r.clipped, calibration=self.core.identity,
                                        solve_time_ms=exec_ms, iterations=0)
        self.join.answered(k1, (cmd, status))
        self.pub.publish(cmd)
        self.pub_status.publish(status)
        key = r.reason.split(":")[0]
        if key != self.last_reason:   # log on changes only
            self.last_reason = key
            # one call site per severity: rclpy refuses to change a call site's severity
            if level:
                self.get_logger().warn(f"cycle {k1}: {r.reason}")
            else:
                self.get_logger().info(f"cycle {k1}: running normally")


def main(args=None) -> int:
    return run_node(ImitationNode, args, prog="imitation_node", description=__doc__.strip(),
                    params=PARAMS)
