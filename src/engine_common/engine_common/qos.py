"""QoS profiles of the graph (docs/design.md, "Lockstep protocol", item 5)."""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

# Lockstep topics: nothing may be dropped while a slow node catches up. A writer keeps a sample
# for repair until it leaves the history, and a reader starved of CPU (the recorder, beside a
# graph that cycles in a few ms) asks for a lost one only at the writer's next heartbeat
# (Fast DDS: every 3 s): the history holds several seconds of cycles.
LOCKSTEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=2000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# /clock as ROS tools expect it.
CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

# Latched: readiness and run status reach nodes that join late.
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Subscriber side of a latched topic with many publishers (one sample kept per writer).
LATCHED_SUB = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

DIAGNOSTICS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# Writers whose death or stall the supervisor and the plant must notice: DDS asserts their
# liveliness every fraction of the lease (a stopped or killed process stops asserting). Readers
# that watch them request the same lease; every other reader uses LOCKSTEP, which requests none
# and so matches writers with or without a lease (bag play included).
LIVELINESS_LEASE_S = 1.0


def watched(profile: QoSProfile = LOCKSTEP, lease_s: float = LIVELINESS_LEASE_S) -> QoSProfile:
    # rclpy's QoS types load with the first profile made
    from rclpy.duration import Duration
    from rclpy.qos import LivelinessPolicy
    return QoSProfile(history=profile.history, depth=profile.depth,
                      reliability=profile.reliability, durability=profile.durability,
                      liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(seconds=lease_s))


LOCKSTEP_WATCHED = watched()
# The writers of the recorded lockstep topics keep that history for a reader that joins late:
# a respawned recorder (it requests TRANSIENT_LOCAL where every writer offers it,
# recorder.request_qos) takes from it what its killed predecessor had not yet written, and the
# bag misses nothing (BagReader drops what it then holds twice). Every other reader requests
# VOLATILE (LOCKSTEP) and gets nothing old: a respawned controller must not act on past cycles.
LOCKSTEP_KEPT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=LOCKSTEP.depth,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOCKSTEP_KEPT_WATCHED = watched(LOCKSTEP_KEPT)
LATCHED_WATCHED = watched(LATCHED)
