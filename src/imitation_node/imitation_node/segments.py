"""The imitation data's runs: where each starts, and the reference profile of a segment of a
given engine time (shared by the recorded segments, `collect`, and the DAgger rounds)."""
from __future__ import annotations

import numpy as np

from engine_common.units import cycle_period_s
from engine_sim_node.reference import load

START = (40.0, 4.0, 85.0)       # the plant's initial steady state, as the NMPC graph tests use


def profile_for_seconds(seconds: float, seed: int, search: int = 80):
    """The `random` profile (seed) whose cycles add up to `seconds` of engine time.

    The profile's draws depend on its length, so the cycle counts near seconds / (mean period)
    are tried and the one whose engine time comes closest wins."""
    def duration(n):
        prof = load("random", cycles=n, seed=seed)
        return prof, float(np.sum(120.0 / prof.speed_rpm[1:]))
    prof, dur = duration(max(1, int(round(seconds / cycle_period_s(1500.0)))))
    n0 = max(1, int(round(seconds / (dur / prof.cycles))))
    best = min((duration(n) for n in range(max(1, n0 - search), n0 + search + 1)),
               key=lambda pd: abs(pd[1] - seconds))
    return best
