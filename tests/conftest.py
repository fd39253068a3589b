"""Test-wide set-up: every graph is isolated on localhost in its own ROS domain."""
import itertools
import os
import sys

import pytest

# Read by the middleware when a context starts: set before any rclpy.init in this process.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)

sys.path.insert(0, os.path.dirname(__file__))   # tests/helpers.py

_domains = itertools.count(start=1 + os.getpid() % 50)
# ENGINE_MPC_TEST_DOMAINS=LO-HI: take the domains from that range instead (a second suite beside a
# running one: 201-232 is a range the default never uses)
_range = os.environ.get("ENGINE_MPC_TEST_DOMAINS", "")


@pytest.fixture(scope="session")
def new_domain():
    """Hands out ROS domains 1..200, no domain twice before all 200 are out: graphs of different
    tests never hear each other, and none starts where a node killed with -9 may have left a
    stale shared-memory port behind."""
    if _range:
        lo, hi = (int(v) for v in _range.split("-"))
        return lambda: lo + next(_domains) % (hi - lo + 1)
    return lambda: 1 + (next(_domains) * 7) % 200


@pytest.fixture
def domain_id(new_domain) -> int:
    """A fresh ROS domain per test."""
    return new_domain()
