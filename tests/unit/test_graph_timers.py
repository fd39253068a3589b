"""Nodes run with use_sim_time (docs/design.md); their handshake and exit timers must not wait on /clock,
which is silent before the run starts and after it ends."""
import os

import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from engine_common.graph import GraphNode, steady_timer


def test_steady_timer_fires_with_sim_time_and_no_clock():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=1 + os.getpid() % 200)
    try:
        node = GraphNode("timer_probe", context=ctx,
                         parameter_overrides=[Parameter("use_sim_time", value=True)])
        hits = []
        steady_timer(node, 0.02, lambda: hits.append(1))
        sim = node.create_timer(0.02, lambda: hits.append("sim"))
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.02)
        assert 1 in hits
        assert "sim" not in hits          # a ROS-time timer would wait for /clock forever
        sim.cancel()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
