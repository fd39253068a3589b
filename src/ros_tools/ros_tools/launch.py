"""`engine-mpc launch`: run a graph described in the ROS 2 launch YAML format, one process per node.

Implements the subset of `ros2 launch` YAML our graphs use, so that the same file runs under a full
ROS 2 install: `arg` {name, default, description, choice}, `let` {name, value}, `node` {pkg, exec, name,
namespace, param [{name, value} | {from: FILE}], remap [{from, to}], env [{name, value}], args,
output, on_exit, respawn, respawn_delay, if, unless}, `include` {file, arg [{name, value}], if,
unless}; substitutions $(var N), $(env N [DEFAULT]), $(dirname), $(find-pkg-share P),
$(eval EXPR [MODULES]) (as ros2 launch: Python, with the comma-separated MODULES imported under
their names; math's names by default).

An included file sees the launch configurations of the file that includes it and the args its
`include` gives, which it alone sees; its own `arg` defaults apply where neither sets the name.

As with `ros2 launch`, a node with `on_exit: shutdown` ends the launch when it exits (the plant,
at the end of the run); another node's death does not: it is reported, and the node is restarted
after `respawn_delay` seconds where it says `respawn: true`. The exit code is non-zero when the
run ended with misses, when a shutdown node failed, or when a node died and was not respawned,
naming it. Each launch gets its own command key (engine_common.auth; kept if the environment
already has one) for the nodes whose `env` passes it on.
"""
from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
import yaml

from engine_interfaces.msg import RunStatus

from engine_common import auth, dds, exitguard, outcome, qos, topics
from engine_common.ament import PackageNotFound, package_share
from engine_common.procgraph import NodeSpec, ProcessGraph, resolve_executable

NODE_KEYS = {"pkg", "exec", "name", "namespace", "param", "remap", "args", "output", "on_exit",
             "if", "unless", "ros_args", "respawn", "respawn_delay", "env", "launch-prefix"}


class LaunchError(Exception):
    """A launch file refused, with file:line and the reason."""


@dataclass
class LaunchNode:
    spec: NodeSpec
    package: str
    shutdown_on_exit: bool = False
    line: int = 0


@dataclass
class LaunchDescription:
    path: Path
    args: dict[str, str] = field(default_factory=dict)
    nodes: list[LaunchNode] = field(default_factory=list)


class _Ctx:
    def __init__(self, path: Path, given: dict[str, str], depth: int = 0):
        self.path, self.given, self.vars, self.depth = path, dict(given), {}, depth

    def where(self, node) -> str:
        return f"{self.path}:{node.start_mark.line + 1}"

    def fail(self, node, reason: str):
        raise LaunchError(f"{self.where(node)}: {reason}")

    def subst(self, text: str, node) -> str:
        def one(m: re.Match) -> str:
            parts = m.group(1).split(None, 1)
            if not parts:
                self.fail(node, "empty substitution $()")
            kind, rest = parts[0], (parts[1] if len(parts) > 1 else "").strip()
            if kind == "var":
                if rest not in self.vars:
                    self.fail(node, f"undefined launch argument '{rest}' in $(var {rest})")
                return self.vars[rest]
            if kind == "env":
                name, _, default = rest.partition(" ")
                value = os.environ.get(name)
                if value is None:
                    if not default:
                        self.fail(node, f"environment variable '{name}' is not set")
                    return _unquote(default.strip())
                return value
            if kind == "dirname":
                return str(self.path.parent.resolve())
            if kind == "find-pkg-share":
                try:
                    return str(package_share(rest))
                except PackageNotFound:
                    self.fail(node, f"package '{rest}' not found for $(find-pkg-share)")
            if kind == "eval":
                expr, modules = _eval_parts(rest)
                try:
                    # ros2 launch's PythonExpression: the modules by their names, math's names
                    # bare; a launch file is code its user runs, as a .launch.py is
                    names: dict = {}
                    for m in (importlib.import_module(n) for n in modules):
                        if m.__name__ == "math":
                            names.update(vars(m))
                        names[m.__name__] = m
                    return str(eval(expr, {}, names))   # noqa: S307
                except Exception as exc:
                    self.fail(node, f"cannot evaluate $(eval {rest}): {exc}")
            self.fail(node, f"unsupported substitution $({kind} ...)")
        # innermost first: the last "$(" has no substitution nested in it
        while True:
            start = text.rfind("$(")
            if start < 0:
                return text
            end = _closing(text, start + 2)
            if end < 0:
                self.fail(node, f"unterminated substitution in '{text}'")
            m = re.match(r"\$\((.*)\)", text[start:end + 1], re.S)
            text = text[:start] + one(m) + text[end + 1:]

    def scalar(self, node, what: str) -> str:
        if not isinstance(node, yaml.ScalarNode):
            self.fail(node, f"{what} must be a single value")
        return self.subst(node.value, node)

    def value(self, node):
        """A parameter value: YAML-typed, substitutions first (then typed as YAML, as launch_ros
        does), lists element by element."""
        if isinstance(node, yaml.SequenceNode):
            return [self.value(n) for n in node.value]
        if isinstance(node, yaml.MappingNode):
            self.fail(node, "a parameter value cannot be a mapping (use a params file)")
        if "$(" in node.value:
            text = self.subst(node.value, node)
            try:
                return yaml.safe_load(text) if text.strip() else text
            except yaml.YAMLError:
                return text
        return yaml.safe_load(yaml.serialize(node)) if node.value != "" else ""

    def truthy(self, node, what: str) -> bool:
        v = self.scalar(node, what).strip().lower()
        if v in ("true", "1"):
            return True
        if v in ("false", "0"):
            return False
        self.fail(node, f"condition '{what}' must be true/false/1/0, got '{v}'")


def _closing(text: str, i: int) -> int:
    """Index of the ')' closing a substitution whose body starts at i (quotes and nested
    parentheses of an eval expression skipped)."""
    depth, quote = 0, ""
    for j in range(i, len(text)):
        c = text[j]
        if quote:
            if c == quote:
                quote = ""
        elif c in "'\"":
            quote = c
        elif c == "(":
            depth += 1
        elif c == ")":
            if depth == 0:
                return j
            depth -= 1
    return -1


def _eval_parts(rest: str) -> tuple[str, list[str]]:
    """$(eval EXPR [MODULES]): the expression (quoted, or the whole text) and the modules."""
    rest = rest.strip()
    if rest[:1] in ("'", '"'):
        end = rest.find(rest[0], 1)
        if end > 0:
            tail = rest[end + 1:].strip()
            return rest[1:end], [m.strip() for m in _unquote(tail).split(",") if m.strip()] \
                if tail else ["math"]
    return _unquote(rest), ["math"]


def _unquote(s: str) -> str:
    s = s.strip()
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
        return s[1:-1]
    return s


def _mapping(ctx: _Ctx, node, what: str) -> dict:
    if not isinstance(node, yaml.MappingNode):
        ctx.fail(node, f"{what} must be a mapping")
    out = {}
    for k, v in node.value:
        if not isinstance(k, yaml.ScalarNode):
            ctx.fail(k, f"keys of {what} must be names")
        if k.value in out:
            ctx.fail(k, f"'{k.value}' given twice in {what}")
        out[k.value] = (k, v)
    return out


def load(path: str | Path, given: dict[str, str] | None = None) -> LaunchDescription:
    """Parse a launch YAML file into node specs; LaunchError with file:line on any problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LaunchError(f"{path}: cannot read the launch file: {exc.strerror}") from None
    root = _compose(path, text)
    ctx = _Ctx(path, given or {})
    desc = LaunchDescription(path)
    declared: list[str] = []
    _actions(ctx, root, desc, declared)
    unknown = sorted(set(ctx.given) - set(declared))
    if unknown:
        raise LaunchError(f"{path}: unknown launch argument(s) {', '.join(unknown)} "
                          f"(the file declares: {', '.join(dict.fromkeys(declared)) or 'none'})")
    return desc


MAX_INCLUDE_DEPTH = 10


def _compose(path: Path, text: str):
    """The YAML node tree of a launch file; LaunchError with file:line where it is no YAML."""
    try:
        return yaml.compose(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else 1
        raise LaunchError(f"{path}:{line}: not valid YAML: {exc.problem or exc.context}") from None


def _actions(ctx: _Ctx, root, desc: LaunchDescription, declared: list[str]) -> None:
    """The actions of one file into `desc` (an include's nodes at its place); `declared`
    collects the args every file declares."""
    path = ctx.path
    if root is None:
        raise LaunchError(f"{path}:1: empty launch file (expected 'launch:' with a list of actions)")
    top = _mapping(ctx, root, "the launch file")
    if set(top) != {"launch"}:
        ctx.fail(root, "a launch file holds one key, 'launch:', with a list of actions")
    actions = top["launch"][1]
    if not isinstance(actions, yaml.SequenceNode):
        ctx.fail(actions, "'launch:' must be a list of actions (- arg: ..., - node: ...)")
    for entry in actions.value:
        items = _mapping(ctx, entry, "an action")
        if len(items) != 1:
            ctx.fail(entry, f"an action has one key (arg, let, node, include), got "
                            f"{sorted(items)}")
        (kind, (knode, body)), = items.items()
        if kind == "arg":
            a = _mapping(ctx, body, "arg")
            for k, (kn, _) in a.items():
                if k not in ("name", "default", "description", "choice"):
                    ctx.fail(kn, f"unknown arg attribute '{k}'")
            if "name" not in a:
                ctx.fail(body, "arg needs a 'name'")
            name = a["name"][1].value
            declared.append(name)
            if name in ctx.given:
                ctx.vars[name] = ctx.given[name]
            elif name in ctx.vars:       # set by the file that includes this one
                pass
            elif "default" in a:
                ctx.vars[name] = ctx.scalar(a["default"][1], f"default of {name}")
            else:
                ctx.fail(body, f"launch argument '{name}' has no default: give {name}:=VALUE")
            if "choice" in a:   # as ros2 launch: `choice: [{value: A}, {value: B}]`
                choices = _choices(ctx, a["choice"][1])
                if ctx.vars[name] not in choices:
                    ctx.fail(body, f"launch argument '{name}': '{ctx.vars[name]}' is not valid; "
                                   f"valid options are: {', '.join(choices)}")
            desc.args[name] = ctx.vars[name]
        elif kind == "let":
            a = _mapping(ctx, body, "let")
            if set(a) != {"name", "value"}:
                ctx.fail(body, "let needs 'name' and 'value'")
            ctx.vars[a["name"][1].value] = ctx.scalar(a["value"][1], "let value")
        elif kind == "node":
            node = _node(ctx, body)
            if node is not None:
                if any(n.spec.name == node.spec.name and n.spec.namespace == node.spec.namespace
                       for n in desc.nodes):
                    ctx.fail(body, f"two nodes named '{node.spec.name}'")
                desc.nodes.append(node)
        elif kind == "include":
            _include(ctx, body, desc, declared)
        else:
            ctx.fail(knode, f"unknown action '{kind}' (engine-mpc launch supports arg, let, "
                            "node, include)")


def _include(ctx: _Ctx, body, desc: LaunchDescription, declared: list[str]) -> None:
    a = _mapping(ctx, body, "include")
    for k, (kn, _) in a.items():
        if k not in ("file", "arg", "if", "unless"):
            ctx.fail(kn, f"unknown include attribute '{k}'")
    if "if" in a and not ctx.truthy(a["if"][1], "if"):
        return
    if "unless" in a and ctx.truthy(a["unless"][1], "unless"):
        return
    if "file" not in a:
        ctx.fail(body, "include needs a 'file'")
    if ctx.depth >= MAX_INCLUDE_DEPTH:
        ctx.fail(body, f"includes nested deeper than {MAX_INCLUDE_DEPTH} (a file including itself?)")
    f = Path(ctx.scalar(a["file"][1], "include file"))
    if not f.is_absolute():
        f = ctx.path.parent / f
    try:
        text = f.read_text()
    except OSError as exc:
        ctx.fail(body, f"cannot read the included file '{f}': {exc.strerror}")
    root = _compose(f, text)
    own = _pairs(ctx, a["arg"][1], "include arg", "name", "value") if "arg" in a else {}
    # the include's own args win over the command line's, in the included file alone
    child = _Ctx(f, {k: v for k, v in ctx.given.items() if k not in own}, ctx.depth + 1)
    child.vars = dict(ctx.vars, **own)
    _actions(child, root, desc, declared)


def _node(ctx: _Ctx, body) -> LaunchNode | None:
    a = _mapping(ctx, body, "node")
    for k, (kn, _) in a.items():
        if k not in NODE_KEYS:
            ctx.fail(kn, f"unknown node attribute '{k}'")
    if "if" in a and not ctx.truthy(a["if"][1], "if"):
        return None
    if "unless" in a and ctx.truthy(a["unless"][1], "unless"):
        return None
    for need in ("pkg", "exec"):
        if need not in a:
            ctx.fail(body, f"node needs '{need}'")
    pkg = ctx.scalar(a["pkg"][1], "pkg")
    exe = ctx.scalar(a["exec"][1], "exec")
    name = ctx.scalar(a["name"][1], "name") if "name" in a else exe
    spec = NodeSpec(name=name, executable=exe, package=pkg)
    if "namespace" in a:
        spec.namespace = ctx.scalar(a["namespace"][1], "namespace")
    if "args" in a:
        spec.args = ctx.scalar(a["args"][1], "args").split()
    if "param" in a:
        plist = a["param"][1]
        if not isinstance(plist, yaml.SequenceNode):
            ctx.fail(plist, "param must be a list of {name, value} or {from: FILE}")
        for item in plist.value:
            p = _mapping(ctx, item, "a param entry")
            if set(p) == {"from"}:
                f = Path(ctx.scalar(p["from"][1], "param file"))
                if not f.is_absolute():
                    f = Path.cwd() / f
                if not f.exists():
                    ctx.fail(item, f"parameter file '{f}' does not exist")
                spec.params_files.append(str(f))
            elif set(p) == {"name", "value"}:
                spec.params[ctx.scalar(p["name"][1], "param name")] = ctx.value(p["value"][1])
            else:
                ctx.fail(item, "a param entry is {name: N, value: V} or {from: FILE}")
    if "remap" in a:
        spec.remaps.update(_pairs(ctx, a["remap"][1], "remap", "from", "to"))
    if "env" in a:
        spec.env.update(_pairs(ctx, a["env"][1], "env", "name", "value"))
    if "respawn" in a:
        spec.respawn = ctx.truthy(a["respawn"][1], "respawn")
    if "respawn_delay" in a:
        text = ctx.scalar(a["respawn_delay"][1], "respawn_delay")
        try:
            spec.respawn_delay = float(text)
        except ValueError:
            ctx.fail(a["respawn_delay"][1], f"respawn_delay must be seconds, got '{text}'")
        if spec.respawn_delay < 0:
            ctx.fail(a["respawn_delay"][1], "respawn_delay must be >= 0")
    on_exit = ctx.scalar(a["on_exit"][1], "on_exit") if "on_exit" in a else ""
    if on_exit not in ("", "shutdown"):
        ctx.fail(a["on_exit"][1], f"on_exit supports 'shutdown', got '{on_exit}'")
    return LaunchNode(spec, pkg, on_exit == "shutdown", body.start_mark.line + 1)


def _pairs(ctx: _Ctx, node, what: str, key: str, value: str) -> dict[str, str]:
    """A list of {key: K, value: V} entries (remap {from, to}, env {name, value}) as a dict."""
    if not isinstance(node, yaml.SequenceNode):
        ctx.fail(node, f"{what} must be a list of {{{key}, {value}}}")
    out = {}
    for item in node.value:
        e = _mapping(ctx, item, f"a {what} entry")
        if set(e) != {key, value}:
            ctx.fail(item, f"a {what} entry is {{{key}: A, {value}: B}}")
        out[ctx.scalar(e[key][1], f"{what} {key}")] = ctx.scalar(e[value][1], f"{what} {value}")
    return out


def from_specs(specs: list[NodeSpec], origin: str | Path,
               shutdown_on: tuple[str, ...] = ("engine_sim_node",)) -> LaunchDescription:
    """A description of nodes built in code (engine_common.loopgraph), supervised as a launch
    file's: the graph ends when a node of `shutdown_on` (the plant) exits."""
    return LaunchDescription(Path(origin), nodes=[
        LaunchNode(s, s.package, s.name in shutdown_on) for s in specs])


def parse_set(item: str, nodes) -> tuple[str, str, object]:
    """--set NODE.PARAM=VALUE (VALUE as YAML; text where it is not) -> (node, param, value),
    the node one of `nodes` (names)."""
    target, eq, value = item.partition("=")
    node, dot, param = target.partition(".")
    if not eq or not dot or not node or not param:
        raise LaunchError(f"bad --set '{item}': use NODE.PARAM=VALUE")
    if node not in nodes:
        raise LaunchError(f"--set {item}: no node '{node}' in the graph "
                          f"(nodes: {', '.join(nodes)})")
    try:
        return node, param, yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError:
        return node, param, value


def select_nodes(desc: LaunchDescription, only: list[str], without: list[str]) -> None:
    """Keep the nodes named in `only` (all when empty), less those in `without`."""
    names = [n.spec.name for n in desc.nodes]
    unknown = [n for n in only + without if n not in names]
    if unknown:
        raise LaunchError(f"no node(s) {', '.join(unknown)} in {desc.path} (nodes: "
                          f"{', '.join(names)})")
    desc.nodes = [n for n in desc.nodes if (not only or n.spec.name in only)
                  and n.spec.name not in without]
    if not desc.nodes:
        raise LaunchError("--only/--without left no node to start")


def _choices(ctx, node) -> list[str]:
    if not isinstance(node, yaml.SequenceNode):
        ctx.fail(node, "choice must be a list of {value: V}")
    out = []
    for item in node.value:
        m = _mapping(ctx, item, "a choice")
        if set(m) != {"value"}:
            ctx.fail(item, "a choice is {value: V}")
        out.append(ctx.scalar(m["value"][1], "choice value"))
    return out


def apply_overrides(desc: LaunchDescription, sets: list[str]) -> None:
    names = {n.spec.name: n for n in desc.nodes}
    for item in sets:
        node, param, value = parse_set(item, list(names))
        names[node].spec.params[param] = value


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class RunStatusWatch:
    """The launcher's ear on the plant's latched /engine/run_status (end of run: a run with
    misses ends the launch non-zero). A hidden node in its own context; `poll()` spins it.

    One per process and domain (`for_domain`), kept for every launch of the process and torn
    down once, at its end (engine_common.exitguard.close_all): each participant a process makes
    and destroys is one more chance of Fast DDS' rare teardown deadlock, and one more round of
    discovery for every node of the graph. `follow` lends it to a caller for one launch (the
    run's progress line reads the supervisor's status through it)."""

    def __init__(self, domain_id: int | None):
        self.status = None
        self._taken = 0
        self._follow: dict[str, object] = {}    # topic -> the callback of this launch, or None
        self.context = Context()
        kwargs = {} if domain_id is None else {"domain_id": domain_id}
        dds.init(args=[], context=self.context, **kwargs)   # the project's profile (dds.py)
        self.node = rclpy.create_node(f"_launch_{os.getpid()}", context=self.context,
                                      start_parameter_services=False)
        self.node.create_subscription(RunStatus, topics.RUN_STATUS, self._on_status, qos.LATCHED)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    @classmethod
    def for_domain(cls, domain_id: int | None) -> "RunStatusWatch":
        watch = _WATCHES.get(domain_id)
        if watch is None:
            watch = _WATCHES[domain_id] = cls(domain_id)
            exitguard.register(f"the launcher's watch of domain {domain_id}", watch.close)
        return watch

    def unfollow(self) -> None:
        self._follow = dict.fromkeys(self._follow)

    def begin(self) -> None:
        """A new launch: take what an earlier one left queued (its run status among it), forget
        it, and follow nothing."""
        self.unfollow()
        for _ in range(1000):
            taken = self._taken
            self.executor.spin_once(timeout_sec=0.0)
            if self._taken == taken:
                break
        self.status = None

    def follow(self, topic: str, msg_type, callback) -> None:
        """Hand `topic`'s messages to `callback` until the next `begin` (one subscription per
        topic, made on first use)."""
        if topic not in self._follow:
            self.node.create_subscription(msg_type, topic, lambda m, t=topic: self._on(t, m),
                                          qos.LOCKSTEP)
        self._follow[topic] = callback

    def _on(self, topic: str, msg) -> None:
        self._taken += 1
        cb = self._follow.get(topic)
        if cb is not None:
            cb(msg)

    def _on_status(self, msg) -> None:
        self._taken += 1
        if msg.done and self.status is None:
            self.status = msg

    def poll(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def close(self) -> None:
        if self.context is None:
            return
        _WATCHES.pop(next((d for d, w in _WATCHES.items() if w is self), None), None)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.context = None


_WATCHES: dict[int | None, RunStatusWatch] = {}


def run(desc: LaunchDescription, domain_id: int | None, grace_s: float = 10.0,
        out=sys.stdout, fail_fast: bool = False, follow: dict | None = None) -> int:
    """Supervise the graph; returns the launch's exit code (0: every node ended cleanly).
    fail_fast: a node that dies (and is not respawned) stops the whole graph, as if it had
    `on_exit: shutdown` (a tool's graph that is useless without any one of its nodes).
    follow: {topic: (message type, callback)} the launcher's watch hands on during the launch."""
    for n in desc.nodes:
        try:
            resolve_executable(n.spec.executable, n.package)
        except FileNotFoundError:
            print(f"engine-mpc launch: error: node '{n.spec.name}' failed to start: executable "
                  f"'{n.spec.executable}' of package '{n.package}' not found "
                  f"({desc.path}:{n.line})", file=sys.stderr)
            return 1
    graph = ProcessGraph([n.spec for n in desc.nodes], domain_id, env=dict(os.environ), echo=out)
    shutdown_on = {n.spec.name for n in desc.nodes if n.shutdown_on_exit}
    respawn = {n.spec.name: n.spec.respawn_delay for n in desc.nodes if n.spec.respawn}
    say = lambda msg: print(f"[launch] {msg}", file=out, flush=True)   # noqa: E731
    failed: list[str] = []      # what makes the exit code non-zero
    restarted: dict[str, int] = {}
    pending: dict[str, float] = {}   # node -> when to restart it
    reported: set[str] = set()
    shutdown_deadline: float | None = None

    def interrupt(*_):
        raise KeyboardInterrupt
    old_term = signal.signal(signal.SIGTERM, interrupt)
    old_int = signal.getsignal(signal.SIGINT)
    watch = _WATCHES.get(domain_id)
    try:
        if watch is not None:
            watch.begin()      # inside: the signal handlers are restored whatever it raises
        # Ctrl-C stops the graph (the watch's rclpy.init, in a context of its own, installs no
        # handler of rclpy's over this one)
        signal.signal(signal.SIGINT, interrupt)
        graph.start()
        say(f"started {len(desc.nodes)} node(s): {', '.join(n.spec.name for n in desc.nodes)}")
        # the process's first watch of the domain is made while the nodes start (their imports
        # take a second), not before them; the run status is latched, so a late watch misses
        # none of it
        if watch is None:
            try:
                watch = RunStatusWatch.for_domain(domain_id)
                watch.begin()
            except Exception as exc:   # no middleware: supervise the processes only
                say(f"not watching /engine/run_status ({exc})")
        for topic, (msg_type, callback) in (follow or {}).items():
            if watch is not None:
                watch.follow(topic, msg_type, callback)
        stop_now = False
        while True:
            now = time.monotonic()
            codes = graph.poll()
            for name, code in codes.items():
                if code is None or name in reported:
                    continue
                reported.add(name)
                if code != 0:
                    after = now - graph.started[name]
                    what = f"{_describe_exit(code)}, {after:.1f} s after start"
                    say(f"node '{name}' died: {_describe_exit(code)} ({after:.1f} s after start)")
                    if name in shutdown_on:
                        failed.append(f"node '{name}' died ({what})")
                        stop_now = True
                    elif name in respawn and shutdown_deadline is None:
                        pending[name] = now + respawn[name]
                        say(f"respawning '{name}' in {respawn[name]:g} s")
                    else:
                        failed.append(f"node '{name}' died ({what})")
                        stop_now = stop_now or fail_fast
                else:
                    say(f"node '{name}' finished")
                if name in shutdown_on and shutdown_deadline is None:
                    shutdown_deadline = now + grace_s
                    pending.clear()      # the run is over: nothing to restart for
            for name, when in list(pending.items()):
                if now >= when:
                    del pending[name]
                    graph.start_node(name)
                    reported.discard(name)
                    restarted[name] = restarted.get(name, 0) + 1
                    say(f"node '{name}' respawned (restart {restarted[name]})")
            if stop_now or (not pending and all(c is not None for c in graph.poll().values())):
                break
            if shutdown_deadline is not None and now > shutdown_deadline:
                left = [n for n, c in codes.items() if c is None]
                say(f"run over; stopping {', '.join(left)}")
                break
            if watch is not None:
                watch.poll(0.05)
            else:
                time.sleep(0.05)
        left = [n for n, c in graph.poll().items() if c is None]
        if stop_now and left:
            say(f"stopping {', '.join(left)}")
        graph.stop()
        # the plant leaves as soon as every reader has its final status (ours too): one spin
        # takes one sample, and the status may wait behind earlier ones
        t_end = time.monotonic() + 0.5
        while watch is not None and watch.status is None and time.monotonic() < t_end:
            watch.poll(0.05)
    except KeyboardInterrupt:
        say("interrupted: stopping all nodes")
        graph.stop()
        return 130
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        if watch is not None:
            watch.unfollow()     # the callbacks of `follow` are this launch's only
    if restarted:
        say("restarted: " + ", ".join(f"{n} ({k}x)" for n, k in restarted.items()))
    status = watch.status if watch is not None else None
    if status is not None:
        result, text = outcome.of_status(status)
        if result == outcome.ABORTED:
            failed.append(f"the run was {text}")
        elif status.misses or not status.reproducible:
            failed.append(f"the run ended with {status.misses} miss(es)"
                          f"{'' if status.reproducible else ', not reproducible'} ({status.reason})")
    if status is None and watch is not None and shutdown_on:
        say("the plant's final run status was not heard (misses not checked)")
    if status is not None:
        say(f"run status: {status.cycles} measurements, {status.misses} misses, "
            f"{status.rejected} rejected commands, {status.fallback_cycles} cycles on the "
            f"fallback, {status.switches} switches ({status.reason}): "
            f"{outcome.of_status(status)[1]}")
    if failed:
        print(f"engine-mpc launch: error: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """run a graph from a ROS 2 launch YAML file"""
    ap = argparse.ArgumentParser(prog="engine-mpc launch", description=__doc__.split("\n\n")[0],
                                 epilog="launch arguments are given as NAME:=VALUE")
    ap.add_argument("file", help="launch YAML file (e.g. ros_ws/launch/plant_demo.launch.yaml)")
    ap.add_argument("launch_args", nargs="*", metavar="NAME:=VALUE")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a node parameter")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS_DOMAIN_ID of the graph (default: the environment's)")
    ap.add_argument("--print", dest="show", action="store_true",
                    help="print the node commands and exit")
    ap.add_argument("--grace", type=float, default=10.0,
                    help="after the run ends, wait this long for nodes to exit by themselves")
    ap.add_argument("--only", action="append", default=[], metavar="NODE",
                    help="start only this node of the file (repeatable): the part of a graph "
                         "that runs on this machine (docs/reliability.md, \"Two hosts\")")
    ap.add_argument("--without", action="append", default=[], metavar="NODE",
                    help="start every node of the file but this one (repeatable)")
    args = ap.parse_intermixed_args(argv)
    given = {}
    for item in args.launch_args:
        k, sep, v = item.partition(":=")
        if not sep or not k:
            print(f"engine-mpc launch: error: bad launch argument '{item}': use NAME:=VALUE",
                  file=sys.stderr)
            return 2
        given[k] = v
    # a key per launch, for the nodes whose `env` passes $(env ENGINE_MPC_COMMAND_KEY) on
    os.environ.setdefault(auth.KEY_ENV, auth.new_key())
    try:
        desc = load(args.file, given)
        apply_overrides(desc, args.set)
        select_nodes(desc, args.only, args.without)
    except LaunchError as exc:
        print(f"engine-mpc launch: error: {exc}", file=sys.stderr)
        return 2
    if args.show:
        graph = ProcessGraph([n.spec for n in desc.nodes], args.domain_id, env=dict(os.environ))
        for n in desc.nodes:
            try:
                print(" ".join(graph.command(n.spec)))
            except FileNotFoundError as exc:
                print(f"# {n.spec.name}: {exc}")
        return 0
    return run(desc, args.domain_id, args.grace)
