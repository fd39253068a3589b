"""A verdict's level, one definition for every status the graph sends: a controller's command and
status (ActuatorCommand.status, ControllerStatus.status), the supervisor's decision
(SupervisorStatus.status) and a node's /diagnostics level (diagnostic_msgs' OK, WARN, ERROR).
The messages' own constants carry the same numbers (tests/unit/test_levels.py holds them equal);
this module needs no message package, so the pure cores use it.
"""
from __future__ import annotations

from enum import IntEnum


class Level(IntEnum):
    OK = 0        # as meant: the primary's fresh answer
    WARN = 1      # usable, with a caveat: a held or clipped command, the fallback's
    ERROR = 2     # not usable: no command, or one the sender itself refuses
