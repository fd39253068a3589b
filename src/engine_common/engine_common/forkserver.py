"""Node processes forked from one warm interpreter instead of each starting its own.

A node started the plain way spends 0.6-0.8 s of CPU before it has a node at all: an
interpreter, numpy, rclpy, the messages and their type support, its own module. A graph starts 5
to 8 of them at once, and on a 2-core machine that is most of a short run's wall time (BENCHMARKS.md,
"A graph's start-up"). So a launcher (`ProcessGraph`) starts one fork server per environment: a
fresh interpreter (`python -m engine_common.forkserver`, exec'd, so no thread or DDS state of
the launcher is in it) that imports those modules once and then forks each node from itself.
The fork runs the node's entry script as `__main__` in a new session, with the node's own
argument list, environment, working folder, standard output and handed descriptors, and its
process title set to its command line (`ps`, `pkill -f` find it as before).

What a fork cannot give a node, it does not get by one: a node whose executable is not a Python
entry script of this interpreter, one started under a prefix (another network namespace), or
one whose environment differs from the server's in anything read before `rclpy.init` (LD_*,
PYTHON*, a cache folder the modules read at import) starts the plain way (`subprocess.Popen`).
ENGINE_MPC_FORK=0 starts every node the plain way.

The server is the nodes' parent: it reaps them and sends each exit code to the launcher, whose
`ForkedProcess` answers `poll`/`wait` as `subprocess.Popen` does. When the launcher goes, the
server sees its socket close and leaves; the nodes go on by themselves, as plain-started ones do
(each is in a session of its own)."""
from __future__ import annotations

import atexit
import ctypes
import fcntl
import gc
import importlib
import json
import os
import re
import runpy
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from . import exitguard

FORK_ENV = "ENGINE_MPC_FORK"
MODULE = "engine_common.forkserver"   # what the launcher runs as the server
#: read by a node at `rclpy.init` or later, never at import: a node may differ from its fork
#: server in these (each graph has its own domain and recording session)
RUNTIME_ENV = frozenset({"ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
                         "ROS_LOCALHOST_ONLY", "FASTRTPS_DEFAULT_PROFILES_FILE",
                         "PYTEST_CURRENT_TEST"})
#: fork servers a launcher keeps (one per environment); an idle one beyond these is closed
KEEP_SERVERS = 2
#: what every node imports: loaded once by the server
BASE_MODULES = ("numpy", "rclpy", "rclpy.node", "rclpy.executors", "rclpy.qos",
                "rclpy.experimental.events_executor", "engine_interfaces.msg",
                "rcl_interfaces.msg", "rcl_interfaces.srv", "type_description_interfaces.srv",
                "rosgraph_msgs.msg", "diagnostic_msgs.msg", "std_msgs.msg",
                "engine_common.graph")
#: room for the forked nodes' process titles: the server's own argument list, padded (a title
#: longer than the argument list would be written over the environment's, which /proc shows)
TITLE_ROOM = 4000
_MSG = 1 << 20                      # a request's size limit (an environment and a command line)
# pip's entry-script template: `from MODULE import main` ... `sys.exit(main())`
_ENTRY = re.compile(rb"^from ([\w.]+) import main$", re.M)
READY_TIMEOUT_S = 10.0             # a forked child becomes its node within ms
SPAWN_TIMEOUT_S = 60.0              # the server imports a node's module before its first fork


# -- the server ------------------------------------------------------------------------------
def _preload(modules) -> None:
    for name in modules:
        if name in sys.modules:
            continue
        try:
            mod = importlib.import_module(name)
        except Exception:   # noqa: BLE001 (the node imports it again and says what is wrong)
            continue
        if name.endswith((".msg", ".srv")):
            _type_support(mod)


def _type_support(mod) -> None:
    """Load the C type support of every message or service in `mod` (rclpy loads it when a
    node first creates a publisher, subscription or service of the type: 0.17 s per node)."""
    from rclpy.type_support import check_for_type_support   # the server's, not a launcher's
    for attr in dir(mod):
        cls = getattr(mod, attr)
        if isinstance(cls, type) and hasattr(cls, "__import_type_support__"):
            try:
                check_for_type_support(cls)
            except Exception:   # noqa: BLE001 (as above)
                pass


_warmed = False


def _warm_caches() -> None:
    """What a node computes once per machine, computed here once for all: the numerics
    fingerprint a recorder writes into its bag runs `uname -p` and `cc --version` (0.1-0.3 s,
    at the recorder's start, which the plant waits for). Both are cached where computed."""
    global _warmed
    numerics = sys.modules.get("engine_common.numerics")
    if numerics is not None and not _warmed:
        _warmed = True
        try:
            numerics.fingerprint()
        except Exception:   # noqa: BLE001 (the recorder computes it again and says what is wrong)
            pass


def _entry_modules(script: str) -> list[str]:
    try:
        with open(script, "rb") as f:
            head = f.read(4096)
    except OSError:
        return []
    if b"sys.exit(main())" not in head:
        return []                     # not pip's template: the node imports what it imports
    return [m.decode() for m in _ENTRY.findall(head)]


def _send(sock: socket.socket, msg: dict) -> None:
    sock.send(json.dumps(msg).encode())


def serve(sock: socket.socket):
    """The server's loop: preload, then answer spawn requests and report exits until the
    launcher's end of `sock` closes (returns None). In a forked child it returns the node's
    job instead, for `main` to run outside every frame of the loop."""
    gc.disable()       # no collection in the server: nothing it frees leaves a hole in a page
    _preload(BASE_MODULES)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)   # wakes the poll below through wake_w
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the launcher stops the nodes, not this
    poller = select.poll()
    poller.register(sock, select.POLLIN)
    poller.register(wake_r, select.POLLIN)
    try:
        while True:
            for fd, _ev in poller.poll():
                if fd == wake_r:
                    os.read(wake_r, 4096)
                    continue
                try:
                    data, fds, _flags, _addr = socket.recv_fds(sock, _MSG, 16)
                except OSError:
                    return None
                if not data:
                    return None
                req = json.loads(data)
                if "preload" in req:       # warm: no answer
                    _preload([m for script in req["preload"] for m in _entry_modules(script)])
                    _warm_caches()
                    continue
                _preload(_entry_modules(req["argv"][0]))
                _warm_caches()
                sys.stdout.flush()
                sys.stderr.flush()
                ready_r, ready_w = os.pipe()
                # what the server holds is the node's for good: out of every collection the
                # node makes. Else a full one walks (and, writing their headers, copies) every
                # object of every module imported here: a 35-40 ms pause in the NMPC, measured,
                # past its real-time budget (Python's gc docs: disable, freeze before fork)
                gc.freeze()
                try:
                    pid = os.fork()
                except OSError as exc:
                    for d in (*fds, ready_r, ready_w):
                        os.close(d)
                    _send(sock, {"id": req["id"], "error": f"fork failed: {exc}"})
                    continue
                if pid == 0:
                    gc.enable()
                    poller = None
                    os.close(ready_r)
                    return _child(req, fds, sock, (wake_r, wake_w), ready_w)
                for d in (*fds, ready_w):
                    os.close(d)
                # answered once the node is itself (its command line, environment, session),
                # or gone: whoever looks it up in /proc then finds the node, not this server
                # bounded: a child stuck before its byte must not stop this server's reaping
                select.select([ready_r], [], [], READY_TIMEOUT_S)
                os.close(ready_r)
                _send(sock, {"id": req["id"], "pid": pid})
            _reap(sock)
    except (BrokenPipeError, ConnectionError):
        return None


def _reap(sock: socket.socket) -> None:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        _send(sock, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})


def _child(req: dict, fds: list[int], sock: socket.socket, wake: tuple[int, int], ready: int):
    signal.set_wakeup_fd(-1)
    for sig in (signal.SIGCHLD, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sock.close()
    for d in wake:
        os.close(d)
    os.setsid()
    # the handed descriptors go to the numbers the launcher gave them, which may be any that
    # this process holds now: first every one it keeps above all of those numbers
    targets = [int(t) for t in req.get("keep", [])]
    floor = max([*targets, *fds, ready, 2]) + 1
    null = os.open(os.devnull, os.O_RDONLY)
    moved = [fcntl.fcntl(d, fcntl.F_DUPFD_CLOEXEC, floor) for d in (null, ready, *fds)]
    for d in {null, ready, *fds}:
        os.close(d)
    null, ready, out, handed = moved[0], moved[1], moved[2], moved[3:]
    os.dup2(null, 0)
    os.dup2(out, 1)
    os.dup2(out, 2)
    for fd, target in zip(handed, targets):
        os.dup2(fd, target)
    for d in (null, out, *handed):
        os.close(d)
    # nothing else is closed: a descriptor a preloaded library holds is that library's (a
    # test checks that the server holds none of its own at a fork)
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    sys.argv = list(req["argv"])
    # as `python SCRIPT` has it: the script's folder first (the server's was its start folder)
    sys.path[0] = os.path.dirname(os.path.realpath(sys.argv[0]))
    _set_cmdline(sys.argv)
    if "numpy.random" in sys.modules:   # not the server's random state in every node
        sys.modules["numpy.random"].seed()
    os.write(ready, b".")
    os.close(ready)

    def job():
        try:
            runpy.run_path(req["argv"][0], run_name="__main__")
            code = 0
        except SystemExit as exc:
            code = _exit_code(exc.code)
        except KeyboardInterrupt:
            # as the interpreter does: the traceback, then the end by SIGINT itself
            sys.excepthook(*sys.exc_info())
            code = None
        except BaseException:   # noqa: BLE001 (printed and turned into exit code 1, as Python)
            sys.excepthook(*sys.exc_info())
            code = 1
        # without the interpreter's teardown of every module the server loaded (torch and
        # casadi among them): it held each node's launcher about 0.1 s past the node's end
        exitguard.leave(code)
    return job


def _exit_code(code) -> int:
    """The exit status `sys.exit(code)` gives a Python process (a message: printed, then 1)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _set_cmdline(argv: list[str]) -> None:
    """Show `argv` as this process's command line (/proc/PID/cmdline: ps, pgrep -f, and rcl's
    executable name, which names a node's log file) and its name (comm: top), written over the
    server's own argument list, which the launcher padded for it (TITLE_ROOM)."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        start, end = int(fields[45]), int(fields[46])     # arg_start, arg_end
    except (OSError, ValueError, IndexError):
        return
    room = end - start
    data = b"\0".join(os.fsencode(a) for a in argv)[:room - 1] + b"\0"
    ctypes.memmove(start, data.ljust(room, b"\0"), room)
    try:
        ctypes.CDLL(None).prctl(15, os.fsencode(Path(argv[0]).name)[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    sock = socket.socket(fileno=int(argv[1]))
    _set_cmdline([sys.executable, "-m", MODULE, argv[1]])    # the padding off
    job = serve(sock)
    if job is None:
        # the server holds no file, participant or child to clean up: leave at once (an
        # interpreter's own teardown of torch and casadi would keep its launcher waiting)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return job()


# -- the launcher's side ---------------------------------------------------------------------
class ForkServer:
    """One server process and the launcher's end of its socket."""

    def __init__(self, env: dict):
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", MODULE, str(theirs.fileno()),
                 " " * TITLE_ROOM],
                env=dict(env, PYTHONUNBUFFERED="1"), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, pass_fds=(theirs.fileno(),), start_new_session=True)
        finally:
            theirs.close()
        self.sock = mine
        self.alive = True
        self._next = 0
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[int, dict] = {}
        self._exits: dict[int, int] = {}
        self._spawned: set[int] = set()
        self._pending = 0                  # requests sent and not answered yet
        self._abandoned: set[int] = set()  # requests whose launcher stopped waiting
        threading.Thread(target=self._read, daemon=True, name="forkserver").start()

    def _read(self) -> None:
        try:
            while True:
                data = self.sock.recv(_MSG)
                if not data:
                    break
                msg = json.loads(data)
                with self._cond:
                    if "exit" in msg:
                        self._exits[msg["exit"]] = msg["code"]
                    elif msg["id"] in self._abandoned:
                        # forked after its launcher gave up on it (a timeout, a Ctrl-C): it
                        # belongs to no graph, so it must not run in the graph's domain
                        self._abandoned.discard(msg["id"])
                        if "pid" in msg:
                            _kill_group(msg["pid"])
                    else:
                        if "pid" in msg:   # a pid used again: not the earlier node's exit
                            self._exits.pop(msg["pid"], None)
                            self._spawned.add(msg["pid"])
                        self._replies[msg["id"]] = msg
                    self._cond.notify_all()
        except OSError:
            pass
        with self._cond:
            self.alive = False
            self._cond.notify_all()

    def spawn(self, argv: list[str], env: dict, out_fd: int, keep: tuple[int, ...] = ()) -> int:
        with self._send_lock:
            self._next += 1
            rid = self._next
            req = {"id": rid, "argv": argv, "env": env, "cwd": os.getcwd(),
                   "keep": list(keep)}
            with self._cond:
                self._pending += 1
            try:
                socket.send_fds(self.sock, [json.dumps(req).encode()], [out_fd, *keep])
            except OSError:
                with self._cond:
                    self._pending -= 1
                raise
        deadline = time.monotonic() + SPAWN_TIMEOUT_S
        with self._cond:
            try:
                while rid not in self._replies:
                    left = deadline - time.monotonic()
                    if not self.alive or left <= 0:
                        raise OSError("the fork server did not answer"
                                      + ("" if self.alive else " (it is gone)"))
                    self._cond.wait(left)
            except BaseException:     # a timeout, or a signal's KeyboardInterrupt in the wait
                self._abandoned.add(rid)
                raise
            finally:
                self._pending -= 1
            reply = self._replies.pop(rid)
        if "error" in reply:
            raise OSError(reply["error"])
        return reply["pid"]

    def busy(self) -> bool:
        """Whether a node it forked is still running."""
        with self._cond:
            return self.alive and (self._pending > 0 or bool(self._spawned - set(self._exits)))

    def exit_code(self, pid: int, timeout: float | None = 0.0) -> int | None:
        """The node's exit code once the server has reaped it (None before); where the server
        is gone, a node no longer running reads as 255 (its code is lost)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while pid not in self._exits:
                if not self.alive and not _running(pid):
                    return 255
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                # without its server, the node's end is seen in /proc only: look again soon
                self._cond.wait(0.05 if not self.alive else left)
            return self._exits[pid]

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        pass


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class ForkedProcess:
    """A forked node, as much of `subprocess.Popen` as a launcher uses."""

    def __init__(self, server: ForkServer, pid: int, args: list[str], stdout):
        self.server, self.pid, self.args, self.stdout = server, pid, args, stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self.server.exit_code(self.pid)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self.returncode = self.server.exit_code(self.pid, timeout)
            if self.returncode is None:
                raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


_servers: dict[tuple, ForkServer] = {}
_at_exit = None
_servers_lock = threading.Lock()


def _fingerprint(env: dict, runtime) -> tuple:
    skip = RUNTIME_ENV | set(runtime)
    return tuple(sorted((k, v) for k, v in env.items() if k not in skip))


def _server_for(env: dict, runtime) -> ForkServer:
    global _at_exit
    key = _fingerprint(env, runtime)
    with _servers_lock:
        server = _servers.get(key)
        if server is not None and not server.alive:
            server.close()
        if server is None or not server.alive:
            idle = [k for k, s in _servers.items() if k != key and not s.busy()]
            for old in idle[:max(0, len(_servers) - KEEP_SERVERS + 1)]:
                _servers.pop(old).close()
            if not _at_exit:
                # the launcher waits for its servers at exit (they leave as its end closes):
                # none is left behind, and their nodes' CPU counts as its children's
                _at_exit = atexit.register(close_all)
            server = _servers[key] = ForkServer(env)
        return server


def _enabled(env: dict) -> bool:
    return env.get(FORK_ENV, os.environ.get(FORK_ENV, "1")).strip() != "0"


def forkable(cmd: list[str], env: dict) -> bool:
    """Whether `cmd` is a Python entry script of this interpreter (and forking is not off)."""
    if not _enabled(env) or not cmd:
        return False
    try:
        with open(cmd[0], "rb") as f:
            first = f.readline(4096)
    except OSError:
        return False
    if not first.startswith(b"#!"):
        return False
    words = first[2:].strip().split()
    if len(words) != 1:
        return False       # interpreter flags (-E, -I, -u): a fork would not have them
    return _where(words[0].decode(errors="replace")) == _where(sys.executable)


def _where(python: str) -> str:
    """An interpreter's path with its folder resolved but not its own name: a venv's python is
    a link to the base interpreter, which another venv's links to as well."""
    return os.path.join(os.path.realpath(os.path.dirname(os.path.abspath(python))),
                        os.path.basename(python))


def spawn(cmd: list[str], env: dict, keep: tuple[int, ...] = (), runtime=()) -> ForkedProcess | None:
    """Fork `cmd` from the fork server for `env` (started on first use), its output (stdout
    and stderr) on a pipe read as text, `keep` descriptors at their own numbers. None where the
    node must start the plain way (see the module's doc) or the server cannot fork it."""
    if not forkable(cmd, env):
        return None
    server = _server_for(env, runtime)
    r, w = os.pipe()
    try:
        pid = server.spawn(cmd, env, w, keep)
    except OSError as exc:
        os.close(r)
        print(f"[forkserver] {Path(cmd[0]).name}: {exc}; starting it the plain way",
              file=sys.stderr, flush=True)
        return None
    finally:
        os.close(w)
    return ForkedProcess(server, pid, cmd, open(r, "r"))


def warm(env: dict, scripts=(), runtime=()) -> None:
    """Start the fork server for `env` now, without waiting for it, and have it import the
    modules of these entry scripts: a launcher calls this before its own set-up, so that the
    server's imports run beside it, not after it."""
    if not _enabled(env):
        return
    cmds = [s for s in scripts if forkable([s], env)]
    server = _server_for(env, runtime)
    try:
        with server._send_lock:
            server.sock.send(json.dumps({"preload": cmds}).encode())
    except OSError:
        pass


def close_all() -> None:
    with _servers_lock:
        for server in _servers.values():
            server.close()
        _servers.clear()


if __name__ == "__main__":
    sys.exit(main())
