"""Actuator and operating limits of the engine, defined once (the paper's Table "MPC constraints")."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    lo: float
    hi: float

    def clamp(self, x: float) -> float:
        return min(max(x, self.lo), self.hi)

    def contains(self, x: float) -> bool:
        return self.lo <= x <= self.hi


# Main injection quantity per cylinder per cycle [mg].
FQ_MG = Range(10.0, 80.0)
# Main start of injection [crank-angle degrees after TDC]; positive = retarded.
SOI_CAD_ATDC = Range(-2.0, 11.0)
# VGT rate [%]: 100 = vanes most closed (smallest turbine area, most boost).
VGT_PCT = Range(70.0, 100.0)
# Dynamometer speed range the model is meant for [rpm].
SPEED_RPM = Range(800.0, 2500.0)
# Torque demand a profile may ask for [N m]: full load of this engine is about 455 N m; a
# demand beyond this bound is a unit or typing error in the profile, not a load to follow.
TORQUE_REF_NM = Range(0.0, 600.0)
# Soft engine-out NOx limit used by the controllers [ppm].
NOX_LIMIT_PPM = 500.0

# The plant's safe state, where it ends a run that lost its command supervisor (no controller's
# command can reach it any more): least fuel, vanes fully open, SOI mid-range: torque, boost and
# peak pressure fall, nothing is left to over-fuel or over-boost the engine.
PLANT_SAFE_STATE = (FQ_MG.lo, 4.0, VGT_PCT.lo)
# A controller's safe command, what it sends while it has no good command of its own yet (a
# failed first solve, a refused first state): a moderate part load, SOI retarded for low NOx,
# vanes mid-range. Each controller's safe_* parameters default to it.
CONTROLLER_SAFE_COMMAND = (30.0, 6.0, 85.0)

# Pilot injection: fixed quantity, fixed offset before the main SOI (paper, section ESM).
PILOT_FQ_MG = 9.0
PILOT_ADVANCE_CAD = 8.0

ACTUATORS = {"fq_mg": FQ_MG, "soi_cad_atdc": SOI_CAD_ATDC, "vgt_pct": VGT_PCT}


def clamp_command(values) -> tuple[tuple[float, float, float], list[str]]:
    """(FQ, SOI, VGT) clamped to the actuator box, and a note for every actuator that moved."""
    out, notes = [], []
    for (name, rng), v in zip(ACTUATORS.items(), values):
        c = rng.clamp(v)
        if c != v:
            notes.append(f"{name} {v:g} clamped to {c:g}")
        out.append(c)
    return (out[0], out[1], out[2]), notes
