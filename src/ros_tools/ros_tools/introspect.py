"""`engine-mpc topic|node|param`: the graph seen as `ros2 topic`, `ros2 node` and `ros2 param` show
it (same verbs, options and output formats), for a machine without ros2cli.

Each command joins the graph (ROS_DOMAIN_ID from the environment) as a hidden node and waits for
discovery to settle or for the topic/node asked for, up to a timeout, instead of a fixed sleep.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from contextlib import contextmanager

from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy
import yaml

from engine_common import dds, topics
from engine_common.graph import close_participant
from engine_common.bag.errors import BagError
from engine_common.bag.typesupport import message_class
from .msgyaml import get_field, is_message, to_yaml
from .recorder import request_qos

@contextmanager
def graph_node():
    ctx = Context()
    dds.init(args=[], context=ctx)   # the project's Fast DDS profile (dds.py)
    node = rclpy.create_node(f"_engine_mpc_cli_{os.getpid()}", context=ctx,
                             start_parameter_services=False)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    node.executor_ = ex
    try:
        yield node
    except KeyboardInterrupt:
        pass
    finally:
        close_participant("the command's participant", node, ctx, ex)   # bounded


def spin_for(node, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        node.executor_.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))


def wait_stable(node, probe, timeout: float, settle: float | None = None):
    """Poll `probe()` until it stops changing for `settle` s (default: dds.discovery_settle_s,
    1.2 s under the project's profile) after it first shows something besides ourselves, or
    until `timeout` passes; returns the last value."""
    if settle is None:
        settle = dds.discovery_settle_s()
    deadline = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while True:
        value = probe()
        now = time.monotonic()
        if value != last:
            last, since = value, now
        elif value and now - since >= settle:
            return value
        if now >= deadline:
            return value
        spin_for(node, 0.05)


def wait_topic(node, topic: str, timeout: float) -> list[str] | None:
    deadline = time.monotonic() + timeout
    while True:
        types = dict(node.get_topic_names_and_types()).get(topic)
        if types and node.count_publishers(topic) > 0:
            return types
        if time.monotonic() >= deadline:
            return types or None
        spin_for(node, 0.05)


def _topics(node, include_hidden: bool):
    return sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types()
                  if include_hidden or not topics.hidden(n))


def _qos_for(node, topic: str, depth: int = 100, live: bool = False):
    """The QoS that matches every publisher of `topic` (as ros2cli and rosbag2 choose it).
    live: only what is published from now on, never a writer's kept history: `topic hz`
    always (as ros2 topic hz, whose sensor-data profile is volatile), `topic echo` on the
    loop's topics whose writers keep 2000 samples for a respawned recorder
    (topics.keeps_history), which a look at the topic must not replay."""
    q = request_qos(node.get_publishers_info_by_topic(topic), depth, topic)
    if live:
        q.durability = DurabilityPolicy.VOLATILE
    return q


# -- topic -------------------------------------------------------------------------------
def topic_main(argv: list[str] | None = None) -> int:
    """list, inspect, echo and time topics"""
    ap = argparse.ArgumentParser(prog="engine-mpc topic", description="Topics of the graph "
                                 "(as `ros2 topic`)")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    lst = sub.add_parser("list", help="topic names")
    lst.add_argument("-t", "--show-types", action="store_true", help="with their types")
    lst.add_argument("-a", "--include-hidden-topics", action="store_true")
    lst.add_argument("--timeout", type=float, default=8.0, help="discovery wait (s)")
    info = sub.add_parser("info", help="type and endpoints of a topic")
    info.add_argument("topic")
    info.add_argument("-v", "--verbose", action="store_true", help="endpoints with their QoS")
    info.add_argument("--timeout", type=float, default=3.0)
    echo = sub.add_parser("echo", help="print messages as YAML")
    echo.add_argument("topic")
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("--field", default=None, help="print only this field (a.b.c)")
    echo.add_argument("--flow-style", action="store_true")
    echo.add_argument("--no-arr", action="store_true")
    echo.add_argument("--no-str", action="store_true")
    echo.add_argument("--truncate-length", "-l", type=int, default=128)
    echo.add_argument("--full-length", "-f", action="store_true")
    echo.add_argument("--timeout", type=float, default=5.0,
                      help="give up when no publisher appears (or, with --once, no message "
                           "arrives) this long")
    hz = sub.add_parser("hz", help="receive rate of a topic")
    hz.add_argument("topic")
    hz.add_argument("-w", "--window", type=int, default=10000)
    hz.add_argument("--duration", type=float, default=0.0, help="exit after this long (0: never)")
    hz.add_argument("--timeout", type=float, default=5.0, help="give up when no publisher appears")
    args = ap.parse_args(argv)
    with graph_node() as node:
        return {"list": _topic_list, "info": _topic_info, "echo": _topic_echo,
                "hz": _topic_hz}[args.verb](node, args)
    return 0


def _name(node, topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def _topic_list(node, args) -> int:
    found = wait_stable(node, lambda: _topics(node, args.include_hidden_topics), args.timeout)
    for name, types in found:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _topic_info(node, args) -> int:
    topic = _name(node, args.topic)
    types = wait_topic(node, topic, args.timeout)
    if not types:
        print(f"Unknown topic '{topic}'", file=sys.stderr)
        return 1
    wait_stable(node, lambda: (node.count_publishers(topic), node.count_subscribers(topic)),
                args.timeout)   # let the endpoint counts settle
    end = "\n\n" if args.verbose else "\n"
    print(f"Type: {'; '.join(types)}", end=end)
    print(f"Publisher count: {node.count_publishers(topic)}", end=end)
    if args.verbose:
        for i in node.get_publishers_info_by_topic(topic):
            print(i, end=end)
    subs = [i for i in node.get_subscriptions_info_by_topic(topic)
            if i.node_name != node.get_name()]
    print(f"Subscription count: {len(subs)}", end=end)
    if args.verbose:
        for i in subs:
            print(i, end=end)
    return 0


def _published(node, args):
    """(topic, type name, message class) of the topic `args` names, once a publisher of it
    appears; None, said on stderr, where none does in time or its type cannot be read."""
    topic = _name(node, args.topic)
    types = wait_topic(node, topic, args.timeout)
    if not types:
        print(f"error: topic '{topic}' not found: no publisher appeared in {args.timeout:g} s",
              file=sys.stderr)
        return None
    try:
        return topic, types[0], message_class(types[0])
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def _topic_echo(node, args) -> int:
    found = _published(node, args)
    if found is None:
        return 1
    topic, type_name, cls = found
    truncate = None if args.full_length else args.truncate_length
    state = {"n": 0, "error": None}

    def on_msg(msg):
        if args.once and state["n"]:
            return
        value = msg
        if args.field:
            try:
                value = get_field(msg, args.field)
            except KeyError as exc:
                state["error"] = f"error: {exc.args[0]} in {type_name}"
                return
        if is_message(value) or isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            text = to_yaml(value, truncate, args.flow_style, args.no_arr, args.no_str)
        else:
            text = f"{value}\n"
        sys.stdout.write(text + "---\n")
        sys.stdout.flush()
        state["n"] += 1
    node.create_subscription(cls, topic, on_msg, _qos_for(node, topic))
    deadline = time.monotonic() + args.timeout
    while not state["error"]:
        node.executor_.spin_once(timeout_sec=0.1)
        if args.once and state["n"]:
            return 0
        if args.once and time.monotonic() > deadline:
            print(f"error: no message on '{topic}' in {args.timeout:g} s", file=sys.stderr)
            return 1
    print(state["error"], file=sys.stderr)
    return 1


def hz_stats(stamps_s: list[float]) -> tuple[float, float, float, float, int] | None:
    """(rate, min, max, std dev, window) over receive times, as `ros2 topic hz` computes them."""
    if len(stamps_s) < 2:
        return None
    deltas = [b - a for a, b in zip(stamps_s, stamps_s[1:])]
    n = len(deltas)
    mean = sum(deltas) / n
    if mean <= 0:
        return None
    std = math.sqrt(sum((d - mean) ** 2 for d in deltas) / n)
    return 1.0 / mean, min(deltas), max(deltas), std, n + 1


def format_hz(stats) -> str:
    rate, lo, hi, std, window = stats
    return f"average rate: {rate:.3f}\n\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {std:.5f}s window: {window}"


def _topic_hz(node, args) -> int:
    found = _published(node, args)
    if found is None:
        return 1
    topic, _, cls = found
    stamps: list[float] = []
    node.create_subscription(cls, topic, lambda _m: stamps.append(time.monotonic()),
                             _qos_for(node, topic, live=True), raw=True)
    start = time.monotonic()
    next_print, printed_n = start + 1.0, 0
    while args.duration <= 0 or time.monotonic() - start < args.duration:
        node.executor_.spin_once(timeout_sec=0.05)
        if len(stamps) > args.window:
            del stamps[: len(stamps) - args.window]
        if time.monotonic() >= next_print:
            next_print += 1.0
            stats = hz_stats(stamps)
            if stats and len(stamps) != printed_n:
                print(format_hz(stats), flush=True)
                printed_n = len(stamps)
            elif not stamps:
                print("no new messages", flush=True)
    return 0


# -- node --------------------------------------------------------------------------------
def _nodes(node, include_hidden: bool) -> list[str]:
    out = set()
    for name, ns in node.get_node_names_and_namespaces():
        full = (ns.rstrip("/") + "/" + name) if ns else "/" + name
        if include_hidden or not topics.hidden(full):
            out.add(full)
    return sorted(out)


def node_main(argv: list[str] | None = None) -> int:
    """list the nodes of the graph"""
    ap = argparse.ArgumentParser(prog="engine-mpc node", description="Nodes of the graph "
                                 "(as `ros2 node`)")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    lst = sub.add_parser("list", help="node names")
    lst.add_argument("-a", "--all", action="store_true", help="hidden nodes too")
    lst.add_argument("-c", "--count-nodes", action="store_true")
    lst.add_argument("--timeout", type=float, default=8.0, help="discovery wait (s)")
    args = ap.parse_args(argv)
    with graph_node() as node:
        names = wait_stable(node, lambda: _nodes(node, args.all), args.timeout)
        if args.count_nodes:
            print(len(names))
        else:
            for n in names:
                print(n)
    return 0


# -- param -------------------------------------------------------------------------------
_TYPE_TEXT = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:",
              4: "String value is:", 5: "Byte values are:", 6: "Boolean values are:",
              7: "Integer values are:", 8: "Double values are:", 9: "String values are:"}


def _call(node, srv_type, name: str, request, timeout: float):
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=timeout):
        return None
    future = client.call_async(request)
    deadline = time.monotonic() + timeout
    while not future.done() and time.monotonic() < deadline:
        node.executor_.spin_once(timeout_sec=0.05)
    return future.result() if future.done() else None


def param_main(argv: list[str] | None = None) -> int:
    """list, get and set node parameters"""
    ap = argparse.ArgumentParser(prog="engine-mpc param", description="Node parameters over the "
                                 "standard parameter services (as `ros2 param`)")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    lst = sub.add_parser("list", help="parameter names of a node")
    lst.add_argument("node")
    get = sub.add_parser("get", help="value of a parameter")
    get.add_argument("node")
    get.add_argument("name")
    get.add_argument("--hide-type", action="store_true", help="print the value only")
    st = sub.add_parser("set", help="set a parameter (VALUE as YAML: 1.5, true, [a, b], text)")
    st.add_argument("node")
    st.add_argument("name")
    st.add_argument("value")
    for p in (lst, get, st):
        p.add_argument("--timeout", type=float, default=5.0, help="wait this long for the node")
    args = ap.parse_args(argv)
    target = args.node if args.node.startswith("/") else "/" + args.node
    with graph_node() as node:
        return {"list": _param_list, "get": _param_get, "set": _param_set}[args.verb](
            node, target, args)
    return 0


def _param_list(node, target, args) -> int:
    res = _call(node, ListParameters, f"{target}/list_parameters", ListParameters.Request(),
                args.timeout)
    if res is None:
        print(f"Node not found: {target}", file=sys.stderr)
        return 1
    for name in sorted(res.result.names):
        print(f"  {name}")
    return 0


def _param_get(node, target, args) -> int:
    res = _call(node, GetParameters, f"{target}/get_parameters",
                GetParameters.Request(names=[args.name]), args.timeout)
    if res is None:
        print(f"Node not found: {target}", file=sys.stderr)
        return 1
    if not res.values or res.values[0].type == 0:
        print("Parameter not set.", file=sys.stderr)
        return 1
    pv = res.values[0]
    value = parameter_value_to_python(pv)
    if hasattr(value, "tolist"):
        value = value.tolist()
    value = list(value) if isinstance(value, (tuple, list)) or pv.type >= 5 else value
    print(value if args.hide_type else f"{_TYPE_TEXT.get(pv.type, 'Value is:')} {value}")
    return 0


def _param_set(node, target, args) -> int:
    try:
        value = yaml.safe_load(args.value) if args.value.strip() else ""
    except yaml.YAMLError:
        value = args.value
    try:
        param = Parameter(args.name, value=value)
    except TypeError as exc:
        print(f"error: value '{args.value}' cannot be a parameter: {exc}", file=sys.stderr)
        return 2
    res = _call(node, SetParameters, f"{target}/set_parameters",
                SetParameters.Request(parameters=[param.to_parameter_msg()]), args.timeout)
    if res is None:
        print(f"Node not found: {target}", file=sys.stderr)
        return 1
    r = res.results[0]
    if r.successful:
        print("Set parameter successful")
        return 0
    print(f"Setting parameter failed: {r.reason}", file=sys.stderr)
    return 1
