"""`live_bridge`: the running graph in Foxglove. Advertises every topic as it appears on a
Foxglove WebSocket server (foxglove-sdk), with the schema a bag records for its type, and while a
client watches a topic forwards its messages as received (raw CDR), stamped with their sim time. Open it in the Foxglove app: open connection,
Foxglove WebSocket, ws://localhost:8765 (docs/live.md).

A passive listener: it is no lockstep participant and the plant never waits for it. Clients can
only watch: nothing is published, called or set through the bridge. It binds to 127.0.0.1 unless
told otherwise; host:=0.0.0.0 serves every topic of the graph, unauthenticated and unencrypted,
to anyone who can reach the port.
"""
from __future__ import annotations

import os
import sys

from rclpy.qos import DurabilityPolicy

from engine_common.bag.errors import BagError
from engine_common.bag.typesupport import message_class
from engine_common.graph import GraphNode, Param, RunDoneWatcher, declare_params, run_node
from ros_tools.recorder import request_qos
from ros_tools.tap import RawTap

from .relay import Relay

PARAMS = (
    Param("host", "127.0.0.1", "address to serve on (0.0.0.0: every interface, which exposes "
          "the graph's data to the network)", read_only=True),
    Param("port", 8765, "WebSocket port (0: any free port, logged)", (0, 65535), read_only=True),
    Param("topics", [], "topics to serve (fnmatch patterns, e.g. /engine/*); empty: every "
          "non-hidden topic", read_only=True),
    Param("depth", 1000, "subscription queue depth (keep last): how far the bridge may fall "
          "behind the graph before it misses a message", (1, 100000), read_only=True),
    Param("gather_ms", 20.0, "take the graph's messages a batch at a time, this often: a viewer "
          "sees each at most this much later, and the bridge wakes once a batch instead of "
          "once a message (0: at once)", (0.0, 1000.0), read_only=True),
    Param("background", True, "run at the idle scheduling class (Linux SCHED_IDLE): the bridge "
          "takes only CPU time the graph leaves, so a viewer never delays the loop",
          read_only=True),
    Param("exit_on_run_done", True, "leave the graph once the plant reports the end of the run "
          "(after linger_s)"),
    Param("linger_s", 1.0, "after the run is done, keep serving this long", (0.0, 3600.0)),
)
SERVER_NAME = "engine-mpc live view"


class FoxgloveServer:
    """The relay's server, on the Foxglove SDK: its own context, so its channels go to this
    server only (never to the SDK's global log sinks)."""

    def __init__(self, host: str, port: int, relay=lambda: None):
        # the Foxglove SDK is the live view's alone: loaded when it serves
        import foxglove
        from foxglove.websocket import ServerListener
        self._fg = foxglove
        self.context = foxglove.Context()

        class Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:
                if relay() is not None:
                    relay().subscribed(channel.topic)

            def on_unsubscribe(self, client, channel) -> None:
                if relay() is not None:
                    relay().unsubscribed(channel.topic)
        # Time: the app's clock follows the run's sim time; no ClientPublish, Services or
        # Parameters capability, so a client cannot write anything into the graph
        self.server = foxglove.start_server(name=SERVER_NAME, host=host, port=port,
                                            context=self.context, server_listener=Listener(),
                                            capabilities=[foxglove.Capability.Time])
        self.port = self.server.port

    def channel(self, topic: str, schema_name: str, encoding: str, text: str):
        return self._fg.Channel(topic, message_encoding="cdr", context=self.context,
                                schema=self._fg.Schema(name=schema_name, encoding=encoding,
                                                       data=text.encode()))

    def broadcast_time(self, ns: int) -> None:
        self.server.broadcast_time(ns)

    def stop(self) -> None:
        self.server.stop()


def background() -> str | None:
    """Put every thread of this process, and those it starts later, in the idle scheduling
    class. Measured: a watched run took 4-16 % less wall time than with the bridge at normal
    priority (BENCHMARKS.md, "Live view"): woken at each message, a normal-priority bridge
    preempts the loop's processes on a small machine, an idle-class one runs in the gaps the
    lockstep chain leaves. Returns why not, where the system refuses."""
    if not hasattr(os, "SCHED_IDLE"):
        return "this system has no idle scheduling class"
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_IDLE, os.sched_param(0))
        except ProcessLookupError:   # a thread that ended since the listing
            continue
        except OSError as exc:       # a sandbox that forbids it
            return str(exc)
    return None


class LiveBridge(GraphNode):
    def __init__(self):
        super().__init__("live_bridge")
        p = self.p = declare_params(self, PARAMS)
        self.server = self.relay = None
        if p["background"]:
            # before the server starts, so its threads inherit the class; the middleware's
            # threads exist already and are set one by one
            why = background()
            if why:
                self.get_logger().warn(f"the bridge runs at normal priority: {why}")
        try:
            # the relay exists once the server does (no channel, no subscription, before it)
            self.server = FoxgloveServer(p["host"], int(p["port"]), relay=lambda: self.relay)
        except RuntimeError as exc:   # the SDK's bind error ("Address already in use", ...)
            self.get_logger().error(
                f"cannot serve the live view on {p['host']}:{p['port']}: {exc}. Another program "
                "(or another live view) holds the port: give another with port:=N "
                "(engine-mpc run --live-port N)")
            self.finish(2)
            return
        self.relay = Relay(self.server, allow=list(p["topics"]))
        # the watched topics are taken on a thread of their own, in batches (ros_tools.tap),
        # not by the executor one message at a time
        self.tap = RawTap(self, lambda topic, data, _info: self.relay.forward(topic, data),
                          gather_s=p["gather_ms"] / 1000.0)
        self.subs: dict[str, object] = {}
        self.how: dict[str, tuple] = {}    # advertised topic: (message class, QoS) to take it
        self.get_logger().info(f"live view on ws://{p['host']}:{self.server.port} (Foxglove: open "
                               "connection, Foxglove WebSocket)")
        self.create_timer(0.25, self.discover)
        self.create_timer(0.05, self.follow_clients)
        if p["exit_on_run_done"]:
            RunDoneWatcher(self, self.on_run_done)
        self.discover()

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if not types or not self.relay.wants(name):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            try:
                cls = message_class(types[0])
            except BagError as exc:
                why = self.relay.refuse(name, str(exc))
            else:
                qos = request_qos(infos, self.p["depth"])
                why = self.relay.add(name, types[0],
                                     latched=qos.durability == DurabilityPolicy.TRANSIENT_LOCAL)
            if why:
                self.get_logger().warn(f"not serving {name}: {why}")
                continue
            self.how[name] = (cls, qos)

    def follow_clients(self) -> None:
        """Take from the graph what clients watch, and no more."""
        if self.tap.error is not None and self.exit_code is None:
            self.get_logger().error(f"the live view stopped relaying: {self.tap.error!r}")
            self.finish(1)
            return
        wanted = self.relay.wanted()
        for name in wanted - set(self.subs):
            cls, qos = self.how[name]
            self.subs[name] = self.tap.subscribe(name, cls, qos, on_lost=self.relay.lost)
        for name in set(self.subs) - wanted:
            self.tap.unsubscribe(self.subs.pop(name))

    def on_run_done(self, _status) -> None:
        self.create_timer(max(self.p["linger_s"], 0.01), lambda: self.finish(0))

    def destroy_node(self):
        if getattr(self, "tap", None) is not None:
            self.tap.close()      # first: nothing is relayed after, and its losses are counted
            self.tap = None
        if self.server is not None:
            text = f"live view closed: {self.relay.summary()}"
            if self.context.ok():
                self.get_logger().info(text)
            else:   # after Ctrl-C the context is gone, and with it /rosout
                print(f"[live_bridge] {text}", file=sys.stderr, flush=True)
            self.server.stop()
            self.server = None
        return super().destroy_node()


def main(args=None) -> int:
    # the events executor (rclpy's experimental module) loads with the bridge
    from rclpy.experimental.events_executor import EventsExecutor
    # every message of the graph passes through here: the events executor (C++) costs a
    # quarter of the default executor's CPU per message (measured: BENCHMARKS.md, "Live view")
    return run_node(LiveBridge, args, prog="live_bridge", description=__doc__.strip(),
                    params=PARAMS, executor_class=EventsExecutor)
