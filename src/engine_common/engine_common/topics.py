"""Topic names of the graph, defined once (docs/design.md, "Topics")."""

CLOCK = "/clock"
REFERENCE = "/reference"
MEASUREMENT = "/engine/measurement"
COMMAND = "/engine/command"
RUN_STATUS = "/engine/run_status"
DIAGNOSTICS = "/diagnostics"
READY = "/lockstep/ready"
# the recorder's acknowledgement: the last measurement cycle it wrote (std_msgs/Int64)
RECORDED = "/lockstep/recorded"


def controller_status(controller: str) -> str:
    """Each controller publishes its ControllerStatus on /<name>/status (name: its command source)."""
    return f"/{controller}/status"


def controller_state(controller: str) -> str:
    """A controller's own stream that its command depends on, where it has one (the NMPC's
    estimator publishes the LSTM state here): /<name>/state. Its writers keep their history
    (keeps_history), and the supervisor may watch it (ControllerSpec.watch)."""
    return f"/{controller}/state"


CONTROLLER_STATUS = "/controller/status"
SUPERVISOR_STATUS = "/supervisor/status"


def controller_command(controller: str) -> str:
    """Each controller publishes its command on its own topic; the supervisor alone publishes
    /engine/command (docs/design.md, "Command supervisor")."""
    return f"/controller/{controller}/command"


def keeps_history(name: str) -> bool:
    """A topic of the loop whose writers keep their last samples for a reader that joins late
    (qos.LOCKSTEP_KEPT: a respawned recorder takes what it missed from them): the measurement,
    the reference, the commands (/engine/command, /controller/<name>/command), a controller's
    state (/<name>/state: the NMPC's estimator), the controllers' and the supervisor's status
    (/<name>/status)."""
    parts = [p for p in name.split("/") if p]
    return (name in (MEASUREMENT, REFERENCE, COMMAND, SUPERVISOR_STATUS)
            or (len(parts) == 3 and name == controller_command(parts[1]))
            or (len(parts) == 2 and name in (controller_status(parts[0]),
                                              controller_state(parts[0]))))


def hidden(name: str) -> bool:
    """A hidden topic or node name (a part starting with '_'), as ros2cli and rosbag2 treat it."""
    return any(part.startswith("_") for part in name.split("/") if part)
