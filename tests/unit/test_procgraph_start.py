"""A graph that cannot start whole leaves nothing running in its domain (the next graph there
would hear a half-started one): a missing executable starts no node, a spawn that fails stops
the nodes already up. No DDS: the nodes are stand-in processes."""
import os
import stat
import subprocess

import pytest

from engine_common import procgraph
from engine_common.procgraph import NodeSpec, ProcessGraph


@pytest.fixture
def fake_node(tmp_path, monkeypatch):
    """An executable on PATH that takes the ROS arguments and runs until stopped."""
    exe = tmp_path / "fake_node"
    exe.write_text("#!/bin/sh\nexec sleep 60\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ['PATH']}")
    return "fake_node"


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is gone for our purpose
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] != "Z"


def test_a_missing_executable_starts_no_node(fake_node, domain_id):
    g = ProcessGraph([NodeSpec("a", fake_node), NodeSpec("b", "no_such_node_exe")], domain_id)
    with pytest.raises(FileNotFoundError, match="no_such_node_exe"):
        with g:
            pass
    assert g.procs == {}


def test_a_failed_spawn_stops_the_nodes_already_up(fake_node, domain_id, monkeypatch):
    real, calls = subprocess.Popen, []

    def popen(*args, **kwargs):
        calls.append(args)
        if len(calls) == 2:
            raise OSError("spawn failed (injected)")
        return real(*args, **kwargs)
    monkeypatch.setattr(procgraph.subprocess, "Popen", popen)
    g = ProcessGraph([NodeSpec("a", fake_node), NodeSpec("b", fake_node)], domain_id)
    with pytest.raises(OSError, match="injected"):
        with g:
            pass
    first = g.procs["a"]
    assert first.poll() is not None and not alive(first.pid)
