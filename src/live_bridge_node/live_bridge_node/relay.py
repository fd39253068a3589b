"""The live view's relay, the bridge node's pure core (no rclpy, no server).

It decides which topics go out, advertises each once with the schema a bag records for its type
(`engine_common.bag.typesupport.schema`), and forwards each message's CDR bytes as received: no
decode on the hot path. The time a message is sent with is its own sim-time stamp, read from the
bytes where the type starts with a header or a time (every engine_interfaces message, /clock and
/diagnostics), else the newest stamp seen. Before any, sim time is 0, the run's start.

Only topics a client subscribed to are taken from the graph (as foxglove_bridge does): the
bridge node subscribes in ROS to `wanted()` and leaves the rest alone, so a bridge nobody
watches costs the graph nothing but discovery. The app's clock follows the newest stamp sent.

The server is anything with `channel(topic, schema_name, schema_encoding, schema_text)` returning
an object with `log(data, log_time)` and `has_sinks()`, and `broadcast_time(ns)`; the bridge node
hands in the Foxglove SDK's.
"""
from __future__ import annotations

import fnmatch
import struct
import threading
from collections import Counter
from dataclasses import dataclass, field

from engine_common import topics
from engine_common.bag.errors import BagError
from engine_common.bag.typesupport import schema

# first field types whose CDR starts with int32 sec, uint32 nanosec
_STAMP_FIRST = {"std_msgs/Header", "Header", "builtin_interfaces/Time", "builtin_interfaces/msg/Time"}


def starts_with_stamp(definition: str) -> bool:
    """True when the message's first field is a std_msgs/Header or a builtin_interfaces/Time."""
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            return line.split()[0] in _STAMP_FIRST
    return False


def stamp_ns(data: bytes) -> int | None:
    """The stamp at the start of a CDR message (after its 4-byte encapsulation header), or None
    for a payload too short to hold one."""
    if len(data) < 12:
        return None
    # encapsulation kind: 0x0001 CDR little endian, 0x0000 big endian
    sec, nsec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


@dataclass
class Topic:
    type_name: str
    channel: object
    stamped: bool
    latched: bool = False  # transient local: its last message goes again to a new subscriber
    last: tuple[bytes, int] | None = None
    sent: int = 0          # messages forwarded to at least one client
    idle: int = 0          # messages with no client subscribed (not serialised again)
    lost: int = 0          # messages DDS lost before the bridge took them (it fell behind)


@dataclass
class Relay:
    server: object
    allow: list[str] = field(default_factory=list)   # topic patterns (fnmatch); empty: every topic
    clock_ns: int = 0
    topics: dict[str, Topic] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)   # topic: why it is not served
    # client subscriptions per topic: changed from the server's thread, read by the node's
    clients: Counter = field(default_factory=Counter)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def wanted(self) -> set[str]:
        """The advertised topics at least one client subscribed to."""
        with self._lock:
            return {t for t, n in self.clients.items() if n > 0 and t in self.topics}

    def unsubscribed(self, topic: str) -> None:
        with self._lock:
            self.clients[topic] = max(self.clients[topic] - 1, 0)

    def wants(self, topic: str) -> bool:
        if topic in self.topics or topic in self.refused:
            return False
        if self.allow:
            return any(fnmatch.fnmatchcase(topic, p) for p in self.allow)
        return not topics.hidden(topic)

    def add(self, topic: str, type_name: str, latched: bool = False) -> str | None:
        """Advertise `topic`; returns why not, when its type has no definition to serve.
        latched: its publishers keep their last message for late joiners (the run status,
        the lockstep announcements); a client that subscribes mid-run gets it too."""
        try:
            name, encoding, text = schema(type_name)
        except BagError as exc:
            return self.refuse(topic, str(exc))
        channel = self.server.channel(topic, name, encoding, text)
        self.topics[topic] = Topic(name, channel, starts_with_stamp(text), latched)
        return None

    def refuse(self, topic: str, why: str) -> str:
        """Leave `topic` out for good (asked again, `wants` says no); returns why."""
        self.refused[topic] = why
        return why

    def forward(self, topic: str, data: bytes) -> None:
        t = self.topics.get(topic)
        if t is None:
            return
        stamp = stamp_ns(data) if t.stamped else None
        if stamp is not None and stamp > self.clock_ns:
            self.clock_ns = stamp
            self.server.broadcast_time(stamp)
        log_time = self.clock_ns if stamp is None else stamp
        if t.latched:
            t.last = (data, log_time)
        if not t.channel.has_sinks():
            t.idle += 1
            return
        t.channel.log(data, log_time=log_time)
        t.sent += 1

    def lost(self, topic: str, status) -> None:
        """DDS lost `status.total_count_change` messages of `topic` before the bridge took them
        (its reader's history overran while it was starved or stopped)."""
        t = self.topics.get(topic)
        if t is not None:
            t.lost += int(status.total_count_change)

    def subscribed(self, topic: str) -> None:
        """A client subscribed to `topic`: a latched topic's last message goes out again (the
        others already subscribed get it twice, as a late joiner's re-delivery does in ROS)."""
        with self._lock:
            self.clients[topic] += 1
        t = self.topics.get(topic)
        if t is not None and t.last is not None:
            t.channel.log(t.last[0], log_time=t.last[1])

    def summary(self) -> str:
        sent = sum(t.sent for t in self.topics.values())
        lost = {n: t.lost for n, t in self.topics.items() if t.lost}
        return (f"{len(self.topics)} topics served, {sent} messages sent"
                + (f"; lost before relayed: {', '.join(f'{n} {k}' for n, k in sorted(lost.items()))}"
                   if lost else "")
                + (f"; not served: {', '.join(sorted(self.refused))}" if self.refused else ""))
