"""The LSTM-NMPC, with its state estimator, as a controller of the closed-loop graph (entry
point `engine-mpc.controllers`)."""
from pathlib import Path

from engine_common.loopgraph import ControllerNode, ControllerSpec

from .names import WATCHED_STATE


def _unavailable(options: dict, option: str = "artifact", default: str = "") -> str:
    # verified as the nodes will load it: a damaged model is refused before the graph starts
    from engine_lstm.artifact import ArtifactError, load_artifact
    try:
        load_artifact(Path(options.get(option) or default or "paper"))
    except ArtifactError as exc:
        return str(exc)
    return ""


NMPC = ControllerSpec(
    name="nmpc", label="LSTM-NMPC (paper configuration)", package="nmpc_node",
    nodes=(ControllerNode("state_estimator_node", "state_estimator_node", role="estimator",
                          options=("artifact",)),
           ControllerNode("nmpc_node", "nmpc_node", options=("artifact",))),
    preview=4,   # reference k+1 and 4 more: the horizon of 5
    color="tab:blue", order=12, unavailable=_unavailable,
    watch=(WATCHED_STATE,),
    option_help=(("artifact", "LSTM model artifact of the NMPC and its estimator (default: the "
                  "committed one)"),))   # a dead estimator stops the NMPC as surely as its own death

# The default NMPC: the same NMPC and estimator on the speed-aware model (speed as a 4th input,
# trained over 1000-2000 rpm) and the default configuration (config.DEFAULT: two moves); its own
# executable, so its commands and status carry its own name, and its own option (speed_artifact,
# passed to the nodes as `artifact`), so one run can hold both rows.
_SPEED = dict(options=("speed_artifact",), renames=(("speed_artifact", "artifact"),),
              defaults=(("speed_artifact", "speed_aware"),))
NMPC_SPEED = ControllerSpec(
    name="nmpc_speed", label="LSTM-NMPC (default: speed-aware, 2 moves)", package="nmpc_node",
    nodes=(ControllerNode("state_estimator_node", "state_estimator_node", role="estimator",
                          **_SPEED),
           ControllerNode("nmpc_node", "nmpc_speed_node", **_SPEED)),
    preview=4, color="tab:cyan", order=10,
    unavailable=lambda o: _unavailable(o, "speed_artifact", "speed_aware"),
    watch=(WATCHED_STATE,),
    option_help=(("speed_artifact", "LSTM model of the speed-aware NMPC (default: the committed "
                  "one)"),))
