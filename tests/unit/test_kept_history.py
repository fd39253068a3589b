"""The loop's topics whose writers keep their history for a respawned recorder
(qos.LOCKSTEP_KEPT), and those that do not: `topic echo` and `topic hz` take the former live
only."""
from engine_common import qos, topics
from rclpy.qos import DurabilityPolicy
from nmpc_node.names import STATE


def test_the_loop_topics_keep_history_and_the_latched_ones_do_not():
    kept = [topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND, STATE,
            topics.SUPERVISOR_STATUS, topics.controller_command("nmpc"),
            topics.controller_status("ecu"), topics.controller_status("imitation")]
    assert all(topics.keeps_history(t) for t in kept)
    assert not any(topics.keeps_history(t) for t in (
        topics.RUN_STATUS, topics.READY, topics.DIAGNOSTICS, topics.CLOCK, topics.RECORDED,
        "/rosout", "/parameter_events", "/controller/nmpc/other"))
    # kept as deep as the repair history, and offered to late joiners only
    assert qos.LOCKSTEP_KEPT.depth == qos.LOCKSTEP.depth
    assert qos.LOCKSTEP_KEPT.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.LOCKSTEP.durability == DurabilityPolicy.VOLATILE
    assert qos.LOCKSTEP_KEPT_WATCHED.liveliness_lease_duration == \
        qos.LOCKSTEP_WATCHED.liveliness_lease_duration
