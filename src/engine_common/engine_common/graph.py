"""rclpy side of the lockstep protocol: readiness handshake, end-of-run, and a node `main`."""
from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message

from engine_interfaces.msg import NodeReady, RunStatus
from rosgraph_msgs.msg import Clock as ClockMsg

from . import dds, exitguard, qos, topics
from .lockstep import LogBudget


_STEADY = Clock(clock_type=ClockType.STEADY_TIME)


def steady_timer(node: Node, period_s: float, callback):
    """A wall-clock timer: with use_sim_time a ROS-time timer stops with /clock (before the
    run starts, and after it ends)."""
    return node.create_timer(period_s, callback, clock=_STEADY)


def publish_clock(pub, stamp) -> None:
    """/clock (rosgraph_msgs/Clock) at `stamp`, only while something subscribes to it: no node
    of the graph runs on sim time, and a message nobody reads still costs its publisher a
    serialisation and every matched reader a wake-up, each cycle. A tool that sets
    use_sim_time (or a recorder asked for /clock) subscribes, and then gets it."""
    if pub.get_subscription_count():
        msg = ClockMsg()
        msg.clock = stamp
        pub.publish(msg)


class Alarm:
    """A one-shot wall-clock alarm on one re-armed rclpy timer: `at(t)` calls `callback()` once
    at monotonic time `t` (or as soon after as the executor gets to it); `at` again moves it.
    A deadline is waited for, not polled: a 2 ms polling timer costs a Python node a large part
    of a core, which a small machine cannot spare in real time."""

    def __init__(self, node: Node, callback):
        self._callback = callback
        self._timer = steady_timer(node, 1.0, self._fire)
        self._timer.cancel()
        self.when: float | None = None

    def at(self, t: float) -> None:
        self.when = t
        self._timer.timer_period_ns = max(int((t - time.monotonic()) * 1e9), 100_000)
        self._timer.reset()

    def cancel(self) -> None:
        self.when = None
        self._timer.cancel()

    def _fire(self) -> None:
        self._timer.cancel()
        self.when = None
        self._callback()


class ReadyAnnouncer:
    """Announces this node on the latched /lockstep/ready topic once it sees the publishers it needs.

    `needs` are topic names whose publishers must be discovered first (docs/design.md, "Lockstep protocol", start-up).
    """

    def __init__(self, node: Node, role: str, needs: Iterable[str], period_s: float = 0.1):
        self.node, self.role, self.needs = node, role, list(needs)
        self.ready = False
        self._pub = node.create_publisher(NodeReady, topics.READY, qos.LATCHED)
        self._last_waiting: list[str] | None = None
        self._timer = steady_timer(node, period_s, self._check)
        self._check()

    def _check(self) -> None:
        waiting = [t for t in self.needs if self.node.count_publishers(t) == 0]
        if waiting == self._last_waiting:
            return
        self._last_waiting = waiting
        self.ready = not waiting
        msg = NodeReady(node=self.node.get_fully_qualified_name(), role=self.role,
                        ready=self.ready, waiting_for=waiting)
        self._pub.publish(msg)
        if self.ready:
            self._timer.cancel()


class ReadinessMonitor:
    """Collects the latched readiness announcements of the graph."""

    def __init__(self, node: Node):
        self.ready: dict[str, bool] = {}
        self.roles: dict[str, str] = {}
        node.create_subscription(NodeReady, topics.READY, self._on_ready, qos.LATCHED_SUB)

    def _on_ready(self, msg: NodeReady) -> None:
        self.ready[msg.node] = msg.ready
        self.roles[msg.node] = msg.role


class RunDoneWatcher:
    """Calls `on_done(status)` once the plant's latched run status says the run is over, or
    `on_plant_gone()` (if given) once every publisher of the run status, seen before, has left
    without this node hearing a final one."""

    def __init__(self, node: Node, on_done: Callable[[RunStatus], None],
                 on_plant_gone: Callable[[], None] | None = None):
        self._node, self._on_done, self.status = node, on_done, None
        node.create_subscription(RunStatus, topics.RUN_STATUS, self._on_status, qos.LATCHED)
        self._on_plant_gone, self._plant_seen = on_plant_gone, False
        if on_plant_gone is not None:
            # a check of the graph twice a second: a reliable final status can still be lost
            # to a reader that did not acknowledge it before the plant (which waits 1 s at
            # most) went, and a node that never hears it would run on after the run (seen once
            # in CI: the supervisor of a 200-cycle ECU run still up 15 s after its end)
            self._timer = steady_timer(node, 0.5, self._check_plant)

    def _on_status(self, msg: RunStatus) -> None:
        if msg.done and self.status is None:
            self.status = msg
            self._on_done(msg)

    def _check_plant(self) -> None:
        if self.status is not None:
            self._timer.cancel()
        elif self._node.count_publishers(topics.RUN_STATUS):
            self._plant_seen = True
        elif self._plant_seen:
            self._timer.cancel()
            self._on_plant_gone()


class GraphNode(Node):
    """A node that can end its own spin with an exit code (end of run, start-up abort)."""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.exit_code: int | None = None
        self.leave_by: tuple[float, int] | None = None    # `leave`: (when at the latest, code)
        self.malformed: dict[str, int] = {}        # topic -> messages that did not decode
        self._malformed_log: dict[str, LogBudget] = {}

    def create_checked_subscription(self, msg_type, topic: str, callback, qos_profile,
                                    on_malformed: Callable[[str, str], None] | None = None,
                                    **kwargs):
        """A subscription that takes the bytes and decodes them itself. Malformed bytes on the
        wire (CDR that does not decode as `msg_type`) are dropped inside Fast DDS' take without
        a word to the node; here each one is counted in `malformed[topic]`, logged (the first
        10, then every 100th) and passed to `on_malformed(topic, error)`. The decode costs
        1.00-1.12x rclpy's own take per message (bench/bench_checked_take.py, BENCHMARKS.md)."""
        def take(data: bytes) -> None:
            try:
                msg = deserialize_message(data, msg_type)
            except Exception as exc:  # noqa: BLE001 (rclpy raises RMWError or a TypeError)
                self._on_malformed(topic, f"{type(exc).__name__}: {str(exc).splitlines()[0]}",
                                   len(data), on_malformed)
                return
            callback(msg)
        return self.create_subscription(msg_type, topic, take, qos_profile, raw=True, **kwargs)

    def _on_malformed(self, topic: str, error: str, size: int, hook) -> None:
        n = self.malformed[topic] = self.malformed.get(topic, 0) + 1
        if self._malformed_log.setdefault(topic, LogBudget()).hit():
            self.get_logger().warn(f"malformed message on {topic} dropped ({size} bytes, {error}); "
                                   f"{n} so far")
        if hook is not None:
            hook(topic, error)

    def finish(self, code: int = 0) -> None:
        if self.exit_code is None:
            self.exit_code = code

    def interrupted(self, executor) -> None:
        """Ctrl-C or SIGTERM: the context is still up, so a node can say so on its topics
        (and spin `executor` briefly to send it) before it is destroyed."""

    def leave(self, code: int = 0, within_s: float = 0.5) -> None:
        """Finish with `code` once every reader has acknowledged everything this node published,
        or after `within_s` at most (a reader that is stalled or gone never acknowledges). A
        reliable sample lost on its way is repaired only while its writer lives, so a node must
        not go sooner; and waiting a fixed time longer cost every run of the graph (the main job,
        each test) a second at its end."""
        deadline = time.monotonic() + within_s
        zero = Duration(nanoseconds=0)
        # run_node's loop ends the node here should this timer never fire (a fixed-command node
        # was once still up 15 s after its run, with the final status heard by its neighbours;
        # a timer made inside a callback is the one part of its way out not otherwise bounded)
        self.leave_by = (deadline + LEAVE_GRACE_S, code)

        def check() -> None:
            if time.monotonic() >= deadline or all(p.wait_for_all_acked(zero)
                                                   for p in self.publishers):
                timer.cancel()
                self.finish(code)
        timer = steady_timer(self, 0.01, check)

    def exit_when_run_done(self, linger_s: float = 0.5) -> RunDoneWatcher:
        """Leave the graph once the plant reports the end of the run and what this node sent
        has reached its readers (`linger_s` at most)."""
        def done(_status: RunStatus) -> None:
            self.leave(0, linger_s)

        def plant_gone() -> None:
            self.get_logger().warn("the plant left the graph and its final run status was not "
                                   "heard: leaving")
            self.leave(0, linger_s)
        return RunDoneWatcher(self, done, plant_gone)


@dataclass(frozen=True)
class Param:
    """A node parameter: declared with a descriptor (so `-p` and `--params-file` are validated)
    and listed by `--help`. Read-only unless `live`: a value read once at start-up must not
    answer a run-time `param set` with success and change nothing; a live one takes effect
    (the dict `declare_params` returns follows it, and a node may validate it first)."""

    name: str
    default: object
    description: str
    range: tuple[float, float] | None = None
    read_only: bool = False   # kept for clarity at call sites: read-only is the default
    live: bool = False

    @property
    def fixed(self) -> bool:
        return self.read_only or not self.live


def declare_params(node: Node, specs: Sequence[Param]) -> dict[str, object]:
    """Declare `specs` on `node`; the returned dict holds their values and follows successful
    run-time changes of the live ones."""
    values = {}
    live = {s.name for s in specs if not s.fixed}
    if live:
        node.add_post_set_parameters_callback(
            lambda params: values.update({q.name: q.value for q in params if q.name in live}))
    for spec in specs:
        desc = ParameterDescriptor(description=spec.description, read_only=spec.fixed)
        if spec.range is not None:
            lo, hi = spec.range
            if isinstance(spec.default, int) and not isinstance(spec.default, bool):
                desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
            else:
                desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                                to_value=float(hi), step=0.0)]
        if isinstance(spec.default, list) and not spec.default:
            # an empty list has no type of its own: declare it as a string array
            node.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY, desc)
            try:
                values[spec.name] = list(node.get_parameter(spec.name).value or [])
            except ParameterUninitializedException:
                values[spec.name] = []
        else:
            values[spec.name] = node.declare_parameter(spec.name, spec.default, desc).value
    return values


def help_text(prog: str, description: str, specs: Sequence[Param]) -> str:
    lines = [f"usage: {prog} [--ros-args -p NAME:=VALUE ... | --params-file FILE]", "",
             description, "", "parameters:"]
    width = max((len(s.name) for s in specs), default=0)
    for s in specs:
        extra = f" [{s.range[0]:g} .. {s.range[1]:g}]" if s.range else ""
        extra += "" if s.fixed else " (live: param set takes effect)"
        lines.append(f"  {s.name:<{width}}  {s.description} (default: {s.default!r}){extra}")
    return "\n".join(lines)


class StopSignal:
    """A node process's SIGINT and SIGTERM handler. Outside the spin loop (start-up, a long
    construction) a signal raises KeyboardInterrupt at once; while the loop spins, it is only
    noted (`pending`), and the loop ends at its next turn, within the spin timeout. An exception
    raised by a Python signal handler while the executor's C++ code was calling back into
    Python came out of `spin_once` as pybind11's RuntimeError ("Unable to convert call
    argument '0' to Python object") instead of KeyboardInterrupt: the plant then died without
    saying why its run stopped (in 3 of 22 Ctrl-C'd launches)."""

    def __init__(self):
        self.deferred = False     # inside the spin loop: note, do not raise
        self.pending = False

    def __call__(self, signum=None, frame=None) -> None:
        if self.deferred:
            self.pending = True
            return
        raise KeyboardInterrupt


#: ENGINE_MPC_EXECUTOR picks the executor of every node that does not need a particular one
EXECUTOR_ENV = "ENGINE_MPC_EXECUTOR"
EXECUTORS = {"events": EventsExecutor, "single": SingleThreadedExecutor}


def default_executor() -> Callable[[], object]:
    """rclpy's events executor, unless ENGINE_MPC_EXECUTOR=single asks for rclpy's default.

    The events executor serves a message for a fraction of the single-threaded executor's CPU,
    which rebuilds its wait set in Python on every wake (BENCHMARKS.md, "Graph"). It runs
    callbacks in the order their events arrived (one queue: timers, subscriptions, services),
    which is all the nodes rely on. It delivers no message info: a node that needs it (the
    recorder's publish times) asks for the single-threaded executor."""
    name = os.environ.get(EXECUTOR_ENV, "events") or "events"
    if name not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={name!r}: expected one of {', '.join(EXECUTORS)}")
    return EXECUTORS[name]


TEARDOWN_S = exitguard.TEARDOWN_S   # a node's teardown takes milliseconds; past this it is hung
LEAVE_GRACE_S = 0.5  # past `leave`'s own bound: its timer did not fire


def run_node(factory: Callable[[], GraphNode], args: list[str] | None = None, *,
             prog: str = "", description: str = "", params: Sequence[Param] = (),
             executor_class: Callable[[], object] | None = None) -> int:
    """`main` of every node: --help, init, spin until the node finishes or Ctrl-C, clean shutdown.
    executor_class: makes the node's executor (default: `default_executor()`)."""
    argv = list(sys.argv if args is None else args)
    user = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in user or "--help" in user:
        print(help_text(prog or argv[0], description, params))
        return 0
    # rclpy's own handler would shut the context down at once; ours lets a node still publish
    # why it stops (the plant's aborted run status). SIGTERM (a launch's second step) alike.
    dds.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)   # profile: dds.py
    stop = StopSignal()
    signal.signal(signal.SIGTERM, stop)
    # Python leaves SIGINT ignored in a process started so (a background job's child), where
    # rclpy's handler used to catch it anyway
    signal.signal(signal.SIGINT, stop)
    node = executor = None
    code = 1   # an error no branch below handles: it propagates after the teardown
    try:
        executor = (executor_class or default_executor())()
        node = factory()
        executor.add_node(node)
        stop.deferred = True
        while rclpy.ok() and node.exit_code is None and not stop.pending:
            executor.spin_once(timeout_sec=0.1)
            late = node.leave_by
            if late is not None and node.exit_code is None and time.monotonic() >= late[0]:
                node.get_logger().warn("its leave timer did not fire: leaving")
                node.finish(late[1])
        stop.deferred = False
        if stop.pending:
            raise KeyboardInterrupt
        code = node.exit_code or 0
    except KeyboardInterrupt:
        if node is not None and executor is not None and rclpy.ok():
            # a second Ctrl-C, or the SIGTERM that follows, must not cut it short
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            try:
                node.interrupted(executor)
            except Exception as exc:   # noqa: BLE001 (the process is stopping either way)
                print(f"error while stopping: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 0 if node is None or node.exit_code is None else node.exit_code
    except ExternalShutdownException:
        code = 0 if node is None or node.exit_code is None else node.exit_code
    except ParameterException as exc:   # out of range / wrong type: refuse with the reason
        print(f"error: parameter refused: {exc}", file=sys.stderr)
        code = 2
    except ValueError as exc:            # a core refusing its configuration
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    finally:
        stop.deferred = False    # a hang in the teardown below can still be interrupted
        # Fast DDS 2.14 deadlocks, rarely, in a participant's or a reader's destruction against
        # a discovery callback of a peer leaving at that moment (engine_common.exitguard): a
        # recorder hung so after it had closed its bag, a replayer whose work was done spun 12
        # minutes. Past TEARDOWN_S the process leaves with the code it had decided on, every
        # thread's traceback on stderr.
        who = node.get_name() if node is not None else (prog or Path(argv[0]).name)
        with exitguard.bounded(TEARDOWN_S, code, f"node '{who}'"):
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return code


def close_participant(what: str, node, context, executor=None, code: int = 1) -> None:
    """A tool's own participant (a collector, a command's node, a probe): its executor, node and
    context torn down under run_node's bound; a hang leaves the process with `code`, saying that
    `what` hung (engine_common.exitguard)."""
    with exitguard.bounded(TEARDOWN_S, code, what):
        if executor is not None:
            executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
