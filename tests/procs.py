"""Helpers of the tests that inject faults into a launched graph."""
from engine_common.procgraph import child_pid

__all__ = ["child_pid"]
