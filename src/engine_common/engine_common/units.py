"""Unit conversions and engine-cycle timing, defined once."""
import math

PA_PER_BAR = 1.0e5
PA_PER_KPA = 1.0e3


def cycle_period_s(speed_rpm: float) -> float:
    """One four-stroke engine cycle (720 CAD) lasts two revolutions: 120 / n seconds."""
    return 120.0 / speed_rpm


def rpm_to_rad_s(speed_rpm: float) -> float:
    return speed_rpm * 2.0 * math.pi / 60.0
