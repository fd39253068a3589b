"""The benchmark ECU as a controller of the closed-loop graph (entry point
`engine-mpc.controllers`)."""
from engine_common.loopgraph import Baseline, ControllerNode, ControllerSpec


def _unavailable(options: dict) -> str:
    # verified as the node will load it: a damaged map file is refused before the graph starts
    from .maps import MapError, load_maps
    try:
        load_maps(options.get("maps_file") or None)
    except MapError as exc:
        return str(exc)
    return ""

ECU = ControllerSpec(
    name="ecu", label="Benchmark ECU", package="benchmark_ecu_node",
    nodes=(ControllerNode("benchmark_ecu_node", "benchmark_ecu_node", options=("maps_file",)),),
    color="black", order=0, unavailable=_unavailable,
    option_help=(("maps_file", "benchmark ECU map file (default: the committed maps)"),),
    baseline=Baseline("Change vs the benchmark ECU (Table \"Percentage of improvement\")", "BM",
                      "change_vs_benchmark.csv"))
