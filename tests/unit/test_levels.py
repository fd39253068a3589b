"""One definition of a verdict's levels: the messages' constants and diagnostic_msgs' levels are
engine_common.levels.Level, which the pure cores use without the message packages."""
from diagnostic_msgs.msg import DiagnosticStatus
from engine_interfaces.msg import ControllerStatus, SupervisorStatus

from engine_common import msgs
from engine_common.levels import Level


def test_every_message_level_is_the_one_definition():
    for name in ("OK", "WARN", "ERROR"):
        level = Level[name]
        assert getattr(ControllerStatus, name) == getattr(SupervisorStatus, name) == level
        assert ord(getattr(DiagnosticStatus, name)) == level


def test_a_diagnostic_carries_the_level_it_is_given():
    for level in Level:
        arr = msgs.diagnostics("n", "hw", level, "m", {})
        assert ord(arr.status[0].level) == level
    # an unknown level is an error, never OK
    assert msgs.diagnostics("n", "hw", 7, "m", {}).status[0].level == DiagnosticStatus.ERROR
