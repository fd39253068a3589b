"""Start a node graph as one OS process per node, in an isolated ROS domain.

The small process supervisor behind `engine-mpc demo` and the integration tests: each node runs
its entry script with `--ros-args`, its output prefixed with its name; the graph stops cleanly
(SIGINT, then SIGTERM, then SIGKILL) and reports which node died or failed to start.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from . import forkserver
from .auth import KEY_ENV, KEY_FD_ENV, hand_over

# a graph's recording session, one per graph: a recorder that its launcher respawns continues
# the bag that the same session began (bag.BagWriter), and no other
SESSION_ENV = "ENGINE_MPC_RECORDING_SESSION"

RECORDERS = ("bag_recorder",)   # executables stopped after every other node of a graph


@dataclass
class NodeSpec:
    name: str
    executable: str
    params: dict = field(default_factory=dict)
    remaps: dict = field(default_factory=dict)
    namespace: str = ""
    params_file: str = ""
    params_files: list = field(default_factory=list)   # more --params-file, in order
    args: list = field(default_factory=list)           # arguments before --ros-args
    package: str = ""                                  # the package that installs `executable`
    env: dict = field(default_factory=dict)            # more environment for this node only
    respawn: bool = False                              # restart it when it exits (launch)
    respawn_delay: float = 0.0                         # seconds before the restart


def param_value(v) -> str:
    """A parameter value as `-p name:=VALUE` wants it (YAML); strings are always quoted so that
    '1' or 'true' stay strings."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if ("." in repr(v) or "e" in repr(v) or "n" in repr(v)) else f"{v}.0"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(param_value(x) for x in v) + "]"
    return "'" + str(v).replace("'", "''") + "'"


def default_domain(base: int = 100, spread: int = 100) -> int:
    """The ROS domain a command runs its graph in when not told: ROS_DOMAIN_ID, as every ROS
    tool takes it, else one picked from the process id (base .. base + spread - 1), so that two
    commands started side by side without one are unlikely to share a domain."""
    env = os.environ.get("ROS_DOMAIN_ID", "").strip()
    return int(env) if env else base + os.getpid() % spread


def isolated_env(domain_id: int, base: dict | None = None) -> dict:
    env = dict(os.environ if base is None else base)
    env.pop(KEY_ENV, None)   # the run's command key goes to the nodes that hold it, no other
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)   # deprecated in Jazzy; the range above replaces it
    env["PYTHONUNBUFFERED"] = "1"
    return env


def node_processes(parent: int) -> dict[int, list[str]]:
    """pid -> command line of each process `parent` started as a node (from /proc): its own
    children and those of its fork servers (engine_common.forkserver)."""
    found, todo = {}, [parent]
    while todo:
        for pid in _children(todo.pop()):
            try:
                cmd = [c.decode(errors="replace") for c in
                       Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") if c]
            except OSError:
                continue
            if any(w == forkserver.MODULE for w in cmd[:3]):
                todo.append(pid)
            else:
                found[pid] = cmd
    return found


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
                for c in (task / "children").read_text().split()]
    except OSError:
        return []


def child_pid(parent: int, executable: str, timeout: float = 30.0, not_pid: int = 0) -> int:
    """The pid of `parent`'s node process running `executable` (node_processes), other than
    `not_pid` (a respawned node's new process); TimeoutError after `timeout`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid, cmd in node_processes(parent).items():
            if pid != not_pid and any(Path(c).name == executable for c in cmd[:2]):
                return pid
        time.sleep(0.05)
    raise TimeoutError(f"no child {executable} of {parent}")


def resolve_executable(name: str, package: str = "") -> str:
    """Entry scripts live beside the running interpreter (the venv's bin/), or, in a colcon
    install, in <prefix>/lib/<package>/ of a prefix on AMENT_PREFIX_PATH (as `ros2 run` finds
    them), or on PATH."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    if package:
        for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
            p = Path(prefix) / "lib" / package / name
            if p.exists():
                return str(p)
    found = shutil.which(name)
    if not found:
        raise FileNotFoundError(f"node executable '{name}' not found (is the venv set up?)")
    return found


def graph_env(domain_id: int | None, env: dict | None = None) -> dict:
    """The environment a graph's nodes share (ProcessGraph's `domain_id` and `env`): an isolated
    one, or `env` with unbuffered output; never the run's command key (handed to the nodes that
    hold it, in a pipe)."""
    if env is None:
        return isolated_env(domain_id)
    out = dict(env, PYTHONUNBUFFERED="1")
    out.pop(KEY_ENV, None)
    if domain_id is not None:
        out["ROS_DOMAIN_ID"] = str(domain_id)
    return out


def warm(executables=(), env: dict | None = None) -> None:
    """Start the fork server that a graph of these node executables will be forked from
    (engine_common.forkserver), in the environment ProcessGraph gives its nodes (`env` as
    ProcessGraph takes it), and have it import their modules while the caller sets up: a
    command that launches a graph calls this first. Costs nothing where nodes start the plain
    way; a server for another environment is simply not used."""
    node_env = graph_env(0, env)       # the domain is not the server's: any will do
    scripts = []
    for name in executables:
        try:
            scripts.append(resolve_executable(name))
        except FileNotFoundError:
            pass
    forkserver.warm(node_env, scripts, runtime=(SESSION_ENV, KEY_FD_ENV))


class ProcessGraph:
    def __init__(self, nodes: list[NodeSpec], domain_id: int | None, log_dir: str | Path | None = None,
                 echo: IO | None = None, env: dict | None = None, prefix: list[str] = ()):
        """`env`: run in this environment (a launch in the user's own ROS set-up) instead of an
        isolated one; `domain_id` then overrides its ROS_DOMAIN_ID unless None. `prefix`: run
        every node's command under it (engine_common.netns: on another host)."""
        self.prefix = list(prefix)
        names = [n.name for n in nodes]
        if len(set(names)) != len(names):
            raise ValueError(f"node names must be unique: {names}")
        self.nodes, self.domain_id = nodes, domain_id
        self.env = graph_env(domain_id, env)
        # one recording session per graph: its recorder, respawned, continues its own bag only
        self.env.setdefault(SESSION_ENV, uuid.uuid4().hex)
        self.started: dict[str, float] = {}
        self.log_dir = Path(log_dir) if log_dir else None
        self.echo = echo
        self.procs: dict[str, subprocess.Popen | forkserver.ForkedProcess] = {}
        self.output: dict[str, list[str]] = {n.name: [] for n in nodes}
        self._threads: list[threading.Thread] = []

    def command(self, spec: NodeSpec) -> list[str]:
        cmd = [resolve_executable(spec.executable, spec.package), *spec.args, "--ros-args",
               "-r", f"__node:={spec.name}"]
        if spec.namespace:
            cmd += ["-r", f"__ns:={spec.namespace}"]
        for f in ([spec.params_file] if spec.params_file else []) + list(spec.params_files):
            cmd += ["--params-file", f]
        for k, v in spec.params.items():
            cmd += ["-p", f"{k}:={param_value(v)}"]
        for a, b in spec.remaps.items():
            cmd += ["-r", f"{a}:={b}"]
        return cmd

    def start(self) -> "ProcessGraph":
        """Start every node. A node that cannot start (its executable missing, a failed
        spawn) starts none, or stops those already up, before the error goes on: a graph left
        half started in its domain would be heard by the next graph there."""
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for spec in self.nodes:          # every executable found before any node starts
            self.command(spec)
        try:
            for spec in self.nodes:
                self.start_node(spec.name)
        except BaseException:
            self.stop()
            raise
        return self

    def start_node(self, name: str) -> subprocess.Popen | forkserver.ForkedProcess:
        """Start (or restart) one node; its output goes on in the same log."""
        spec = next(s for s in self.nodes if s.name == name)
        env = dict(self.env, **spec.env)
        key_fd = hand_over(env)      # the command key in a pipe, not in the environment
        cmd = self.prefix + self.command(spec)
        handed = () if key_fd is None else (key_fd,)
        try:
            # forked from a warm interpreter where it can be (engine_common.forkserver)
            proc = None if self.prefix else forkserver.spawn(
                cmd, env, handed, runtime=(SESSION_ENV, KEY_FD_ENV))
            if proc is None:
                proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        text=True, start_new_session=True, pass_fds=handed)
        finally:
            if key_fd is not None:
                os.close(key_fd)
        restart = name in self.procs
        self.procs[name] = proc
        self.started[name] = time.monotonic()
        t = threading.Thread(target=self._pump, args=(name, proc, restart), daemon=True)
        t.start()
        self._threads.append(t)
        return proc

    def _pump(self, name: str, proc, append: bool = False) -> None:
        log = open(self.log_dir / f"{name}.log", "a" if append else "w") if self.log_dir else None
        try:
            for line in proc.stdout:
                line = line.rstrip("\n")
                self.output[name].append(line)
                if log:
                    log.write(line + "\n")
                if self.echo:
                    print(f"[{name}] {line}", file=self.echo, flush=True)
        finally:
            if log:
                log.close()

    def poll(self) -> dict[str, int | None]:
        return {n: p.poll() for n, p in self.procs.items()}

    def wait(self, timeout: float) -> dict[str, int | None]:
        """Wait until every node has exited or `timeout` passes; returns the exit codes."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            codes = self.poll()
            if all(c is not None for c in codes.values()):
                break
            time.sleep(0.05)
        return self.poll()

    def died(self) -> list[str]:
        """Nodes that exited with a non-zero code."""
        return [n for n, c in self.poll().items() if c not in (None, 0)]

    def stop(self, grace_s: float = 3.0) -> dict[str, int | None]:
        self.stopped_by_us = {n for n, p in self.procs.items() if p.poll() is None}
        # recorders last: what the others say as they stop (the plant's aborted run status)
        # is recorded before the bag closes
        last = {s.name for s in self.nodes if s.executable in RECORDERS}
        for group in ([p for n, p in self.procs.items() if n not in last],
                      [p for n, p in self.procs.items() if n in last]):
            self._stop(group, grace_s)
        for t in self._threads:
            t.join(timeout=1.0)
        return self.poll()

    @staticmethod
    def _stop(procs: list, grace_s: float) -> None:
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [p for p in procs if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)

    def __enter__(self) -> "ProcessGraph":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
