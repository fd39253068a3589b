"""`engine-mpc bench TARGET`: the project's benchmarks, one per component.

Each package registers its benchmarks in the entry-point group `engine-mpc.bench`.
"""
from __future__ import annotations

import sys

from .cli import dispatch

GROUP = "engine-mpc.bench"


def main(argv: list[str] | None = None) -> int:
    """benchmarks of the components (bench nmpc: solver comparison; bench imitation: timing)"""
    return dispatch("engine-mpc bench", GROUP, list(sys.argv[1:] if argv is None else argv),
                    what="TARGET")
