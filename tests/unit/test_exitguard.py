"""The teardown guard: a teardown that returns in time leaves the process alone; one that hangs
(holding the GIL, as a deadlocked middleware call does) ends the process with the code chosen,
saying what hung."""
import subprocess
import sys
import textwrap

import pytest

from engine_common import exitguard


def _run(body: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(body)], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module", autouse=True)
def _built():
    # set-up builds it; the tests below need the C timer, not the faulthandler fallback
    assert exitguard._lib() is not None, "the teardown guard did not build"


def test_a_teardown_that_returns_in_time_is_left_alone():
    r = _run("""
        import time
        from engine_common import exitguard
        for _ in range(3):
            with exitguard.bounded(0.3, 5, "quick"):
                time.sleep(0.05)
        time.sleep(0.8)           # past every bound: a disarmed timer must not fire late
        print("done")
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "done"
    assert "hung" not in r.stderr


def test_a_teardown_that_hangs_holding_the_gil_leaves_with_the_code_given():
    # time.sleep releases the GIL; a C call that never returns and keeps it is the real case
    r = _run("""
        import ctypes, sys
        from engine_common import exitguard
        print("recorded", flush=True)
        libc = ctypes.PyDLL(None)          # PyDLL: the call keeps the GIL
        with exitguard.bounded(0.5, 7, "node 'stuck'"):
            libc.pause()
        print("not reached")
    """)
    assert r.returncode == 7, (r.returncode, r.stderr)
    assert r.stdout.strip() == "recorded"          # what was written before is not lost
    assert "Timeout (0:00:00.500000)!" in r.stderr   # every thread's traceback came first
    assert ("node 'stuck' hung for 0.5 s in the middleware's teardown (tracebacks above): "
            "leaving with exit code 7") in r.stderr


def test_two_threads_keep_their_own_bounds():
    # a quick teardown on one thread ending must not lift the bound of one hung on another
    r = _run("""
        import ctypes, threading, time
        from engine_common import exitguard
        libc = ctypes.PyDLL(None)
        def quick():
            time.sleep(0.1)
            with exitguard.bounded(5.0, 9, "quick"):
                time.sleep(0.1)
        t = threading.Thread(target=quick)
        t.start()
        with exitguard.bounded(1.0, 6, "hung"):
            libc.pause()
    """)
    assert r.returncode == 6, (r.returncode, r.stderr)
    assert "hung hung for 1 s" in r.stderr


def test_a_stderr_without_a_descriptor_neither_breaks_the_bound_nor_fires_it_late():
    # pytest's capture, an embedding: sys.stderr is a Python object with no fileno()
    r = _run("""
        import ctypes, io, sys, time
        from engine_common import exitguard
        real, sys.stderr = sys.stderr, io.StringIO()
        with exitguard.bounded(0.3, 5, "quick"):
            pass
        time.sleep(0.8)
        print("survived", flush=True)
        with exitguard.bounded(0.5, 8, "hung"):
            ctypes.PyDLL(None).pause()
    """)
    assert r.stdout.strip() == "survived", r.stderr
    assert r.returncode == 8 and "hung hung for 0.5 s" in r.stderr


def test_registered_closes_run_newest_first_at_close_all_and_a_hang_takes_its_code():
    r = _run("""
        import ctypes
        from engine_common import exitguard
        libc = ctypes.PyDLL(None)
        exitguard.register("first", lambda: print("first closed", flush=True))
        exitguard.register("the watch", libc.pause)
        exitguard.register("last", lambda: print("last closed", flush=True))
        exitguard.close_all(4, seconds=0.5)
    """)
    assert r.returncode == 4, (r.returncode, r.stderr)
    assert r.stdout.split() == ["last", "closed"]
    assert "the watch hung for 0.5 s" in r.stderr


def test_what_is_left_registered_is_closed_at_exit():
    r = _run("""
        from engine_common import exitguard
        exitguard.register("watch", lambda: print("closed at exit", flush=True))
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "closed at exit"


def test_leave_ends_as_the_interpreter_would_without_its_teardown():
    # engine-mpc and every forked node end so (forkserver, cli): what is registered at exit
    # runs, what is buffered is written, the code is kept, a Ctrl-C during the wait for a
    # thread changes nothing of that, and a stdout closed before the start is no error
    script = """
        import atexit, os, signal, sys, threading, time
        from engine_common import exitguard
        atexit.register(lambda: print("atexit ran"))
        print("buffered", end="")
        t = threading.Thread(target=lambda: time.sleep(0.5))
        t.start()
        threading.Timer(0.1, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        exitguard.leave(3)
    """
    r = _run(script)
    assert r.returncode == 3, (r.returncode, r.stderr)
    assert r.stdout == "bufferedatexit ran\n"
    assert "KeyboardInterrupt" in r.stderr            # printed, as an unraisable error is
    closed = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, timeout=60,
                            preexec_fn=lambda: __import__("os").close(1))
    assert closed.returncode == 3, closed.stderr
