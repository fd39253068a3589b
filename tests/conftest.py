"""Test-wide set-up: every graph is isolated on localhost in its own ROS domain."""
import itertools
import os
import sys

import pytest

# Read by the middleware when a context starts: set before any rclpy.init in this process.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)

sys.path.insert(0, os.path.dirname(__file__))   # tests/helpers.py

_domains = itertools.count(start=os.getpid() % 50)
# ENGINE_MPC_TEST_DOMAINS=LO-HI: take the domains from that range instead (a second suite beside a
# running one: 201-232 is a range the default never uses)
_range = os.environ.get("ENGINE_MPC_TEST_DOMAINS", "")


def domain_range() -> tuple[int, int]:
    """The ROS domains of this test process: 1..200 (or ENGINE_MPC_TEST_DOMAINS), split evenly
    between pytest-xdist workers, so that tests running side by side never share one."""
    lo, hi = (int(v) for v in _range.split("-")) if _range else (1, 200)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")          # gw0, gw1, ...
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if worker.startswith("gw") and workers > 1:
        size = (hi - lo + 1) // workers
        if size < 2:
            raise pytest.UsageError(f"{workers} workers need at least {2 * workers} ROS domains")
        # a worker xdist restarts after a crash gets the next id (gw2 of 2): the same share
        lo += (int(worker[2:]) % workers) * size
        hi = lo + size - 1
    return lo, hi


@pytest.fixture(scope="session")
def new_domain():
    """Hands out this process's ROS domains (domain_range), none twice before all are out:
    graphs of different tests never hear each other, and none starts where a node killed with
    -9 may have left a stale shared-memory port behind."""
    lo, hi = domain_range()
    n = hi - lo          # the range's last domain stays free: `run --jobs 2` in domain d uses d + 1
    step = 7 if n % 7 else 1    # visits every domain of the range before repeating one
    return lambda: lo + (next(_domains) * step) % n


@pytest.fixture
def domain_id(new_domain) -> int:
    """A fresh ROS domain per test."""
    return new_domain()


_exit_status = [1]


def pytest_sessionfinish(session, exitstatus):
    _exit_status[0] = int(exitstatus)


def pytest_unconfigure(config):
    """The participants an in-process launch kept (the launcher's watch) go after the session's
    summary is written, bounded: a teardown that hangs in the middleware ends pytest with the
    session's own exit status."""
    from engine_common import exitguard
    exitguard.close_all(_exit_status[0])
