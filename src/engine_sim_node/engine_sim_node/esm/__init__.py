"""Physics-based engine simulation model (ESM) of a 4.5 L 4-cylinder VGT diesel (Cummins QSB4.5 class).

Mean-value air path (Wahlstrom & Eriksson 2011, no EGR) coupled once per engine cycle to a
crank-angle resolved closed-cycle model with Zeldovich NOx. See docs/esm.md.
"""
from .params import EngineParams
from .model import (BatchEngineModel, EngineModel, EngineOutputs, OUTPUT_NAMES, STATE_NAMES,
                    N_STATE, clamp_inputs)

__all__ = ["EngineModel", "BatchEngineModel", "EngineOutputs", "EngineParams", "OUTPUT_NAMES",
           "STATE_NAMES", "N_STATE", "clamp_inputs"]
