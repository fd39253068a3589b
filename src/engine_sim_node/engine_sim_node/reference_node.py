"""`reference_node`: plays a torque/speed profile, publishing reference k+1 on measurement k.

Profiles: `paper_1500`, `paper_1200` (committed CSVs), `random` (seeded steps for imitation data),
or a CSV file `cycle,torque_ref_nm,speed_rpm` (row 0 is the starting point).
"""
from __future__ import annotations

from engine_common import msgs, qos, topics
from engine_common.graph import GraphNode, Param, ReadyAnnouncer, declare_params, run_node
from engine_common.lockstep import LockstepJoin
from engine_interfaces.msg import EngineMeasurement, TorqueReference

from .reference import ProfileError, ReferencePlayer, load

PARAMS = (
    Param("profile", "paper_1500", "built-in profile name or CSV file path", read_only=True),
    Param("cycles", 0, "play only the first N cycles (0: the whole profile)", (0, 10_000_000)),
    Param("seed", 0, "seed of the random profile", (0, 2**31 - 1)),
    Param("preview", 0, "number of future demands sent as a preview", (0, 100)),
)


class ReferenceNode(GraphNode):
    def __init__(self):
        super().__init__("reference_node")
        p = declare_params(self, PARAMS)
        try:
            profile = load(p["profile"], cycles=p["cycles"] or None, seed=p["seed"])
            self.player = ReferencePlayer(profile, p["preview"])
        except ProfileError as exc:
            self.get_logger().error(f"profile refused: {exc}")
            self.finish(2)
            return
        self.join = LockstepJoin({"measurement": 1})
        self.pub = self.create_publisher(TorqueReference, topics.REFERENCE, qos.LOCKSTEP)
        self.create_subscription(EngineMeasurement, topics.MEASUREMENT, self.on_measurement,
                                 qos.LOCKSTEP)
        self.announcer = ReadyAnnouncer(self, "reference", [topics.MEASUREMENT])
        self.exit_when_run_done()
        self.get_logger().info(f"profile '{profile.name}': {profile.cycles} cycles, "
                               f"start {profile.torque_ref_nm[0]:g} N m at {profile.speed_rpm[0]:g} rpm")

    def on_measurement(self, m: EngineMeasurement) -> None:
        res = self.join.offer("measurement", m.cycle, m)
        if res.action == "repeat":
            self.pub.publish(res.output)
        elif res.action == "compute":
            k1 = res.cycle
            if k1 > self.player.profile.cycles:
                return   # the final reference has been sent; the plant is ending the run
            torque, speed, final, preview = self.player.at(k1)
            out = msgs.reference(k1, torque, speed, final, self.player.profile.name, preview,
                                 msgs.seconds(m.header.stamp),
                                 speed_preview=self.player.speed_preview(k1))
            self.join.answered(k1, out)
            self.pub.publish(out)


def main(args=None) -> int:
    return run_node(ReferenceNode, args, prog="reference_node", description=__doc__.strip(),
                    params=PARAMS)
