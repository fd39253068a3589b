"""`reference_node`: plays a torque/speed profile in lockstep with the plant: reference k+2 on
measurement k (k+1+ahead; on measurement 0 references 1 and 2), so that the controllers hold
reference k+1 before measurement k arrives.

Profiles: `paper_1500`, `paper_1200` (committed CSVs), `random` (seeded steps for imitation data),
or a CSV file `cycle,torque_ref_nm,speed_rpm` (row 0 is the starting point).
"""
from __future__ import annotations

from engine_common import msgs, qos, topics
from engine_common.graph import GraphNode, Param, ReadyAnnouncer, declare_params, run_node
from engine_common.lockstep import LockstepJoin
from engine_interfaces.msg import EngineMeasurement, TorqueReference

from .reference import ProfileError, ReferencePlayer, answer_cycles, load

PARAMS = (
    Param("profile", "paper_1500", "built-in profile name or CSV file path", read_only=True),
    Param("cycles", 0, "play only the first N cycles (0: the whole profile)", (0, 10_000_000)),
    Param("seed", 0, "seed of the random profile", (0, 2**31 - 1)),
    Param("preview", 0, "number of future demands sent as a preview", (0, 100)),
    Param("ahead", 1, "cycles the references run ahead of the measurements: reference "
          "k+1+ahead answers measurement k (0: reference k+1)", (0, 100), read_only=True),
)
SENT_KEPT = 256   # references kept to answer a re-sent measurement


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
        self.ahead = p["ahead"]
        self.join = LockstepJoin({"measurement": 1})
        self.sent: dict[int, TorqueReference] = {}
        self.readers = 0   # readers of /reference matched when the last references went out
        self.pub = self.create_publisher(TorqueReference, topics.REFERENCE, qos.LOCKSTEP_KEPT)
        self.create_checked_subscription(EngineMeasurement, topics.MEASUREMENT,
                                         self.on_measurement, qos.LOCKSTEP)
        self.announcer = ReadyAnnouncer(self, "reference", [topics.MEASUREMENT])
        self.exit_when_run_done()
        self.get_logger().info(f"profile '{profile.name}': {profile.cycles} cycles, "
                               f"start {profile.torque_ref_nm[0]:g} N m at {profile.speed_rpm[0]:g} rpm")

    def on_measurement(self, m: EngineMeasurement) -> None:
        res = self.join.offer("measurement", m.cycle, m)
        if res.action == "repeat":
            # a re-sent measurement k: every reference it needs, k+1 up to k+1+ahead, again
            self.resend(range(m.cycle + 1, m.cycle + 2 + self.ahead))
        elif res.action == "compute":
            self.join.answered(res.cycle, None)
            for k in answer_cycles(m.cycle, self.ahead, self.player.profile.cycles):
                torque, speed, final, preview = self.player.at(k)
                out = msgs.reference(k, torque, speed, final, self.player.profile.name, preview,
                                     msgs.seconds(m.header.stamp),
                                     speed_preview=self.player.speed_preview(k))
                self.sent[k] = out
                self.sent.pop(k - SENT_KEPT, None)
                self.pub.publish(out)
            readers = self.pub.get_subscription_count()
            if readers > self.readers and self.ahead and m.cycle > 0:
                # a reader that matched mid-run (a respawned controller) missed the references
                # already sent for the cycles in flight: the volatile topic keeps no history
                # for it. Send them again (a duplicate is answered from every cache).
                self.resend(range(m.cycle + 1, m.cycle + 1 + self.ahead))
            self.readers = readers

    def resend(self, cycles: range) -> None:
        """The references already sent for `cycles`, again, as they went out."""
        for c in cycles:
            if c in self.sent:
                self.pub.publish(self.sent[c])


def main(args=None) -> int:
    return run_node(ReferenceNode, args, prog="reference_node", description=__doc__.strip(),
                    params=PARAMS)
