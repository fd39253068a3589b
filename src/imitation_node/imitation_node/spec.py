"""The imitative LSTM-NMPC as a controller of the closed-loop graph (entry point
`engine-mpc.controllers`)."""
from pathlib import Path

from engine_common.loopgraph import ControllerNode, ControllerSpec


def _unavailable(options: dict, option: str = "policy", default: str = "paper") -> str:
    # verified as the node will load it: a damaged policy is refused before the graph starts
    from .policy import PolicyError, load_policy
    try:
        load_policy(Path(options.get(option) or default))
    except PolicyError as exc:
        return str(exc)
    return ""


# the clone of the paper's NMPC (`nmpc`): not in the main job, whose clone is the default's
IMITATION = ControllerSpec(
    name="imitation", label="Imitative LSTM-NMPC (paper's clone)", package="imitation_node",
    nodes=(ControllerNode("imitation_node", "imitation_node", options=("policy",)),),
    color="tab:orange", order=21, in_main_job=False, unavailable=_unavailable,
    option_help=(("policy", "imitation policy artifact (default: the committed one)"),))

# the clone of the default NMPC (`nmpc_speed`, DAgger), on its own executable and option
IMITATION_SPEED = ControllerSpec(
    name="imitation_speed", label="Imitative LSTM-NMPC (clone of the default, DAgger)",
    package="imitation_node",
    nodes=(ControllerNode("imitation_node", "imitation_speed_node", options=("speed_policy",),
                          renames=(("speed_policy", "policy"),),
                          defaults=(("speed_policy", "speed_aware"),)),),
    color="tab:red", order=20,
    unavailable=lambda o: _unavailable(o, "speed_policy", "speed_aware"),
    option_help=(("speed_policy", "policy of the speed-aware clone (default: the committed "
                  "one)"),))
