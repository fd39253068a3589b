"""`imitation_node`: the imitative LSTM-NMPC. Answers measurement k (/engine/measurement) and
reference k+1 (/reference) with command k+1 on /engine/command (source "imitation"), and publishes
/imitation/status every cycle (and /diagnostics at 1 Hz and on a change of level): the core's
execution time, the policy's hash, and whether the output was clipped to the actuator bounds or
held on a non-finite input.
"""
from __future__ import annotations

import time

from engine_common import topics
from engine_common.controller import (Control, LockstepController, Stream, safe_command,
                                      safe_command_params)
from engine_common.graph import Param, declare_params, run_node
from engine_common.levels import Level
from engine_interfaces.msg import EngineMeasurement, TorqueReference

from .policy import PolicyError, load_policy

PARAMS = (
    Param("policy", "", "imitation policy artifact folder (empty: the committed policy)",
          read_only=True),
    Param("source", "imitation", "source field of the commands", read_only=True),
    *safe_command_params(live=False),
)


class ImitationNode(LockstepController):
    CONTROLLER = "imitation"   # status topic /<name>/status
    POLICY = "paper"           # the committed policy run when `policy` is empty

    def __init__(self):
        super().__init__("imitation_node", self.CONTROLLER, {
            "measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 1),
            "reference": Stream(topics.REFERENCE, TorqueReference, 0)},
            what="imitative LSTM-NMPC")
        # the policy loads with the node, not with --help
        from .core import ImitationCore
        p = declare_params(self, PARAMS)
        try:
            art = load_policy(p["policy"] or self.POLICY)
        except PolicyError as exc:
            self.get_logger().error(f"policy refused: {exc}")
            self.finish(2)
            return
        self.core = ImitationCore(art, safe_command(p))
        # the source names the controller unless set: the speed-aware clone's is its own
        self.source = self.CONTROLLER if p["source"] == "imitation" else p["source"]
        self.calibration = self.core.identity
        self.start_lockstep()
        if self.core.backend_note:
            self.get_logger().warn(self.core.backend_note)
        self.get_logger().info(f"imitation policy {self.core.identity} "
                               f"(FC {art.arch.n_fc}, LSTM {art.arch.n_lstm}; "
                               f"{self.core.backend})")

    def compute(self, cycle: int, inputs: dict) -> Control:
        m, ref = inputs["measurement"], inputs["reference"]
        t0 = time.perf_counter()
        r = self.core.step(m.torque_nm, m.nox_ppm, m.p_man_pa, ref.torque_ref_nm, ref.speed_rpm)
        exec_ms = 1e3 * (time.perf_counter() - t0)
        level = Level.WARN if (r.held or r.clipped) else Level.OK
        return Control(r.u, level, r.reason, dict(held=r.held, clipped=r.clipped,
                                                  solve_time_ms=exec_ms, iterations=0),
                       {"solve_time_ms": f"{exec_ms:.4f}"})


class SpeedAwareImitationNode(ImitationNode):
    """The controller `imitation_speed`: the clone of the speed-aware NMPC (DAgger)."""
    CONTROLLER = "imitation_speed"
    POLICY = "speed_aware"


def main(args=None) -> int:
    return run_node(ImitationNode, args, prog="imitation_node", description=__doc__.strip(),
                    params=PARAMS)


def main_speed(args=None) -> int:
    return run_node(SpeedAwareImitationNode, args, prog="imitation_speed_node",
                    description=__doc__.strip(), params=PARAMS)
