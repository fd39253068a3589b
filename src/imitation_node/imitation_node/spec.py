"""The imitative LSTM-NMPC as a controller of the closed-loop graph (entry point
`engine-mpc.controllers`)."""
from pathlib import Path

from engine_common.loopgraph import ControllerNode, ControllerSpec


def _unavailable(options: dict) -> str:
    from .policy import DEFAULT_POLICY
    pol = Path(options.get("policy") or DEFAULT_POLICY)
    return "" if (pol / "policy.json").exists() else f"no imitation policy artifact at {pol}"


IMITATION = ControllerSpec(
    name="imitation", label="Imitative LSTM-NMPC", package="imitation_node",
    nodes=(ControllerNode("imitation_node", "imitation_node", options=("policy",)),),
    color="tab:orange", order=20, unavailable=_unavailable)
