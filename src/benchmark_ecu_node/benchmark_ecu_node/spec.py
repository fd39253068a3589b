"""The benchmark ECU as a controller of the closed-loop graph (entry point
`engine-mpc.controllers`)."""
from engine_common.loopgraph import ControllerNode, ControllerSpec

ECU = ControllerSpec(
    name="ecu", label="Benchmark ECU", package="benchmark_ecu_node",
    nodes=(ControllerNode("benchmark_ecu_node", "benchmark_ecu_node", options=("maps_file",)),),
    color="black", order=0)
