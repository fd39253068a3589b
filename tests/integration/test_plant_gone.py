"""A node that never hears the plant's final run status (lost on its way to a reader that had
not acknowledged it when the plant went) still leaves once the plant has left the graph."""
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from engine_common import dds, qos, topics
from engine_common.procgraph import isolated_env
from engine_interfaces.msg import RunStatus

BIN = Path(sys.executable).parent


def test_a_node_leaves_once_the_plant_left_without_a_final_status(domain_id):
    ecu = subprocess.Popen([str(BIN / "benchmark_ecu_node")], env=isolated_env(domain_id),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    dds.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node("plant_stand_in", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        pub = node.create_publisher(RunStatus, topics.RUN_STATUS, qos.LATCHED)
        pub.publish(RunStatus(done=False, reason="running"))
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count(), "the ECU node never subscribed to the run status"
        end = time.monotonic() + 1.5          # its graph check (twice a second) sees the plant
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert ecu.poll() is None             # a plant in the graph: the node stays
        node.destroy_publisher(pub)           # the plant goes, its final status never sent
        out, _ = ecu.communicate(timeout=15)
    finally:
        if ecu.poll() is None:
            ecu.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert ecu.returncode == 0, out
    assert "the plant left the graph and its final run status was not heard" in out
