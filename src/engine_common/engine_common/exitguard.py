"""A middleware teardown that hangs ends the process, with the exit code it had decided on.

Fast DDS 2.14 deadlocks, rarely, while a participant or a reader is destroyed: a discovery
callback for a peer that leaves at that moment (or the participant's own event thread) waits on a
lock that the destruction holds while it waits for that callback. It was seen at the end of runs
whose work was done: a bag recorder destroying its subscriptions after it had closed the bag, a
bag replayer destroying its participant. The hung call holds the GIL, so no Python thread can act;
a thread of C code (csrc/exitguard.c) can. `bounded()` arms it around a teardown: past its bound,
every Python thread's traceback goes to stderr (faulthandler), then a line saying what hung, and
the process leaves with `_exit(code)`. `code` is what the process would have returned: a node
whose run went well still exits 0, and what it recorded is already on disk. Peers see it leave
at its lease's end instead of at once.

Where the C timer cannot be built (no compiler), faulthandler alone ends the process, with exit
code 1. Each `bounded` block has a timer of its own: teardowns on two threads keep their own
bounds (faulthandler's tracebacks, one timer per process, come from the latest block only).

A tool's own participants (the launcher's ear on the run status) live as long as its process:
they are `register`ed, and `close_all(code)` tears them down, bounded so, at the end of `main`
with the code `main` returns (an `atexit` fallback closes what is left with code 1).

`leave(code)` ends a process whose participants are closed as the interpreter would end it
(its threads, its atexit functions, its output), but without the interpreter's teardown of
every loaded module.
"""
from __future__ import annotations

import atexit
import ctypes
import faulthandler
import functools
import gc
import io
import os
import signal
import sys
import threading
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

from . import cbuild

SOURCE = Path(__file__).parent / "csrc" / "exitguard.c"
SIGNATURES = {"exitguard_arm": (ctypes.c_long, [ctypes.c_double, ctypes.c_int, ctypes.c_char_p]),
              "exitguard_disarm": (None, [ctypes.c_long])}
# the tracebacks are written this long before the exit, so that they come out first
TRACEBACK_LEAD_S = 0.2
# a teardown takes milliseconds; past this it is hung
TEARDOWN_S = 10.0


def shared_object() -> Path:
    """Build (where missing) and return the cached library (set-up calls this)."""
    return cbuild.shared_object(SOURCE, "exitguard", cbuild.portable_flags(),
                                link=["-pthread"], what="the teardown guard")


@functools.cache
def _lib():
    # plain ctypes, not cbuild.load: a timer computes nothing, the numerics checks are not its
    try:
        lib = ctypes.CDLL(str(shared_object()))
    except (RuntimeError, OSError):
        return None
    for name, (restype, argtypes) in SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib


def _traceback_fd() -> int:
    """Where faulthandler writes: stderr's descriptor, or 2 where sys.stderr has none (a
    captured stream)."""
    try:
        return sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        return 2


@contextmanager
def bounded(seconds: float, code: int, what: str):
    """Run the block (a teardown); if it has not returned after `seconds`, leave the process
    with `code`, saying that `what` hung."""
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()     # _exit flushes nothing
        except (OSError, ValueError):
            pass
    lib = _lib()
    handle = -1
    try:
        if lib is not None:
            handle = lib.exitguard_arm(
                seconds + TRACEBACK_LEAD_S, int(code),
                (f"{what} hung for {seconds:g} s in the middleware's teardown (tracebacks "
                 f"above): leaving with exit code {int(code)}\n").encode(errors="replace"))
        try:
            faulthandler.dump_traceback_later(seconds, exit=handle <= 0, file=_traceback_fd())
        except (OSError, ValueError, RuntimeError):
            pass        # no tracebacks; the C timer (where armed) still bounds the block
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        if handle > 0:
            lib.exitguard_disarm(handle)


_OPEN: list[tuple[str, Callable[[], None]]] = []   # (what, close) of `register`


def register(what: str, close: Callable[[], None]) -> None:
    """Tear `close` down at `close_all` (the process's end), bounded as `bounded` does."""
    if not _OPEN:
        atexit.register(close_all, 1)
    _OPEN.append((what, close))


def close_all(code: int, seconds: float = TEARDOWN_S) -> None:
    """Close what was registered, newest first, each bounded; a hang leaves with `code`."""
    while _OPEN:
        what, close = _OPEN.pop()
        with bounded(seconds, code, what):
            close()


def leave(code: int | None):
    """Exit now with `code` (None: by SIGINT, as an uncaught KeyboardInterrupt ends Python):
    first what the interpreter's own exit does that a program can see (wait for non-daemon
    threads, run the atexit functions, flush the files still open and stdout and stderr), not its
    teardown of every module, which a process that loaded numpy, rclpy, casadi or torch spends
    0.1-0.3 s on after its work is done (measured: BENCHMARKS.md, "A process's end"). As the
    interpreter does, an error in any of these is printed and the exit goes on, and a failed
    flush of stdout turns a code of 0 into 120. Close participants first: `close_all`, run_node.
    Objects' `__del__` methods do not run (nor are they promised to at an interpreter's exit)."""
    for step in (threading._shutdown, atexit._run_exitfuncs, _flush_open_files):
        try:
            step()
        except BaseException:    # noqa: BLE001 (a Ctrl-C during the wait included: go on)
            _unraisable(step)
    for f in (sys.stdout, sys.stderr):
        try:
            if f is not None:
                f.flush()
        except Exception:        # noqa: BLE001 (a closed pipe: as Python, status 120)
            if f is sys.stdout and code == 0:
                code = 120
    if code is None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
        code = 130
    os._exit(code & 0xFF)


def _unraisable(step) -> None:
    """Say an error of an exit step as the interpreter says an ignored one."""
    try:
        print(f"Exception ignored in: {step!r}", file=sys.stderr)
        traceback.print_exc()
    except BaseException:        # noqa: BLE001 (no stderr left to say it on)
        pass


def _flush_open_files() -> None:
    """Flush every buffered file still open, as their finalizers would at the interpreter's
    teardown (a script that wrote to a file it never closed). A forked node's server objects
    are frozen (forkserver), so the walk covers the node's own objects."""
    for obj in gc.get_objects():
        if isinstance(obj, (io.BufferedWriter, io.BufferedRandom, io.TextIOWrapper)):
            try:
                if not obj.closed and obj.writable():
                    obj.flush()
            except Exception:    # noqa: BLE001 (a file whose flush fails is lost, as it would be)
                pass


if __name__ == "__main__":
    cbuild.main(shared_object)
