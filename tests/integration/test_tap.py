"""The recorder's raw tap (ros_tools.tap): subscriptions served on a thread of their own,
with each message's info, and their QoS events."""
import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Int64, String

from engine_common import dds
from ros_tools.tap import RawTap


@pytest.fixture
def node(domain_id):
    ctx = Context()
    dds.init(context=ctx, domain_id=domain_id)   # the project's Fast DDS profile
    n = rclpy.create_node("tap_test", context=ctx)
    yield n
    n.destroy_node()
    rclpy.shutdown(context=ctx)


def wait_until(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def reliable(depth=1000):
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def test_tap_takes_every_message_with_its_info_off_the_executor(node):
    got = []
    tap = RawTap(node, lambda topic, data, info: got.append(
        (topic, data, info, threading.current_thread())))
    subs = {t: tap.subscribe(t, c, reliable()) for t, c in (("/a", Int64), ("/b", String))}
    pa = node.create_publisher(Int64, "/a", reliable())
    pb = node.create_publisher(String, "/b", reliable())
    assert wait_until(lambda: all(s.get_publisher_count() == 1 for s in subs.values()))
    for i in range(200):
        pa.publish(Int64(data=i))
        pb.publish(String(data=f"m{i}"))
    assert wait_until(lambda: len(got) == 400), len(got)
    tap.close()
    assert not tap.alive and tap.error is None
    a = [deserialize_message(d, Int64).data for t, d, _, _ in got if t == "/a"]
    b = [deserialize_message(d, String).data for t, d, _, _ in got if t == "/b"]
    assert a == list(range(200)) and b == [f"m{i}" for i in range(200)]
    # raw CDR bytes, publish (source) and receive times, on the tap's thread (no executor spun)
    for _, data, info, thread in got:
        assert isinstance(data, bytes)
        assert 0 < info["source_timestamp"] <= info["received_timestamp"]
        assert thread is not threading.main_thread()
    # closed: nothing more arrives
    pa.publish(Int64(data=-1))
    time.sleep(0.3)
    assert len(got) == 400


def test_tap_reports_a_publisher_it_cannot_match(node, monkeypatch):
    warnings = []
    logger = node.get_logger()
    monkeypatch.setattr(logger, "warn", lambda text, **_: warnings.append(text))
    monkeypatch.setattr(node, "get_logger", lambda: logger)
    tap = RawTap(node, lambda *_: None)
    tap.subscribe("/c", Int64, reliable())
    node.create_publisher(Int64, "/c", QoSProfile(
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        assert wait_until(lambda: any("incompatible QoS" in w and "/c" in w for w in warnings)), \
            warnings
    finally:
        tap.close()


def test_a_failing_callback_stops_the_tap_and_is_kept(node):
    def boom(*_):
        raise RuntimeError("disk full")
    tap = RawTap(node, boom)
    tap.subscribe("/d", Int64, reliable())
    pub = node.create_publisher(Int64, "/d", QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                                                        reliability=ReliabilityPolicy.RELIABLE))
    assert wait_until(lambda: pub.get_subscription_count() == 1)
    pub.publish(Int64(data=1))
    assert wait_until(lambda: not tap.alive)
    assert isinstance(tap.error, RuntimeError) and "disk full" in str(tap.error)
    tap.close()


def test_a_gathering_tap_takes_a_batch_per_wake_and_an_unsubscribed_topic_goes(node):
    # the live view's tap: it waits gather_s after a wake, then takes every queue at once
    got = []
    tap = RawTap(node, lambda topic, data, info: got.append((topic, time.monotonic())),
                 gather_s=0.5)
    subs = {t: tap.subscribe(t, Int64, reliable()) for t in ("/g1", "/g2")}
    pubs = {t: node.create_publisher(Int64, t, reliable()) for t in subs}
    assert wait_until(lambda: all(s.get_publisher_count() == 1 for s in subs.values()))
    t0 = time.monotonic()
    for i in range(50):
        for p in pubs.values():
            p.publish(Int64(data=i))
    assert wait_until(lambda: len(got) == 100), len(got)
    # all 100, both topics, in one batch: none before the gathering time, all within one take
    assert all(t - t0 >= 0.5 for _, t in got)
    assert max(t for _, t in got) - min(t for _, t in got) < 0.5
    tap.unsubscribe(subs["/g1"])
    assert wait_until(lambda: pubs["/g1"].get_subscription_count() == 0)   # destroyed
    got.clear()
    pubs["/g1"].publish(Int64(data=-1))
    pubs["/g2"].publish(Int64(data=-2))
    assert wait_until(lambda: len(got) == 1) and got[0][0] == "/g2"
    time.sleep(0.5)
    assert len(got) == 1
    tap.close()
    assert not tap.alive and tap.error is None
