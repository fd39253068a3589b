"""The imitative LSTM-NMPC as a controller of the closed-loop graph (entry point
`engine-mpc.controllers`)."""
from pathlib import Path

from engine_common.loopgraph import ControllerNode, ControllerSpec


def _unavailable(options: dict) -> str:
    # verified as the node will load it: a damaged policy is refused before the graph starts
    from .policy import DEFAULT_POLICY, PolicyError, load_policy
    try:
        load_policy(Path(options.get("policy") or DEFAULT_POLICY))
    except PolicyError as exc:
        return str(exc)
    return ""


IMITATION = ControllerSpec(
    name="imitation", label="Imitative LSTM-NMPC", package="imitation_node",
    nodes=(ControllerNode("imitation_node", "imitation_node", options=("policy",)),),
    color="tab:orange", order=20, unavailable=_unavailable)
