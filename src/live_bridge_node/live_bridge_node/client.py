"""A minimal Foxglove WebSocket client (protocol `foxglove.sdk.v1`), for scripts, benchmarks and
tests that watch the live view the way the Foxglove app does.

    python -m live_bridge_node.client --port 8765 [--only TOPIC ...] [--until TOPIC ...]

runs one in a process of its own, as the app is: it prints one JSON line once subscribed to the
`--until` topics, and one when the bridge closes the connection (or on SIGTERM) with the message
frames it got per topic and its own CPU time."""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import struct
import threading
import time

from websockets.exceptions import ConnectionClosedOK
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"


class Client:
    """A Foxglove WebSocket client on its own thread, as the Foxglove app connects: it
    subscribes to every channel advertised and keeps each message frame as (topic, log_time,
    payload). With `stall_s`, once subscribed to the `until` topics it reads nothing more and
    disconnects after `stall_s` (a stalled viewer)."""

    def __init__(self, port: int, host: str = "127.0.0.1", until: tuple = (),
                 stall_s: float | None = None, timeout_s: float = 600.0,
                 only: set | None = None):
        self.host, self.port, self.until, self.stall_s = host, port, until, stall_s
        self.only = only   # subscribe to these topics alone (None: every channel)
        self.timeout_s = timeout_s
        self.channels: dict[int, dict] = {}
        self.frames: list[tuple[str, int, bytes]] = []
        self.subscribed: set[str] = set()
        self.error: BaseException | None = None
        self.ready = threading.Event()   # subscribed to every `until` topic
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, daemon=True)

    def start(self) -> "Client":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)

    def _main(self) -> None:
        try:
            self._run()
        except BaseException as exc:   # noqa: BLE001 (the test reads it)
            self.error = exc

    def _run(self) -> None:
        # the synchronous client: about 60 % of the CPU of asyncio's recv under wait_for per
        # frame (measured: BENCHMARKS.md, "Live view"), and the client shares the machine with
        # the loop it watches
        with connect(f"ws://{self.host}:{self.port}", subprotocols=[SUBPROTOCOL],
                     max_size=None) as ws:
            t0 = time.monotonic()
            subs: dict[int, str] = {}
            while not self._stop.is_set():
                if self.stall_s is not None and self.subscribed >= set(self.until):
                    # a stalled client: it reads nothing more, then leaves mid-run
                    self._stop.wait(self.stall_s)
                    return
                try:
                    frame = ws.recv(timeout=0.2)
                except ConnectionClosedOK:
                    return            # the bridge left the graph at the end of the run
                except TimeoutError:
                    if time.monotonic() - t0 > self.timeout_s:
                        raise
                    continue
                t0 = time.monotonic()   # timeout_s: without a frame
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        new = [c for c in msg["channels"] if c["id"] not in self.channels
                               and (self.only is None or c["topic"] in self.only)]
                        for c in new:
                            self.channels[c["id"]] = c
                            subs[c["id"]] = c["topic"]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
                        self.subscribed |= {c["topic"] for c in new}
                        if self.subscribed >= set(self.until):
                            self.ready.set()
                elif frame[0] == 1:   # message data: opcode, subscription id, log time, payload
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.frames.append((subs[sub], log_time, bytes(frame[13:])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m live_bridge_node.client",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--only", action="append", default=None, metavar="TOPIC",
                    help="subscribe to this topic alone (repeatable; default: every channel)")
    ap.add_argument("--until", action="append", default=[], metavar="TOPIC",
                    help="say 'subscribed' once subscribed to these (repeatable)")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds without a frame")
    args = ap.parse_args(argv)
    client = Client(args.port, args.host, until=tuple(args.until), timeout_s=args.timeout,
                    only=set(args.only) if args.only else None)
    signal.signal(signal.SIGTERM, lambda *_: client._stop.set())
    client.start()
    # the main thread only waits: the frames are read on the client's thread alone
    while client._thread.is_alive() and not client.ready.wait(0.5):
        pass
    if client.ready.is_set():
        t = os.times()
        print(json.dumps({"subscribed": sorted(client.subscribed),
                          "cpu_s": round(t.user + t.system, 3)}), flush=True)
    while client._thread.is_alive():
        client._thread.join(0.5)
    frames: dict[str, int] = {}
    for topic, _, _ in client.frames:
        frames[topic] = frames.get(topic, 0) + 1
    t = os.times()
    print(json.dumps({"frames": frames, "cpu_s": round(t.user + t.system, 3),
                      "error": None if client.error is None else repr(client.error)}), flush=True)
    return 0 if client.error is None else 1


def bridge_takes(domain: int, wanted, timeout: float = 30.0, node_name: str = "live_bridge") -> None:
    """Wait until the bridge subscribes in ROS to every topic of `wanted` (it does once a client
    watches them); TimeoutError after `timeout`."""
    # rclpy loads for the probe alone: the client itself needs no ROS
    import rclpy
    from engine_common import dds
    from engine_common.graph import close_participant
    from rclpy.context import Context
    ctx = Context()
    dds.init(context=ctx, domain_id=domain)   # the project's Fast DDS profile (dds.py)
    node = rclpy.create_node("live_probe", context=ctx)
    try:
        deadline = time.monotonic() + timeout
        while not all(any(i.node_name == node_name for i in node.get_subscriptions_info_by_topic(t))
                      for t in wanted):
            if time.monotonic() > deadline:
                raise TimeoutError(f"the bridge did not subscribe to {', '.join(wanted)}")
            time.sleep(0.05)
    finally:
        close_participant("the live probe", node, ctx)   # bounded


if __name__ == "__main__":
    sys.exit(main())
