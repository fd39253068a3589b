"""`bag_recorder`: records topics as received (CDR bytes) into a rosbag2 Jazzy bag (MCAP storage).

A lockstep participant: it subscribes to the topics it must record as soon as their publishers
appear, announces itself ready (role `recorder`) once every listed topic is matched, and closes
the bag once the plant's run status says done and the final measurement has been recorded.
Ctrl-C (or SIGTERM) also closes the bag cleanly.
"""
from __future__ import annotations

import os
import struct
import sys
import threading
import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int64

from engine_common import numerics, qos, topics as T
from engine_common.bag import BagError, BagReader, BagWriter
from engine_common.bag.typesupport import cycle_reader, message_class
from engine_common.bag.yamlfmt import qos_to_dict
from engine_common.graph import GraphNode, Param, ReadyAnnouncer, RunDoneWatcher, declare_params, run_node
from engine_common.lockstep import AckCadence, CycleGaps
from engine_common.procgraph import SESSION_ENV
from .tap import RawTap

PARAMS = (
    Param("output", "", "bag folder to create; empty or ending in '/': a new "
          "rosbag2_YYYY_MM_DD-HH_MM_SS (in that folder)", read_only=True),
    Param("topics", [], "topics to record", read_only=True),
    Param("all", False, "record every (non-hidden) topic that appears", read_only=True),
    Param("stop_on_run_done", True, "close the bag and exit once the run is done and its final "
          "measurement is recorded"),
    Param("final_topic", T.MEASUREMENT, "topic whose message of the final cycle ends the recording"),
    Param("done_timeout_s", 5.0, "after the run is done, close at the latest this long later",
          (0.0, 600.0)),
    Param("linger_s", 1.0, "after the final measurement, keep recording until every other "
          "writer of the recorded topics has left, or this long at most", (0.0, 60.0)),
    Param("depth", 1000, "subscription queue depth (keep last)", (1, 100000)),
    Param("session", "", "the recording this recorder belongs to: a recorder respawned with the "
          "same session (and output) continues the bag it began and that was cut off, in a new "
          "file (empty: $ENGINE_MPC_RECORDING_SESSION, which engine-mpc launch sets per launch; "
          "neither: an existing output folder is refused)", read_only=True),
)


def request_qos(infos, depth: int, topic: str = "", kept: bool = False) -> QoSProfile:
    """rosbag2's adapt_request_to_offers: reliable / transient local only if every publisher
    offers it, so that the recorder connects to all of them. On the loop's topics whose
    writers keep their history for a respawned recorder (`topic`, topics.keeps_history),
    transient local only where `kept` asks for that history: a transient local reader matches
    no volatile writer, so a recorder that needs none (the first of a run) requests volatile
    and hears every writer that comes later, a rogue one too."""
    q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    rel = [i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos]
    tl = [i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos]
    q.reliability = ReliabilityPolicy.RELIABLE if rel and all(rel) else ReliabilityPolicy.BEST_EFFORT
    q.durability = DurabilityPolicy.TRANSIENT_LOCAL if tl and all(tl) else DurabilityPolicy.VOLATILE
    if T.keeps_history(topic) and not kept:
        q.durability = DurabilityPolicy.VOLATILE
    return q


class BagRecorder(GraphNode):
    def __init__(self):
        super().__init__("bag_recorder")
        self.writer = None
        self.lost: dict[str, int] = {}   # topic -> samples DDS reported lost
        self.gaps = CycleGaps()          # measurements the bag misses (real time waits for nobody)
        self.pub_ack = None
        self.acks = AckCadence()
        self.cycle_of: dict[str, object] = {}   # topic -> bytes -> cycle (lockstep topics)
        p = self.p = declare_params(self, PARAMS)
        self.wanted = [self.resolve_topic_name(t) for t in p["topics"]]
        if not self.wanted and not p["all"]:
            self.get_logger().error("nothing to record: give topics or all:=true")
            self.finish(2)
            return
        out = p["output"]
        if not out or out.endswith("/"):   # a parent folder: a new bag named as rosbag2 names it
            out += time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        try:
            # the numerics fingerprint of the machine recording: a replay that differs names
            # what differs (engine_common.numerics)
            self.writer = BagWriter(out, custom_data=numerics.to_custom_data(
                numerics.fingerprint()), session=p["session"] or os.environ.get(SESSION_ENV, ""))
        except BagError as exc:
            self.get_logger().error(str(exc))
            self.finish(2)
            return
        self.subs: dict[str, object] = {}
        if self.writer.earlier:
            self.resume()
        # every message is taken on the tap's thread (tap.py: the executor costs about 0.5 ms
        # of CPU per message); the lock orders it with the timers and the close
        self.lock = threading.RLock()
        self.tap = RawTap(self, self.on_message)
        self.final_cycle: int | None = None
        self.last_final_topic_cycle = -1
        self.done_at: float | None = None
        self.closing: bool | None = False   # None: lingering before the close at closing_at
        self.closing_at = 0.0
        self.writers_gone_at: float | None = None
        self.announcer = None
        self.count = 0
        self.watcher = RunDoneWatcher(self, self.on_run_done)
        self.create_timer(0.1, self.discover)
        self.create_timer(0.25, self.tick)
        self.get_logger().info(f"recording to '{self.writer.dir}': "
                               f"{'all topics' if p['all'] else ', '.join(self.wanted)}")
        self.discover()

    def resume(self) -> None:
        """A respawned recorder: the bag goes on in a new file. The cycles between the last
        measurement its predecessor wrote and the first this one hears count as missed
        (CycleGaps); the writers' kept history (qos.LOCKSTEP_KEPT) normally leaves none."""
        last = None
        try:
            cut = BagReader(self.writer.earlier[-1])
            if T.MEASUREMENT in cut.topics:
                read = cycle_reader(cut.topics[T.MEASUREMENT].type)
                for raw in cut.raw_messages([T.MEASUREMENT]):
                    try:
                        cycle = int(read(raw.data))
                    except (AttributeError, BagError, TypeError, ValueError, struct.error):
                        continue     # malformed bytes, kept as recorded
                    last = cycle if last is None else max(last, cycle)
        except BagError as exc:
            self.get_logger().warn(f"the cut-off file {self.writer.earlier[-1].name}: {exc}")
        if last is not None:
            self.gaps.heard(last)
        self.get_logger().warn(
            f"continuing the cut-off bag '{self.writer.dir}' in {self.writer.file.name} (its "
            f"files so far: {', '.join(f.name for f in self.writer.earlier)}; last measurement "
            f"written: {'none' if last is None else last})")

    # -- discovery -------------------------------------------------------------------------
    def discover(self) -> None:
        # a topic registered while the tap writes would share the MCAP writer's chunk with it
        with self.lock:
            self._discover()

    def _discover(self) -> None:
        if self.closing:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or not types:
                continue
            if not (name in self.wanted or (self.p["all"] and not T.hidden(name))):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            self.subscribe(name, types[0], infos)
        # a topic refused (its type unknown here) was warned about and does not hold the run up
        if self.announcer is None and all(
                t in self.subs and (self.subs[t] is None or self.subs[t].get_publisher_count() > 0)
                for t in self.wanted):
            self.announcer = ReadyAnnouncer(self, "recorder", [])

    def subscribe(self, name: str, type_name: str, infos) -> None:
        try:
            cls = message_class(type_name)
            digest = str(infos[0].topic_type_hash)
            self.writer.add_topic(name, type_name, [qos_to_dict(i.qos_profile) for i in infos],
                                  digest if digest.startswith("RIHS01_") else "")
        except BagError as exc:
            self.get_logger().warn(f"not recording {name}: {exc}")
            self.subs[name] = None
            return
        if name == T.MEASUREMENT and self.pub_ack is None:
            # a recorder of the measurements is a lockstep participant: it acknowledges what it
            # wrote (every few cycles, lockstep.AckCadence), and the plant runs no more than a
            # window ahead of that (one that records other topics only must not hold the loop up)
            self.pub_ack = self.create_publisher(Int64, T.RECORDED, qos.LOCKSTEP_WATCHED)
        self.subs[name] = self.tap.subscribe(
            name, cls, request_qos(infos, self.p["depth"], name, kept=bool(self.writer.earlier)),
            on_lost=self.on_lost)
        self.get_logger().info(f"subscribed to {name} [{type_name}]")

    def on_lost(self, topic: str, ev) -> None:
        """DDS says samples never reached this reader (gone from the writer's history before a
        repair): the bag misses them, and says so in the log."""
        with self.lock:
            self.lost[topic] = self.lost.get(topic, 0) + int(ev.total_count_change)
            self.get_logger().warn(f"{topic}: {ev.total_count_change} message(s) lost before they "
                               f"reached the recorder ({self.lost[topic]} so far)")

    # -- recording -------------------------------------------------------------------------
    def on_message(self, topic: str, data: bytes, info) -> None:
        with self.lock:
            self._record(topic, data, info)

    def _record(self, topic: str, data: bytes, info) -> None:
        if self.closing:
            return
        recv = time.time_ns()
        src = info.get("source_timestamp") if isinstance(info, dict) else None
        self.writer.write(topic, data, recv, src or recv)
        self.count += 1
        final = topic == self.p["final_topic"]
        if final or topic == T.MEASUREMENT:
            try:
                read = self.cycle_of.get(topic)
                if read is None:
                    read = self.cycle_of[topic] = cycle_reader(self.writer.topics[topic]["type"])
                cycle = int(read(data))
            except (AttributeError, BagError, TypeError, ValueError, struct.error):
                cycle = None
            if cycle is not None and topic == T.MEASUREMENT:
                self.gaps.heard(cycle)
                if self.pub_ack is not None and self.acks.due(cycle):
                    # written: the lockstep plant may run on (lockstep.RecorderGate's window)
                    self.pub_ack.publish(Int64(data=cycle))
            if final:
                if cycle is not None:
                    self.last_final_topic_cycle = max(self.last_final_topic_cycle, cycle)
                self.check_done()

    def on_run_done(self, status) -> None:
        with self.lock:
            self.final_cycle = int(status.cycle)
            self.done_at = time.monotonic()
            self.check_done()
        # from here on, look often: the bag closes as soon as the graph's writers have left
        self.create_timer(0.02, self.tick)

    def check_done(self) -> None:
        if not self.p["stop_on_run_done"] or self.final_cycle is None or self.closing is not False:
            return
        if self.p["final_topic"] in self.subs and self.last_final_topic_cycle < self.final_cycle:
            return
        self.closing_at = time.monotonic() + self.p["linger_s"]
        self.closing = None   # lingering: keep recording until closing_at

    def tick(self) -> None:
        if self.tap.error is not None:
            self.get_logger().error(f"recording stopped: {type(self.tap.error).__name__}: "
                                    f"{self.tap.error}")
            self.close_bag("recording failed")
            self.finish(1)
            return
        with self.lock:
            self._tick()

    def _tick(self) -> None:
        if self.writer is None or self.writer.closed:
            return
        self.writer.flush_if_due()
        now = time.monotonic()
        if self.closing is None and (now >= self.closing_at or self._all_taken(now)):
            self.close_bag("run done, final measurement recorded")
            self.finish(0)
        elif (self.p["stop_on_run_done"] and self.done_at is not None and self.closing is False
              and now - self.done_at > self.p["done_timeout_s"]):
            self.get_logger().warn(
                f"run done but {self.p['final_topic']} of cycle {self.final_cycle} never arrived "
                f"(last: {self.last_final_topic_cycle}); closing")
            self.close_bag("done timeout")
            self.finish(1)

    def _all_taken(self, now: float) -> bool:
        """No writer but our own is left on any recorded topic, and the tap has taken all that
        came before: nothing more can come. A node leaves the graph only once its readers (we
        are one) acknowledged all it sent (GraphNode.leave), so the bag closes with everything
        and without a fixed wait. Acknowledged is not yet taken: a wake of the tap that began
        after the writers left must since have found every queue empty (RawTap.empty_wake_since);
        it is poked each tick until one has."""
        own = {p.topic_name for p in self.publishers}
        if not all(sub is None or sub.get_publisher_count() <= (t in own)
                   for t, sub in self.subs.items()):
            self.writers_gone_at = None
            return False
        if self.writers_gone_at is None:
            self.writers_gone_at = now
        empty = self.tap.empty_wake_since
        if empty is not None and empty > self.writers_gone_at:
            return True
        self.tap.poke()
        return False

    def close_bag(self, why: str) -> None:
        with self.lock:
            self._close_bag(why)

    def _close_bag(self, why: str) -> None:
        self.closing = True
        if self.writer is not None and not self.writer.closed:
            info = self.writer.close()
            text = f"bag '{self.writer.dir}' closed ({why}): {info['message_count']} messages"
            if self.lost:
                text += ", lost before recording: " + ", ".join(
                    f"{t} {n}" for t, n in sorted(self.lost.items()))
            if self.gaps.missed:
                text += (f", {T.MEASUREMENT} missed: {self.gaps.missed} cycle(s) "
                         f"({self.gaps.describe()})")
            if self.context.ok():
                self.get_logger().info(text)
            else:   # after Ctrl-C the context is gone, and with it /rosout
                print(f"[bag_recorder] {text}", file=sys.stderr, flush=True)

    def interrupted(self, executor) -> None:
        """Ctrl-C / SIGTERM (a launch stops the recorder after every other node): what DDS
        delivered before is still on its way here (the plant's aborted run status among it):
        take it before the bag closes, until the run's final status is in (when the run
        started) and nothing came for 0.1 s, 2 s at most (on a busy machine the recorder may be
        the last process to get the CPU)."""
        now = time.monotonic()
        end, idle_since, seen = now + 2.0, now, self.count
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)   # the tap takes the messages meanwhile
            if self.count != seen:
                seen, idle_since = self.count, time.monotonic()
            watcher = getattr(self, "watcher", None)
            ended = watcher is None or watcher.status is not None or T.MEASUREMENT not in self.subs
            if ended and time.monotonic() - idle_since >= 0.1:
                break

    def destroy_node(self):
        # the bag is closed before any subscription is destroyed: the middleware's teardown is
        # where Fast DDS can hang (engine_common.exitguard), and what is recorded is then on
        # disk, whole, whatever happens there
        tap = getattr(self, "tap", None)
        try:
            if tap is not None:
                tap.stop()
            self.close_bag("shutdown")
            if tap is not None:
                tap.close()
        finally:
            return super().destroy_node()


def main(args=None) -> int:
    # the recorded messages go through the tap (tap.py); the executor serves the node's timers,
    # its run-status watcher and the subscriptions' QoS events, a few wakes a second
    return run_node(BagRecorder, args, prog="bag_recorder", description=__doc__.strip(),
                    params=PARAMS, executor_class=SingleThreadedExecutor)
