"""`engine-mpc bench TARGET`: the project's benchmarks, one per component."""
from __future__ import annotations

import importlib
import sys

TARGETS = {
    "nmpc": "nmpc_node.bench:main",
    "imitation": "imitation_node.bench:main",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: engine-mpc bench TARGET [options]\n\ntargets: " + ", ".join(TARGETS))
        return 0
    if argv[0] not in TARGETS:
        print(f"engine-mpc bench: unknown target '{argv[0]}' (one of {', '.join(TARGETS)})",
              file=sys.stderr)
        return 2
    module, func = TARGETS[argv[0]].split(":")
    return int(getattr(importlib.import_module(module), func)(argv[1:]) or 0)
