"""The live view's relay core (live_bridge_node.relay), against a recording fake server; the
bridge's scheduling class."""
import subprocess
import sys

from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from engine_common import msgs, topics
from engine_interfaces.msg import RunStatus
from engine_common.bag.typesupport import message_definition, schema
from live_bridge_node.relay import Relay, stamp_ns, starts_with_stamp


class FakeChannel:
    def __init__(self, server, topic):
        self.server, self.topic, self.logged = server, topic, []

    def log(self, data, log_time):
        self.logged.append((data, log_time))

    def has_sinks(self):
        return self.topic in self.server.subscribed


class FakeServer:
    def __init__(self, subscribed=()):
        self.subscribed = set(subscribed)
        self.advertised, self.times = {}, []

    def channel(self, topic, name, encoding, text):
        self.advertised[topic] = (name, encoding, text)
        return FakeChannel(self, topic)

    def broadcast_time(self, ns):
        self.times.append(ns)


def cmd(k, t):
    return serialize_message(msgs.command(k, 46.0, 2.0, 85.0, "ecu", t))


def clock(t):
    c = Clock()
    c.clock = msgs.stamp(t)
    return serialize_message(c)


def test_channels_carry_the_bags_schema_and_messages_their_sim_time():
    srv = FakeServer(subscribed={topics.COMMAND, topics.CLOCK})
    relay = Relay(srv)
    assert relay.add(topics.COMMAND, "engine_interfaces/msg/ActuatorCommand") is None
    assert srv.advertised[topics.COMMAND] == schema("engine_interfaces/msg/ActuatorCommand")
    relay.forward(topics.COMMAND, cmd(3, 0.24))
    data, t = relay.topics[topics.COMMAND].channel.logged[0]
    assert data == cmd(3, 0.24) and t == 240_000_000     # the bytes as received, the header stamp
    relay.add(topics.CLOCK, "rosgraph_msgs/msg/Clock")
    relay.forward(topics.CLOCK, clock(0.32))
    relay.forward(topics.COMMAND, cmd(2, 0.16))        # an older stamp moves no clock back
    # the app's clock follows the newest stamp sent, from whichever topic
    assert srv.times == [240_000_000, 320_000_000] and relay.clock_ns == 320_000_000


def test_a_message_without_a_stamp_goes_out_at_the_latest_clock():
    srv = FakeServer(subscribed={"/note"})
    relay = Relay(srv)
    relay.add("/note", "std_msgs/msg/String")
    assert not relay.topics["/note"].stamped
    note = serialize_message(String(data="a note long enough to look like a stamp"))
    relay.forward("/note", note)
    assert relay.topics["/note"].channel.logged[0][1] == 0     # before any /clock: 0
    relay.add(topics.CLOCK, "rosgraph_msgs/msg/Clock")
    relay.forward(topics.CLOCK, clock(1.5))
    relay.forward("/note", note)
    assert relay.topics["/note"].channel.logged[1][1] == 1_500_000_000


def test_nothing_is_sent_where_no_client_listens():
    srv = FakeServer()
    relay = Relay(srv)
    relay.add(topics.COMMAND, "engine_interfaces/msg/ActuatorCommand")
    relay.forward(topics.COMMAND, cmd(1, 0.08))
    t = relay.topics[topics.COMMAND]
    assert (t.sent, t.idle, t.channel.logged) == (0, 1, [])
    relay.forward("/not/added", b"")        # a topic never advertised is ignored


def test_allow_list_hidden_topics_and_refused_types():
    relay = Relay(FakeServer(), allow=["/engine/*"])
    assert relay.wants(topics.MEASUREMENT) and not relay.wants(topics.REFERENCE)
    every = Relay(FakeServer())
    assert every.wants(topics.REFERENCE) and not every.wants("/_internal/x")
    why = every.add("/odd", "no_such_pkg/msg/Thing")
    assert why and "no_such_pkg" in why and not every.wants("/odd")   # not asked again
    assert "not served: /odd" in every.summary()


def test_stamp_reading():
    assert starts_with_stamp(message_definition("engine_interfaces/msg/EngineMeasurement"))
    assert starts_with_stamp(message_definition("rosgraph_msgs/msg/Clock"))
    assert not starts_with_stamp(message_definition("std_msgs/msg/String"))
    assert stamp_ns(clock(2.75)) == 2_750_000_000
    assert stamp_ns(b"\x00\x01\x00\x00") is None                     # too short: no stamp
    big = b"\x00\x00\x00\x00" + (3).to_bytes(4, "big") + (5).to_bytes(4, "big")
    assert stamp_ns(big) == 3_000_000_005                           # big-endian CDR


def test_a_late_subscriber_gets_the_last_latched_message():
    srv = FakeServer()
    relay = Relay(srv)
    relay.add(topics.RUN_STATUS, "engine_interfaces/msg/RunStatus", latched=True)
    relay.add(topics.COMMAND, "engine_interfaces/msg/ActuatorCommand")
    status = serialize_message(RunStatus(reason="running"))
    relay.forward(topics.RUN_STATUS, status)       # before any client: kept, not sent
    relay.forward(topics.COMMAND, cmd(1, 0.08))
    srv.subscribed |= {topics.RUN_STATUS, topics.COMMAND}
    relay.subscribed(topics.RUN_STATUS)
    relay.subscribed(topics.COMMAND)               # not latched: nothing again
    assert relay.topics[topics.RUN_STATUS].channel.logged == [(status, 0)]
    assert relay.topics[topics.COMMAND].channel.logged == []


def test_the_graph_is_only_taken_for_what_clients_watch():
    relay = Relay(FakeServer())
    relay.add(topics.COMMAND, "engine_interfaces/msg/ActuatorCommand")
    relay.add(topics.MEASUREMENT, "engine_interfaces/msg/EngineMeasurement")
    assert relay.wanted() == set()
    relay.subscribed(topics.COMMAND)
    relay.subscribed(topics.COMMAND)                 # a second client
    relay.subscribed("/never/advertised")
    assert relay.wanted() == {topics.COMMAND}
    relay.unsubscribed(topics.COMMAND)
    assert relay.wanted() == {topics.COMMAND}        # one client still watches
    relay.unsubscribed(topics.COMMAND)
    relay.unsubscribed(topics.COMMAND)               # more leaves than joins: stays at none
    assert relay.wanted() == set()


def test_the_bridge_runs_in_the_idle_class_with_every_thread_it_has_and_starts():
    """background(): the bridge takes only CPU time the graph leaves (docs/live.md). In a child
    process, so this one keeps its class."""
    import subprocess
    import sys
    code = """
import os, threading
started = threading.Event()
before = threading.Thread(target=started.wait, daemon=True)
before.start()
from live_bridge_node.bridge_node import background
assert background() is None
classes = [os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")]
after = []
t = threading.Thread(target=lambda: after.append(os.sched_getscheduler(0)))
t.start(); t.join(); started.set()
print(set(classes) == {os.SCHED_IDLE}, len(classes) >= 2, after == [os.SCHED_IDLE])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True", "True"]


def test_what_dds_lost_before_the_bridge_took_it_is_counted_and_said():
    from types import SimpleNamespace
    relay = Relay(FakeServer(subscribed={topics.COMMAND}))
    relay.add(topics.COMMAND, "engine_interfaces/msg/ActuatorCommand")
    assert "lost" not in relay.summary()
    relay.lost(topics.COMMAND, SimpleNamespace(total_count=3, total_count_change=3))
    relay.lost(topics.COMMAND, SimpleNamespace(total_count=5, total_count_change=2))
    relay.lost("/not/served", SimpleNamespace(total_count=1, total_count_change=1))
    assert relay.topics[topics.COMMAND].lost == 5
    assert f"lost before relayed: {topics.COMMAND} 5" in relay.summary()
