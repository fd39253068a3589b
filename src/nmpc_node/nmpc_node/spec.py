"""The LSTM-NMPC, with its state estimator, as a controller of the closed-loop graph (entry
point `engine-mpc.controllers`)."""
from pathlib import Path

from engine_common import topics
from engine_common.loopgraph import ControllerNode, ControllerSpec


def _unavailable(options: dict) -> str:
    # verified as the nodes will load it: a damaged model is refused before the graph starts
    from engine_lstm.artifact import DEFAULT_ARTIFACT, ArtifactError, load_artifact
    try:
        load_artifact(Path(options.get("artifact") or DEFAULT_ARTIFACT))
    except ArtifactError as exc:
        return str(exc)
    return ""


NMPC = ControllerSpec(
    name="nmpc", label="LSTM-NMPC", package="nmpc_node",
    nodes=(ControllerNode("state_estimator_node", "state_estimator_node", role="estimator",
                          options=("artifact",)),
           ControllerNode("nmpc_node", "nmpc_node", options=("artifact",))),
    preview=4,   # reference k+1 and 4 more: the horizon of 5
    color="tab:blue", order=10, unavailable=_unavailable,
    watch=(topics.NMPC_STATE,))   # a dead estimator stops the NMPC as surely as its own death
