"""Nodes forked from a warm interpreter (engine_common.forkserver) are the processes a plain
start gives: their own argument list, environment, folder, output, session and exit code, and a
launcher that finds, signals and waits for them as before. No DDS: the nodes are small Python
entry scripts of this interpreter."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from engine_common import forkserver
from engine_common.procgraph import NodeSpec, ProcessGraph, child_pid, node_processes

NODE = """#!{python}
import os, sys
if __name__ == "__main__":
    print("argv", sys.argv[1:])
    print("cwd", os.getcwd())
    print("env", os.environ.get("ONLY_HERE"), os.environ.get("LAUNCHER_ONLY"))
    print("sid", os.getsid(0) == os.getpid())
    import gc
    print("gc", gc.isenabled(), gc.get_freeze_count() > 0)
    fd = os.environ.get("HANDED_FD")
    if fd:
        print("handed", os.read(int(fd), 100).decode())
    fds = []
    for x in os.listdir("/proc/self/fd"):
        try:
            os.fstat(int(x))       # the listing's own descriptor is closed by now
            fds.append(int(x))
        except OSError:
            pass
    print("fds", sorted(fds))
    print("path0", sys.path[0])
    print("to stderr", file=sys.stderr)
    sys.stdout.flush()
    if "--sleep" in sys.argv:
        import time
        time.sleep(60)
    codes = [int(a) for a in sys.argv[1:] if a.isdigit()]
    sys.exit(codes[0] if codes else 0)
"""


@pytest.fixture
def node(tmp_path):
    exe = tmp_path / "fake_py_node"
    exe.write_text(NODE.format(python=sys.executable))
    exe.chmod(0o755)
    return str(exe)


@pytest.fixture(autouse=True)
def _servers():
    yield
    forkserver.close_all()


def _env(**more):
    env = {k: v for k, v in os.environ.items() if k != "LAUNCHER_ONLY"}
    env.update(more)
    return env


def test_a_forked_node_runs_as_a_plain_start_would(node, tmp_path, monkeypatch):
    monkeypatch.setenv("LAUNCHER_ONLY", "yes")      # the launcher's, not the node's
    (tmp_path / "here").mkdir()
    monkeypatch.chdir(tmp_path / "here")
    r, w = os.pipe()
    os.write(w, b"secret")
    os.close(w)
    proc = forkserver.spawn([node, "--ros-args", "a b", "3"], _env(ONLY_HERE="1", HANDED_FD=str(r)),
                            (r,))
    os.close(r)
    assert isinstance(proc, forkserver.ForkedProcess)
    out = proc.stdout.read().splitlines()
    assert proc.wait(10) == 3 and proc.poll() == 3
    assert out[:4] == ["argv ['--ros-args', 'a b', '3']", f"cwd {tmp_path / 'here'}",
                       "env 1 None", "sid True"]
    # it collects its own garbage, never the server's objects (a full collection walking
    # every preloaded module paused the NMPC past its budget)
    assert out[4] == "gc True True"
    assert "handed secret" in out and "to stderr" in out
    # nothing of the server's (its socket, its pipes) is open in the node; the script's own
    # folder is first on its path, as `python SCRIPT` has it
    assert f"fds {sorted([0, 1, 2, r])}" in out
    assert f"path0 {os.path.dirname(node)}" in out


def test_the_launcher_finds_signals_and_waits_for_a_forked_node(node):
    proc = forkserver.spawn([node, "--sleep", "--ros-args", "-r", "__node:=x"], _env())
    assert proc.poll() is None
    cmd = Path(f"/proc/{proc.pid}/cmdline").read_bytes().split(b"\0")
    assert cmd[:5] == [node.encode(), b"--sleep", b"--ros-args", b"-r", b"__node:=x"]
    assert Path(f"/proc/{proc.pid}/comm").read_text().strip() == "fake_py_node"
    assert child_pid(os.getpid(), "fake_py_node", timeout=5) == proc.pid
    assert node_processes(os.getpid())[proc.pid][0] == node
    with pytest.raises(subprocess.TimeoutExpired):
        proc.wait(0.2)
    os.killpg(proc.pid, signal.SIGTERM)     # its own session, as a plain start's
    assert proc.wait(10) == -signal.SIGTERM


def test_a_node_whose_environment_differs_before_import_gets_a_server_of_its_own(node):
    a = forkserver.spawn([node, "0"], _env(ROS_DOMAIN_ID="1"))
    b = forkserver.spawn([node, "0"], _env(ROS_DOMAIN_ID="2"))    # read at rclpy.init: shared
    c = forkserver.spawn([node, "0"], _env(ENGINE_MPC_CACHE="/elsewhere"))   # read at import
    for p in (a, b, c):
        p.stdout.read()
        assert p.wait(10) == 0
    assert a.server is b.server and c.server is not a.server


def test_what_cannot_be_forked_starts_the_plain_way(node, tmp_path, monkeypatch):
    sh = tmp_path / "sh_node"
    sh.write_text("#!/bin/sh\nexit 0\n")
    sh.chmod(0o755)
    assert not forkserver.forkable([str(sh)], _env())
    assert forkserver.spawn([str(sh)], _env()) is None
    assert forkserver.forkable([node], _env())
    assert not forkserver.forkable([node], _env(ENGINE_MPC_FORK="0"))
    other = tmp_path / "other_venv" / "bin"      # the same base interpreter, another venv's
    other.mkdir(parents=True)
    (other / "python").symlink_to(os.path.realpath(sys.executable))
    theirs = tmp_path / "their_node"
    theirs.write_text(NODE.format(python=other / "python"))
    theirs.chmod(0o755)
    assert not forkserver.forkable([str(theirs)], _env())
    flagged = tmp_path / "flagged_node"
    flagged.write_text(f"#!{sys.executable} -I\nimport sys\n")
    flagged.chmod(0o755)
    assert not forkserver.forkable([str(flagged)], _env())    # a fork would drop the flag
    monkeypatch.setenv("ENGINE_MPC_FORK", "0")
    g = ProcessGraph([NodeSpec("a", node, args=["0"])], 0)
    with g:
        assert isinstance(g.procs["a"], subprocess.Popen)
        g.wait(10)
    assert g.poll() == {"a": 0}


def test_a_graph_of_forked_nodes_starts_stops_and_reports_as_before(node, domain_id):
    g = ProcessGraph([NodeSpec("ends", node, args=["5"]),
                      NodeSpec("runs", node, args=["--sleep"])], domain_id)
    with g:
        assert all(isinstance(p, forkserver.ForkedProcess) for p in g.procs.values())
        deadline = time.monotonic() + 10
        # "runs" has started its script (its first line out) before the graph stops it
        while (g.poll()["ends"] is None or not g.output["runs"]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert g.died() == ["ends"] and g.poll()["runs"] is None
    assert g.poll()["runs"] == -signal.SIGINT     # stopped by the graph, as a plain start is
    assert "to stderr" in g.output["ends"]
    assert any(line.startswith("argv") for line in g.output["runs"])


def test_a_node_outlives_its_fork_server_and_its_end_is_still_seen(node):
    proc = forkserver.spawn([node, "--sleep"], _env())
    os.kill(proc.server.proc.pid, signal.SIGKILL)
    proc.server.proc.wait(10)
    time.sleep(0.2)
    assert proc.poll() is None                    # still running: it is the node's own process
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(10) == 255                   # its code is lost with the server; its end is not
    again = forkserver.spawn([node, "0"], _env())  # and the next node gets a new server
    again.stdout.read()
    assert again.wait(10) == 0 and again.server is not proc.server


def test_a_server_that_cannot_start_leaves_the_nodes_to_start_the_plain_way(node, domain_id,
                                                                          monkeypatch, capfd):
    monkeypatch.setattr(forkserver, "MODULE", "no_such_forkserver_module")
    g = ProcessGraph([NodeSpec("a", node, args=["4"])], domain_id)
    with g:
        assert isinstance(g.procs["a"], subprocess.Popen)
        g.wait(10)
    assert g.poll() == {"a": 4}
    assert "starting it the plain way" in capfd.readouterr().err


ENDING = """#!{python}
import atexit, sys, threading, time
if __name__ == "__main__":
    how = sys.argv[1]
    atexit.register(lambda: print("atexit ran", flush=True))
    if how == "atexit_raises":    # registered last: runs first, and the exit goes on
        atexit.register(lambda: 1 / 0)
    # a non-daemon thread: the interpreter waits for it before it exits
    threading.Thread(target=lambda: (time.sleep(0.3), print("thread done", flush=True))).start()
    print("buffered, not flushed")
    # a file written and never closed: its buffer reaches the disk at the exit
    open(sys.argv[2], "w").write("kept")
    if how == "message":
        sys.exit("a message")
    if how == "raise":
        raise ValueError("boom")
    if how == "interrupt":
        raise KeyboardInterrupt
    sys.exit(0 if how == "atexit_raises" else int(how))
"""


@pytest.mark.parametrize("how, code, err", [("0", 0, None), ("7", 7, None),
                                            ("message", 1, "a message"),
                                            ("raise", 1, "ValueError: boom"),
                                            ("interrupt", -signal.SIGINT, "KeyboardInterrupt"),
                                            ("atexit_raises", 0, "ZeroDivisionError")])
def test_a_forked_node_ends_as_the_interpreter_would(tmp_path, how, code, err):
    # a forked node skips the interpreter's module teardown (the server's torch and casadi);
    # what a script sees of its end is the same: its threads, atexit, output and exit status
    exe = tmp_path / "ending_node"
    exe.write_text(ENDING.format(python=sys.executable))
    exe.chmod(0o755)
    results, kinds = [], []
    for i, spawn in enumerate((
            lambda f: forkserver.spawn([str(exe), how, f], _env()),
            lambda f: subprocess.Popen([str(exe), how, f], stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, text=True))):
        written = tmp_path / f"unclosed_{i}"
        proc = spawn(str(written))
        kinds.append(type(proc))
        out = proc.stdout.read()
        results.append((proc.wait(10), sorted(
            re.sub(" at 0x[0-9a-f]+", "", line) for line in out.splitlines()
            if not line.startswith(("Traceback", "  ")))))
        # the interpreter's order: its threads, then atexit (last registered first)
        assert out.index("buffered, not flushed") < out.index("thread done") \
            < out.index("atexit ran")
        assert written.read_text() == "kept"
        if err:
            assert err in out
    assert kinds == [forkserver.ForkedProcess, subprocess.Popen] and results[0] == results[1]
    assert results[0][0] == code
