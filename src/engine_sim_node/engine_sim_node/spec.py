"""The fixed-command node as a controller of the closed-loop graph (entry point
`engine-mpc.controllers`): the plant demo and the plant's own tests; not part of the main job."""
from engine_common import topics
from engine_common.loopgraph import ControllerNode, ControllerSpec

FIXED = ControllerSpec(
    name="fixed", label="fixed command", package="engine_sim_node",
    nodes=(ControllerNode("fixed_command_node", "fixed_command_node",
                          command_topic=topics.COMMAND),),
    color="tab:gray", order=90, in_main_job=False)
