"""`fixed_command_node`: a lockstep controller that sends one fixed command every cycle (or a
seeded APRBS sequence, for open-loop excitation).

For demos and tests of the plant: it can also inject bad commands (`inject`: "CYCLE:KIND" with
KIND nan, inf, out_of_range, stale, future or conflicting) and drop replies (`drop_cycles`) to
exercise the plant's checks and the lost-message re-send.
"""
from __future__ import annotations

import numpy as np

from engine_common import msgs, qos, topics
from engine_common.controller import LockstepNode, Stream
from engine_common.graph import Param, declare_params, run_node
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   TorqueReference)

from .datagen import aprbs_inputs

INJECT_KINDS = ("nan", "inf", "out_of_range", "stale", "future", "conflicting")

PARAMS = (
    Param("fq_mg", 40.0, "main fuel quantity [mg]", (FQ_MG.lo, FQ_MG.hi), live=True),
    Param("soi_cad_atdc", 2.0, "main SOI [CAD aTDC]", (SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi),
          live=True),
    Param("vgt_pct", 85.0, "VGT rate [%]", (VGT_PCT.lo, VGT_PCT.hi), live=True),
    Param("source", "fixed", "source field of the commands"),
    Param("inject", [], "bad commands to send, as CYCLE:KIND (KIND: " + ", ".join(INJECT_KINDS) + ")"),
    Param("drop_cycles", [], "cycles whose first reply is dropped (as if lost), e.g. ['5']"),
    Param("aprbs_seed", -1, "if >= 0: play a seeded APRBS input sequence over the whole actuator "
          "box instead of the fixed command (open-loop excitation, as datagen's)", (-1, 2**31 - 1)),
)


def parse_inject(items: list[str]) -> dict[int, str]:
    out = {}
    for item in items:
        cycle, _, kind = item.partition(":")
        if kind not in INJECT_KINDS or not cycle.isdigit():
            raise ValueError(f"bad inject entry '{item}': use CYCLE:KIND, KIND in {INJECT_KINDS}")
        out[int(cycle)] = kind
    return out


class FixedCommandNode(LockstepNode):
    def __init__(self):
        super().__init__("fixed_command_node", "controller", {
            "measurement": Stream(topics.MEASUREMENT, EngineMeasurement, 1),
            "reference": Stream(topics.REFERENCE, TorqueReference, 0)})
        p = self.p = declare_params(self, PARAMS)
        try:
            self.inject = parse_inject(list(p["inject"]))
            self.drop = {int(c) for c in p["drop_cycles"]}
        except ValueError as exc:
            self.get_logger().error(str(exc))
            self.finish(2)
            return
        self.aprbs = None
        if p["aprbs_seed"] >= 0:
            self.aprbs = aprbs_inputs(100_000, np.random.default_rng(p["aprbs_seed"]))
        self.source = p["source"]
        # straight to the plant (its checks are what this node exercises); a supervised graph
        # remaps it to /controller/fixed/command, where liveliness is watched
        self.pub = self.create_publisher(ActuatorCommand, topics.COMMAND, qos.LOCKSTEP_KEPT_WATCHED)
        # a controller's answer is its command and its status (the supervisor waits for both)
        self.pub_status = self.create_publisher(ControllerStatus,
                                                topics.controller_status(self.source),
                                                qos.LOCKSTEP_KEPT)
        self.start_lockstep()

    @property
    def values(self) -> tuple[float, float, float]:
        """The fixed command: read each cycle, so a `param set` applies from the next one."""
        return (self.p["fq_mg"], self.p["soi_cad_atdc"], self.p["vgt_pct"])

    def answer(self, k1: int, inputs: dict) -> ActuatorCommand:
        t = msgs.seconds(inputs["measurement"].header.stamp)
        values = self.values if self.aprbs is None else self.aprbs[k1 % len(self.aprbs)]
        return msgs.command(k1, *values, self.source, t)

    def publish(self, good: ActuatorCommand, repeat: bool) -> None:
        k1 = good.cycle
        if not repeat:
            kind = self.inject.get(k1)
            if kind:
                self.send_bad(kind, k1, msgs.seconds(good.header.stamp))
            if kind in ("nan", "inf", "out_of_range"):
                return            # only the bad one: the plant must hold the last valid command
            if k1 in self.drop:
                self.drop.discard(k1)   # lost on the way: the plant's re-send brings it again
                return
        self.pub.publish(good)
        self.pub_status.publish(msgs.controller_status(k1, self.source,
                                                       t_s=msgs.seconds(good.header.stamp)))

    def send_bad(self, kind: str, k1: int, t: float) -> None:
        fq, soi, vgt = self.values
        bad = {
            "nan": (k1, float("nan"), soi, vgt),
            "inf": (k1, fq, float("inf"), vgt),
            "out_of_range": (k1, FQ_MG.hi + 40.0, SOI_CAD_ATDC.lo - 5.0, VGT_PCT.lo - 20.0),
            "stale": (max(k1 - 2, 0), fq + 5.0, soi, vgt),
            "future": (k1 + 3, fq, soi, vgt),
            "conflicting": None,
        }[kind]
        if kind == "conflicting":
            self.pub.publish(msgs.command(k1, *self.values, self.source, t))
            bad = (k1, fq + 7.0, soi, vgt)
        self.pub.publish(msgs.command(*bad, self.source, t))


def main(args=None) -> int:
    return run_node(FixedCommandNode, args, prog="fixed_command_node",
                    description=__doc__.strip(), params=PARAMS)
