"""The benchmark ECU's pure core: feed-forward map look-up, as a production ECU does it.

command k+1 = maps(speed of reference k+1, torque demand of reference k+1): no torque feedback.
Two optional corrections (off by default), each applied after the base look-up:

- intake temperature: SOI is retarded by `soi_per_k` CAD per kelvin the measured intake-manifold
  temperature lies above the one recorded at calibration (table t_man_ref_k) and advanced when it
  lies below. A hotter charge ignites earlier and burns hotter (more NOx); the retard holds NOx
  near its calibrated value.
- ambient pressure: the full-load (smoke-limit) FQ is scaled by p_amb / p_amb at calibration, so
  that at altitude (less air per cycle) the engine does not fuel past its lambda limit.
"""
from __future__ import annotations

from dataclasses import dataclass

from engine_common.limits import clamp_command

from .maps import EcuMaps

SOI_PER_K = 0.05          # CAD of retard per K of intake-temperature excess
P_AMB_REF_PA = 101_325.0  # ambient pressure the maps were calibrated at (the ESM's)


@dataclass(frozen=True)
class Corrections:
    intake_temperature: bool = False
    ambient_pressure: bool = False
    soi_per_k: float = SOI_PER_K
    p_amb_ref_pa: float = P_AMB_REF_PA


class BenchmarkEcu:
    def __init__(self, maps: EcuMaps, corrections: Corrections | None = None):
        self.maps = maps
        self.corr = corrections or Corrections()
        self._fq, self._soi, self._vgt = maps.fq, maps.soi, maps.vgt
        self._tref = maps.t_man_ref

    @property
    def calibration(self) -> str:
        return self.maps.hash

    def command(self, speed_rpm: float, torque_demand_nm: float, t_man_k: float | None = None,
                p_amb_pa: float | None = None) -> tuple[float, float, float]:
        """(fq_mg, soi_cad_atdc, vgt_pct) for one cycle."""
        fq = self._fq(speed_rpm, torque_demand_nm)
        corr = self.corr
        if corr.ambient_pressure and p_amb_pa is not None and p_amb_pa < corr.p_amb_ref_pa:
            cap = self.maps.full_load_fq(speed_rpm) * (p_amb_pa / corr.p_amb_ref_pa)
            if fq > cap:
                fq = cap
        soi = self._soi(speed_rpm, fq)
        vgt = self._vgt(speed_rpm, fq)
        if corr.intake_temperature and t_man_k is not None and t_man_k == t_man_k:
            soi += corr.soi_per_k * (t_man_k - self._tref(speed_rpm, fq))
        # the tables lie inside the actuator box; a correction may push SOI/FQ out of it
        return clamp_command((fq, soi, vgt))[0]
