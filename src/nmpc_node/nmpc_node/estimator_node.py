"""`state_estimator_node`: tracks the LSTM engine model's 104 hidden/cell states.

Subscribes to /engine/measurement, propagates the LSTM with the applied inputs and publishes
exactly one /nmpc/state (LstmState) per measurement, with the one-step predicted outputs and a
filtered output bias (measured - predicted) for offset-free MPC; plus /diagnostics.
"""
from __future__ import annotations

from engine_common import msgs, qos, topics
from engine_common.controller import LockstepNode, Stream
from engine_common.graph import Param, declare_params, run_node
from engine_interfaces.msg import EngineMeasurement, LstmState
from engine_lstm.artifact import DEFAULT_ARTIFACT, ArtifactError, load_artifact

from .names import STATE

PARAMS = (
    Param("artifact", "", "LSTM model artifact folder (empty: the committed model)",
          read_only=True),
    Param("bias_filter", 0.9, "output-bias filter constant a: b = a b + (1 - a)(y - y_hat)",
          (0.0, 0.999)),
)


class StateEstimatorNode(LockstepNode):
    def __init__(self):
        super().__init__("state_estimator_node", "estimator",
                         {"measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 0)})
        # the model loads with the node, not with --help
        from engine_lstm.clstm import model_form

        from .estimator import LstmEstimator
        p = declare_params(self, PARAMS)
        try:
            art = load_artifact(p["artifact"] or DEFAULT_ARTIFACT)
        except ArtifactError as exc:
            self.get_logger().error(f"model refused: {exc}")
            self.finish(2)
            return
        model = model_form(art)
        if getattr(model, "note", ""):
            self.get_logger().warn(model.note)
        self.core = LstmEstimator(model, p["bias_filter"])
        self.model_id = art.identity
        self.pub = self.create_publisher(LstmState, STATE, qos.LOCKSTEP_KEPT_WATCHED)
        self.pub_diag = self.create_publisher(msgs.DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.diag_rate = msgs.DiagnosticsRate()
        self.start_lockstep()
        self.get_logger().info(f"LSTM model {self.model_id} ({art.arch.n_x} states)")

    def answer(self, cycle: int, inputs: dict) -> LstmState:
        m = inputs["measurement"]
        est = self.core.update(m.cycle, (m.fq_mg, m.soi_cad_atdc, m.vgt_pct), m.speed_rpm,
                               (m.torque_nm, m.p_man_pa, m.nox_ppm))
        out = LstmState(cycle=m.cycle, x=est.x.tolist(), refused=est.refused,
                        initialized=est.initialized, reason=est.reason)
        out.header.stamp = m.header.stamp
        out.torque_pred_nm, out.p_man_pred_pa, out.nox_pred_ppm = (float(v) for v in est.y_pred)
        out.torque_bias_nm, out.p_man_bias_pa, out.nox_bias_ppm = (float(v) for v in est.bias)
        # rclpy fixes a call site's severity: one call site per level
        if est.refused:
            self.get_logger().warn(f"cycle {m.cycle}: {est.reason}")
        elif est.initialized:
            self.get_logger().info(f"cycle {m.cycle}: {est.reason}")
        level = 1 if est.refused else 0
        if self.diag_rate.due(level):
            self.pub_diag.publish(msgs.diagnostics(
                "state_estimator_node: LSTM", self.model_id, level, est.reason or "ok",
                {"cycle": m.cycle, "initializations": self.core.initializations,
                 "refusals": self.core.refusals}, msgs.seconds(m.header.stamp)))
        return out

    def publish(self, output: LstmState, repeat: bool) -> None:
        self.pub.publish(output)


def main(args=None) -> int:
    return run_node(StateEstimatorNode, args, prog="state_estimator_node",
                    description=__doc__.strip(), params=PARAMS)
