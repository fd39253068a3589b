"""Message helpers: stamps in sim time, and the one mapping between plain values and messages."""
from __future__ import annotations

import math
import time
from typing import Callable, Hashable, Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from engine_interfaces.msg import (ActuatorCommand, ControllerStatus, EngineMeasurement,
                                   TorqueReference)

from .levels import Level

# EngineMeasurement fields filled from the plant's per-cycle outputs (same names as the ESM's).
MEASUREMENT_PHYSICS_FIELDS = (
    "torque_nm", "p_man_pa", "nox_ppm", "p_exh_pa", "t_man_k", "t_exh_k", "turbo_speed_rpm",
    "air_lambda", "p_max_pa", "bsfc_g_per_kwh")
COMMAND_FIELDS = ("fq_mg", "soi_cad_atdc", "vgt_pct")


def stamp(t_s: float) -> Time:
    sec = math.floor(t_s)
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def seconds(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


def finite(x: float) -> float:
    """Messages carry plain floats; a non-finite physics value is sent as NaN, never raised on."""
    x = float(x)
    return x if math.isfinite(x) else float("nan")


def command(cycle: int, fq_mg: float, soi_cad_atdc: float, vgt_pct: float, source: str,
            t_s: float = 0.0, status: int = 0, held: bool = False,
            reason: str = "") -> ActuatorCommand:
    """status, held, reason: the sender's verdict on the command (ActuatorCommand version 3;
    status is a ControllerStatus level)."""
    msg = ActuatorCommand(cycle=int(cycle), fq_mg=float(fq_mg), soi_cad_atdc=float(soi_cad_atdc),
                          vgt_pct=float(vgt_pct), source=source, status=int(status),
                          held=bool(held), reason=reason)
    msg.header.stamp = stamp(t_s)
    return msg


def command_values(msg: ActuatorCommand) -> tuple[float, float, float]:
    return (msg.fq_mg, msg.soi_cad_atdc, msg.vgt_pct)


def measurement(cycle: int, t_s: float, speed_rpm: float, outputs: Mapping[str, float],
                applied: tuple[float, float, float], **flags) -> EngineMeasurement:
    msg = EngineMeasurement(cycle=int(cycle), speed_rpm=float(speed_rpm))
    msg.header.stamp = stamp(t_s)
    for name in MEASUREMENT_PHYSICS_FIELDS:
        setattr(msg, name, finite(outputs[name]))
    msg.fq_mg, msg.soi_cad_atdc, msg.vgt_pct = (float(v) for v in applied)
    for name, value in flags.items():
        setattr(msg, name, value)
    return msg


def reference(cycle: int, torque_ref_nm: float, speed_rpm: float, final: bool, profile: str,
              preview: list[float] | None = None, t_s: float = 0.0,
              speed_preview: list[float] | None = None) -> TorqueReference:
    msg = TorqueReference(cycle=int(cycle), torque_ref_nm=float(torque_ref_nm),
                          speed_rpm=float(speed_rpm), final=bool(final), profile=profile,
                          torque_ref_preview_nm=[float(v) for v in (preview or [])],
                          speed_preview_rpm=[float(v) for v in (speed_preview or [])])
    msg.header.stamp = stamp(t_s)
    return msg


def controller_status(cycle: int, controller: str, status: int = Level.OK,
                      reason: str = "", t_s: float = 0.0, **fields) -> ControllerStatus:
    msg = ControllerStatus(cycle=int(cycle), controller=controller, status=status, reason=reason)
    msg.header.stamp = stamp(t_s)
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


_LEVELS = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
           Level.ERROR: DiagnosticStatus.ERROR}


class DiagnosticsRate:
    """When a node publishes its /diagnostics status: as diagnostic_updater does, once a period
    (1 s of wall time by default) and at once when `key` (the level, or what a node reports on
    a change) differs from the last one published. Per cycle, a status costs a node more CPU to
    build and send than the decision it reports; nothing records it (the bag's topics are the
    per-cycle status topics), so a viewer sees each change as it happens and a heartbeat."""

    def __init__(self, period_s: float = 1.0, clock: Callable[[], float] = time.monotonic):
        self.period_s, self._clock = period_s, clock
        self._key: Hashable = object()   # the first call is a change
        self._next = -math.inf

    def due(self, key: Hashable) -> bool:
        now = self._clock()
        if key == self._key and now < self._next:
            return False
        self._key, self._next = key, now + self.period_s
        return True


def diagnostics(name: str, hardware_id: str, level: int, message: str,
                values: Mapping[str, object], t_s: float = 0.0) -> DiagnosticArray:
    """One DiagnosticStatus, as diagnostic_updater would publish it (level 0 OK, 1 WARN, 2 ERROR)."""
    status = DiagnosticStatus(level=_LEVELS.get(level, DiagnosticStatus.ERROR), name=name,
                              message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = stamp(t_s)
    return arr
