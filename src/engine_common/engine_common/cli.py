"""`engine-mpc`: one umbrella command for the project's tools, each a subcommand.

Subcommands live in their own packages; they are imported only when called so that
`engine-mpc --help` stays fast and a missing optional package does not break the others.
"""
from __future__ import annotations

import importlib
import sys

# name -> (module:function, one-line help). The function takes argv (list of str), returns an int.
COMMANDS: dict[str, tuple[str, str]] = {
    "esm-map": ("engine_sim_node.esm_map:main", "steady-state map of the engine simulation model"),
    "datagen": ("engine_sim_node.datagen:main", "APRBS data set from the engine simulation model"),
    "demo": ("engine_sim_node.demo:main", "short closed-loop demo of the plant with a fixed command"),
    "launch": ("engine_common.launch:main", "run a graph from a ROS 2 launch YAML file"),
    "topic": ("engine_common.introspect:topic_main", "list, inspect, echo and time topics"),
    "node": ("engine_common.introspect:node_main", "list the nodes of the graph"),
    "param": ("engine_common.introspect:param_main", "list, get and set node parameters"),
    "bag": ("engine_common.bag.cli:main", "record, play, inspect and repair rosbag2 (MCAP) bags"),
    "train-model": ("nmpc_node.lstm.train:main", "train the two-level LSTM engine model"),
    "eval-model": ("nmpc_node.lstm.evaluate:main", "NRMSE of the LSTM model against the ESM"),
    "bench": ("engine_common.bench:main", "benchmarks (bench nmpc: solver comparison)"),
    "calibrate-ecu": ("benchmark_ecu_node.calibrate:main",
                      "calibrate the benchmark ECU's feed-forward maps on the ESM"),
    "collect-imitation": ("imitation_node.collect:main",
                          "run the NMPC graph on random references, record bags, export the table"),
    "train-imitation": ("imitation_node.train:main",
                        "train the imitation policy (an LSTM clone of the NMPC)"),
    "eval-imitation": ("imitation_node.evaluate:main",
                       "NRMSE of the imitation policy; closed loop against the NMPC"),
    "compare": ("engine_common.compare:main",
                "the paper's comparison tables and figures from closed-loop bags"),
    "run": ("engine_common.runner:main",
            "the main job: closed-loop runs of every controller on each profile, then compare"),
    "reproduce": ("engine_common.reproduce:main",
                  "rebuild every artifact from nothing: data, model, ECU maps, runs (resumable)"),
}


def _usage() -> str:
    width = max(len(n) for n in COMMANDS)
    lines = ["usage: engine-mpc COMMAND [args...]", "", "commands:"]
    lines += [f"  {n:<{width}}  {h}" for n, (_, h) in COMMANDS.items()]
    lines += ["", "engine-mpc COMMAND --help shows the options of one command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"engine-mpc: unknown command '{name}'\n\n{_usage()}", file=sys.stderr)
        return 2
    module, func = COMMANDS[name][0].split(":")
    rc = getattr(importlib.import_module(module), func)(rest)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
