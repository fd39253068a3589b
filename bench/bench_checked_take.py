"""What a checked subscription (`GraphNode.create_checked_subscription`: the bytes taken raw and
decoded by the node, so that malformed ones are counted instead of dropped unseen) costs against
rclpy's own typed take: CPU per message, publish and receive in one process over loopback UDP
(the graph's Fast DDS profile), the events executor as the nodes use it.

    python bench/bench_checked_take.py --messages 3000 --pairs 3

Typed and checked alternate (A B A B ...); the ratio is checked / typed per pair.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import rclpy
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.serialization import deserialize_message

from engine_common import dds, qos
from engine_interfaces.msg import ActuatorCommand, EngineMeasurement

TYPES = {"EngineMeasurement": EngineMeasurement, "ActuatorCommand": ActuatorCommand}


def cpu_per_message_us(msg_type, checked: bool, n: int) -> float:
    sub, pub = rclpy.create_node("bench_sub"), rclpy.create_node("bench_pub")
    got = []
    if checked:   # what create_checked_subscription does per message, less the error path
        def cb(data):
            got.append(deserialize_message(data, msg_type).cycle)
    else:
        def cb(m):
            got.append(m.cycle)
    sub.create_subscription(msg_type, "/bench_take", cb, qos.LOCKSTEP, raw=checked)
    p = pub.create_publisher(msg_type, "/bench_take", qos.LOCKSTEP)
    ex = EventsExecutor()
    ex.add_node(sub)
    ex.add_node(pub)
    while p.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.1)
    c0 = time.process_time()
    for i in range(n):
        p.publish(msg_type(cycle=i))
        ex.spin_once(timeout_sec=0.1)
    while len(got) < n:
        ex.spin_once(timeout_sec=0.1)
    dt = time.process_time() - c0
    ex.shutdown()
    sub.destroy_node()
    pub.destroy_node()
    return dt / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=3000)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    dds.init()
    rows = []
    for name, typ in TYPES.items():
        for k in range(args.pairs):
            typed = cpu_per_message_us(typ, False, args.messages)
            checked = cpu_per_message_us(typ, True, args.messages)
            rows.append(dict(type=name, pair=k, typed_us=round(typed, 1),
                             checked_us=round(checked, 1), ratio=round(checked / typed, 3)))
    rclpy.shutdown()
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print("| type | pair | typed take [us CPU/msg] | checked take [us CPU/msg] | ratio |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['type']} | {r['pair']} | {r['typed_us']} | {r['checked_us']} | {r['ratio']} |")


if __name__ == "__main__":
    main()
