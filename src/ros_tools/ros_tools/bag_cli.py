"""`engine-mpc bag`: record, play, info and reindex rosbag2 (Jazzy, MCAP) bags."""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock

from engine_common import dds, qos as project_qos
from engine_common.graph import close_participant
from engine_common.msgs import stamp
from engine_common.procgraph import param_value
from .recorder import main as recorder_main
from engine_common.bag.errors import BagError
from engine_common.bag.reader import BagReader
from .bag_tools import info_text, reindex
from engine_common.bag.typesupport import message_class
from engine_common.bag.yamlfmt import profile_to_qos


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="engine-mpc bag", description=__doc__)
    sub = ap.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    rec = sub.add_parser("record", help="record topics into a bag (the bag_recorder node)")
    rec.add_argument("topics", nargs="*", metavar="TOPIC")
    rec.add_argument("-a", "--all", action="store_true", help="record every topic")
    rec.add_argument("-o", "--output", default="", help="bag folder to create")
    rec.add_argument("--no-stop-on-run-done", action="store_true",
                     help="keep recording after the plant reports the end of the run")
    rec.add_argument("--node-name", default="bag_recorder")
    play = sub.add_parser("play", help="publish a bag's messages with their original timing")
    play.add_argument("bag")
    play.add_argument("-r", "--rate", type=float, default=1.0, help="playback rate (default 1)")
    play.add_argument("--clock", nargs="?", type=float, const=40.0, default=None, metavar="HZ",
                      help="publish /clock at HZ (default 40) with the bag's time")
    play.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    play.add_argument("-l", "--loop", action="store_true", help="play again and again")
    play.add_argument("--remap", "-m", nargs="+", default=[], metavar="FROM:=TO",
                      help="publish topic FROM as TO")
    play.add_argument("-d", "--delay", type=float, default=0.0, help="wait this long before playing")
    play.add_argument("--wait-for-subscribers", nargs="+", default=[], metavar="N|TOPIC=N",
                      help="before playing, wait until every played topic has N matched "
                           "subscribers (TOPIC=N: that topic, as published), then 0.3 s more; "
                           "nothing is published before, so a reader that starts late loses "
                           "nothing")
    play.add_argument("--wait-timeout", type=float, default=30.0, metavar="S",
                      help="give up (exit 1, nothing played) when the subscribers are not there "
                           "after S s (default %(default)g)")
    info = sub.add_parser("info", help="summary of a bag")
    info.add_argument("bag")
    rx = sub.add_parser("reindex", help="repair a bag whose writer was killed (summary, metadata.yaml)")
    rx.add_argument("bag")
    return ap


def main(argv: list[str] | None = None) -> int:
    """record, play, inspect and repair rosbag2 (MCAP) bags"""
    args = _parser().parse_args(argv)
    try:
        if args.verb == "info":
            print(info_text(BagReader(args.bag)))
            return 0
        if args.verb == "reindex":
            info = reindex(args.bag)
            print(f"reindexed '{args.bag}': {info['message_count']} messages, "
                  f"{len(info['topics_with_message_count'])} topics")
            return 0
        if args.verb == "record":
            return record(args)
        if args.verb == "play":
            return play(args)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 2


def record(args) -> int:
    if not args.topics and not args.all:
        print("error: give topics to record or -a", file=sys.stderr)
        return 2
    argv = ["bag_recorder", "--ros-args", "-r", f"__node:={args.node_name}",
            "-p", f"all:={param_value(bool(args.all))}",
            "-p", f"stop_on_run_done:={param_value(not args.no_stop_on_run_done)}"]
    if args.topics:
        argv += ["-p", f"topics:={param_value(list(args.topics))}"]
    if args.output:
        argv += ["-p", f"output:={param_value(args.output)}"]
    return recorder_main(argv)


def _remaps(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        a, sep, b = item.partition(":=")
        if not sep or not a or not b:
            raise BagError(f"bad remap '{item}': use FROM:=TO")
        out[a] = b
    return out


def subscriber_counts(items: list[str], names: list[str], remap: dict[str, str]) -> dict[str, int]:
    """--wait-for-subscribers N [TOPIC=N ...] -> {bag topic: N} for the played topics; a TOPIC
    may be named as in the bag or as remapped."""
    back = {to: frm for frm, to in remap.items()}
    out: dict[str, int] = {}
    for item in items:
        topic, eq, n = item.rpartition("=")
        try:
            count = int(n)
        except ValueError:
            count = -1
        if count < 0:
            raise BagError(f"bad --wait-for-subscribers '{item}': use N or TOPIC=N (N >= 0)")
        if not eq:
            out.update({t: count for t in names})
            continue
        t = back.get(topic, topic)
        if t not in names:
            raise BagError(f"--wait-for-subscribers {item}: '{topic}' is not a played topic "
                           f"(played: {', '.join(remap.get(x, x) for x in names)})")
        out[t] = count
    return {t: n for t, n in out.items() if n > 0}


def play(args) -> int:
    if args.rate <= 0:
        raise BagError("--rate must be positive")
    reader = BagReader(args.bag)
    remap = _remaps(args.remap)
    names = list(reader.topics) if args.topics is None else args.topics
    unknown = [t for t in names if t not in reader.topics]
    if unknown:
        raise BagError(f"topic(s) not in the bag: {', '.join(unknown)} "
                       f"(it holds {', '.join(sorted(reader.topics))})")
    wanted = subscriber_counts(args.wait_for_subscribers, names, remap)
    if args.wait_timeout <= 0:
        raise BagError("--wait-timeout must be positive")
    classes = {t: message_class(reader.topics[t].type) for t in names}
    queue = sorted(reader.playable_messages(names), key=lambda m: m.log_time_ns)

    ctx = Context()
    dds.init(args=[], context=ctx)   # the project's Fast DDS profile (dds.py)
    node = rclpy.create_node("rosbag2_player", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        pubs = {t: node.create_publisher(classes[t], remap.get(t, t),
                                         profile_to_qos(reader.topics[t].offered_qos_profiles))
                for t in names}
        clock_pub = node.create_publisher(Clock, "/clock", project_qos.CLOCK) \
            if args.clock else None
        if wanted:
            deadline = time.monotonic() + args.wait_timeout
            while True:
                short = {t: (pubs[t].get_subscription_count(), n) for t, n in wanted.items()
                         if pubs[t].get_subscription_count() < n}
                if not short:
                    # the writer has matched them; give the readers' side of the match a
                    # moment (as the plant settles before cycle 0)
                    settle = time.monotonic() + 0.3
                    while time.monotonic() < settle:
                        executor.spin_once(timeout_sec=0.05)
                    break
                if time.monotonic() > deadline:
                    raise BagError("waited " f"{args.wait_timeout:g} s for subscribers, nothing "
                                   "played: " + ", ".join(f"{remap.get(t, t)} has {have} of {n}"
                                                          for t, (have, n) in short.items()))
                executor.spin_once(timeout_sec=0.05)
        if args.delay > 0:
            time.sleep(args.delay)
        if not queue:
            print("bag holds no messages to play", file=sys.stderr)
        while True:
            _play_once(queue, pubs, clock_pub, args.rate, args.clock, executor)
            if not args.loop or not queue:
                break
        for p in pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
        time.sleep(0.2)
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        close_participant("bag play's participant", node, ctx, executor)   # bounded


def _play_once(queue, pubs, clock_pub, rate, clock_hz, executor) -> None:
    if not queue:
        return
    bag0 = queue[0].log_time_ns
    wall0 = time.monotonic()
    clock_period = 1.0 / clock_hz if clock_hz else None
    next_clock = wall0

    def bag_now() -> int:
        return bag0 + int((time.monotonic() - wall0) * rate * 1e9)

    def publish_clock() -> None:
        c = Clock()
        c.clock = stamp(bag_now() * 1e-9)
        clock_pub.publish(c)

    for m in queue:
        due = wall0 + (m.log_time_ns - bag0) / 1e9 / rate
        while True:
            now = time.monotonic()
            if clock_pub is not None and now >= next_clock:
                publish_clock()
                next_clock += clock_period
            if now >= due:
                break
            wake = due if clock_pub is None else min(due, next_clock)
            time.sleep(max(0.0, min(wake - now, 0.05)))
        pubs[m.topic].publish(m.data)
    if clock_pub is not None:
        publish_clock()
