"""The LPV-MPC as a controller of the closed-loop graph (entry point `engine-mpc.controllers`)."""
from pathlib import Path

from engine_common.loopgraph import ControllerNode, ControllerSpec


def _unavailable(options: dict) -> str:
    from .model import DEFAULT_MODEL
    m = Path(options.get("lpv_model") or DEFAULT_MODEL)
    m = m / "model.json" if m.is_dir() or not m.suffix else m
    return "" if m.exists() else f"no LPV model at {m}"


LPV = ControllerSpec(
    name="lpv", label="LPV-MPC", package="lpv_mpc_node",
    nodes=(ControllerNode("lpv_mpc_node", "lpv_mpc_node", options=("lpv_model",)),),
    preview=4,   # reference k+1 and 4 more: the horizon of 5, as the NMPC's
    color="tab:green", order=5, unavailable=_unavailable)
