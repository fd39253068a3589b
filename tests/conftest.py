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


@pytest.fixture
def domain_id() -> int:
    """A fresh ROS domain per test (1..200), so graphs of different tests never hear each other."""
    return 1 + (next(_domains) * 7) % 200
