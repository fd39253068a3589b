"""The LPV-MPC as a controller of the closed-loop graph (entry point `engine-mpc.controllers`)."""

from engine_common.loopgraph import Baseline, ControllerNode, ControllerSpec


def _unavailable(options: dict) -> str:
    # verified as the node will load it: a damaged model is refused before the graph starts
    from .model import CONTROLLER_MODEL, LpvModelError, load_model
    try:
        load_model(options.get("lpv_model") or CONTROLLER_MODEL)
    except LpvModelError as exc:
        return str(exc)
    return ""


LPV = ControllerSpec(
    name="lpv", label="LPV-MPC (scheduled on speed)", package="lpv_mpc_node",
    nodes=(ControllerNode("lpv_mpc_node", "lpv_mpc_node", options=("lpv_model",)),),
    preview=4,   # reference k+1 and 4 more: the horizon of 5, as the NMPC's
    color="tab:green", order=5, unavailable=_unavailable,
    option_help=(("lpv_model", "LPV model of the LPV-MPC (default: the committed one "
                               "scheduled on load and speed)"),),
    # the paper's second baseline: its table "Proposed MPC and Imitative MPC results compared to
    # LPV-MPC" gives the learning-based controllers relative to it
    baseline=Baseline("Change vs the LPV-MPC (Table \"Proposed MPC and Imitative MPC results "
                      "compared to LPV-MPC\")", "LPV", "change_vs_lpv.csv"))
