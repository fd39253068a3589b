"""The imitation controller's pure core (no rclpy): features -> policy -> actuator bounds, with a
hold on non-finite inputs that leaves the recurrent state untouched."""
from __future__ import annotations

import math
from dataclasses import dataclass

from engine_common.limits import ACTUATORS, CONTROLLER_SAFE_COMMAND

from .features import OUTPUT_NAMES, features
from .policy import NumpyPolicy, PolicyArtifact


_BOX = tuple(ACTUATORS.values())     # FQ, SOI, VGT ranges, in command order


@dataclass
class ImitationResult:
    u: tuple[float, float, float]   # command to send (fq_mg, soi_cad_atdc, vgt_pct)
    clipped: bool = False           # the policy's output left the actuator box and was clipped
    held: bool = False              # non-finite input: the last command (or the safe one) is sent
    reason: str = ""


class ImitationCore:
    """`step(measurement k, reference k+1)` -> command k+1."""

    def __init__(self, art: PolicyArtifact, safe=CONTROLLER_SAFE_COMMAND, backend: str = "auto"):
        """backend: 'compiled' (cpolicy, C), 'numpy', or 'auto': compiled where it builds here,
        else numpy with the reason in `backend_note`."""
        self.backend_note = ""
        self.policy = None
        if backend in ("auto", "compiled"):
            # the compiled policy is optional: built where a compiler is
            from .cpolicy import CompiledPolicy, available
            why = available()
            if why is None:
                self.policy = CompiledPolicy(art)
            elif backend == "compiled":
                raise RuntimeError(f"the compiled policy is not available: {why}")
            else:
                self.backend_note = f"compiled policy not available ({why}): numpy form"
        elif backend != "numpy":
            raise ValueError(f"backend must be auto, compiled or numpy, got {backend!r}")
        if self.policy is None:
            self.policy = NumpyPolicy(art)
        self.backend = "compiled" if self.policy.__class__.__name__ == "CompiledPolicy" \
            else "numpy"
        self.identity = art.identity
        self.safe = tuple(float(v) for v in safe)
        self.last: tuple[float, float, float] | None = None

    def reset(self) -> None:
        self.policy.reset()
        self.last = None

    def step(self, torque_nm: float, nox_ppm: float, p_man_pa: float, torque_ref_next_nm: float,
             speed_next_rpm: float) -> ImitationResult:
        x = features(torque_nm, nox_ppm, p_man_pa, torque_ref_next_nm, speed_next_rpm)
        if not all(map(math.isfinite, x)):
            bad = [n for n, v in zip(("torque_nm", "nox_ppm", "p_man_pa", "torque_ref_nm",
                                      "speed_rpm"),
                                     (torque_nm, nox_ppm, p_man_pa, torque_ref_next_nm,
                                      speed_next_rpm)) if not math.isfinite(v)]
            u = self.last if self.last is not None else self.safe
            what = "last" if self.last is not None else "safe"
            return ImitationResult(u, held=True,
                                   reason=f"non-finite input ({', '.join(bad)}): holding the "
                                          f"{what} command")
        raw = tuple(self.policy.step(x).tolist())
        # the actuator box of engine_common.limits, without clamp_command's notes: the reason
        # below is the one this core reports, built only when an output was clipped
        u = tuple(min(max(v, r.lo), r.hi) for v, r in zip(raw, _BOX))
        self.last = u
        if u != raw:
            parts = [f"{n} {r:.3g} -> {c:g}" for n, r, c in zip(OUTPUT_NAMES, raw, u) if r != c]
            return ImitationResult(u, clipped=True, reason="clipped to bounds: " + ", ".join(parts))
        return ImitationResult(u)
