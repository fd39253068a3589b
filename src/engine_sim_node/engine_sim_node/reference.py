"""Torque/speed reference profiles and the reference player's pure core (no rclpy).

A profile holds rows for cycles 0..N: row 0 is the operating point the run starts from (the plant
settles there), rows 1..N are the demand of the N cycles of the run. Reference k+1 is published on
measurement k; the one for cycle N is flagged final.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from engine_common.limits import SPEED_RPM, TORQUE_REF_NM

CSV_HEADER = ("cycle", "torque_ref_nm", "speed_rpm")
BUILTIN = ("paper_1500", "paper_1200", "random")
PAPER_CYCLES = 1476            # cycles of each paper run (Table "Proposed MPC ... results")
TORQUE_RANGE_NM = (120.0, 320.0)
RANDOM_SPEED_RPM = (1200.0, 1800.0)


class ProfileError(ValueError):
    """A profile file or argument that cannot be used; the message names the line."""


@dataclass(frozen=True)
class Profile:
    name: str
    torque_ref_nm: np.ndarray   # (N+1,)
    speed_rpm: np.ndarray       # (N+1,)

    @property
    def cycles(self) -> int:
        """Number of cycles of the run (row 0 is the start)."""
        return len(self.torque_ref_nm) - 1

    def truncated(self, cycles: int) -> "Profile":
        if cycles < 1:
            raise ProfileError("a run needs at least one cycle")
        n = min(cycles, self.cycles) + 1
        return Profile(self.name, self.torque_ref_nm[:n].copy(), self.speed_rpm[:n].copy())

    def to_csv(self, path: str | Path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(CSV_HEADER)
            for k, (t, n) in enumerate(zip(self.torque_ref_nm, self.speed_rpm)):
                w.writerow([k, f"{t:.3f}", f"{n:.3f}"])


def load_csv(path: str | Path, name: str | None = None) -> Profile:
    """Read `cycle,torque_ref_nm,speed_rpm` rows; cycles must run 0, 1, 2, ... without gaps."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")   # a spreadsheet's BOM is no header error
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read profile: {exc.strerror}") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or tuple(c.strip() for c in rows[0]) != CSV_HEADER:
        raise ProfileError(f"{path}:1: header must be '{','.join(CSV_HEADER)}'")
    torque, speed = [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 3:
            raise ProfileError(f"{path}:{lineno}: expected 3 columns, got {len(row)}")
        try:
            cycle, t, n = int(row[0]), float(row[1]), float(row[2])
        except ValueError:
            raise ProfileError(f"{path}:{lineno}: not a number in {row!r}") from None
        if cycle != len(torque):
            raise ProfileError(f"{path}:{lineno}: cycle {cycle} out of order, expected {len(torque)}")
        if not (math.isfinite(t) and TORQUE_REF_NM.contains(t)):
            raise ProfileError(f"{path}:{lineno}: torque_ref_nm must lie in "
                               f"{TORQUE_REF_NM.lo:g}..{TORQUE_REF_NM.hi:g} N m, got {t:g}")
        if not (math.isfinite(n) and SPEED_RPM.contains(n)):
            raise ProfileError(f"{path}:{lineno}: speed_rpm must lie in "
                               f"{SPEED_RPM.lo:g}..{SPEED_RPM.hi:g}, got {n}")
        torque.append(t)
        speed.append(n)
    if len(torque) < 2:
        raise ProfileError(f"{path}: a profile needs the start row 0 and at least one cycle")
    return Profile(name or path.stem, np.array(torque), np.array(speed))


def _steps(rng: np.random.Generator, cycles: int, dwell: tuple[int, int],
           must_step_in: tuple[tuple[int, int], ...]) -> np.ndarray:
    """Cycle indices where the torque demand steps, with dwells in `dwell` and at least one step
    inside each `must_step_in` window."""
    while True:
        edges, k = [], 0
        while True:
            k += int(rng.integers(dwell[0], dwell[1] + 1))
            if k > cycles - dwell[0]:  # the last dwell is no shorter than the others
                break
            edges.append(k)
        if all(any(lo <= e <= hi for e in edges) for lo, hi in must_step_in):
            return np.array(edges)


def paper_profile(speed_rpm: float, seed: int, name: str) -> Profile:
    """Torque steps within 120-320 N m at a fixed speed, dwells of 50-150 cycles, with steps inside
    cycles 800-1050 and 450-650 (where the paper's figures zoom in)."""
    rng = np.random.default_rng(seed)
    edges = _steps(rng, PAPER_CYCLES, (50, 150), ((800, 1050), (450, 650)))
    torque = np.empty(PAPER_CYCLES + 1)
    level = rng.uniform(*TORQUE_RANGE_NM)
    start = 0
    for e in list(edges) + [PAPER_CYCLES + 1]:
        torque[start:e] = level
        # a real step: at least 40 N m away from the previous level
        new = level
        while abs(new - level) < 40.0:
            new = rng.uniform(*TORQUE_RANGE_NM)
        level, start = new, e
    return Profile(name, np.round(torque, 1), np.full(PAPER_CYCLES + 1, float(speed_rpm)))


def random_profile(seed: int, cycles: int, name: str = "random") -> Profile:
    """Seeded random torque steps 120-320 N m and speed changes 1200-1800 rpm (imitation data)."""
    rng = np.random.default_rng(seed)
    torque = np.empty(cycles + 1)
    speed = np.empty(cycles + 1)
    k = 0
    t, n = rng.uniform(*TORQUE_RANGE_NM), rng.uniform(*RANDOM_SPEED_RPM)
    next_speed = int(rng.integers(100, 400))
    while k <= cycles:
        dwell = int(rng.integers(20, 150))
        torque[k:k + dwell] = t
        t = rng.uniform(*TORQUE_RANGE_NM)
        k += dwell
    k = 0
    while k <= cycles:
        speed[k:k + next_speed] = n
        n = rng.uniform(*RANDOM_SPEED_RPM)
        k += next_speed
        next_speed = int(rng.integers(100, 400))
    return Profile(name, np.round(torque, 1), np.round(speed, 0))


def builtin_path(name: str) -> Path:
    return Path(str(resources.files("engine_sim_node") / "profiles" / f"{name}.csv"))


def load(spec: str, cycles: int | None = None, seed: int = 0) -> Profile:
    """A built-in profile name (`paper_1500`, `paper_1200`, `random`) or a CSV file path."""
    if spec == "random":
        prof = random_profile(seed, cycles or PAPER_CYCLES)
    elif spec in BUILTIN:
        prof = load_csv(builtin_path(spec), spec)
    elif spec.endswith(".csv") or Path(spec).exists():
        prof = load_csv(spec)
    else:
        raise ProfileError(f"unknown profile '{spec}': use one of {', '.join(BUILTIN)} "
                           "or a CSV file (cycle,torque_ref_nm,speed_rpm)")
    return prof.truncated(cycles) if cycles else prof


class ReferencePlayer:
    """Reference k for a run: demand, speed, final flag and an optional preview."""

    def __init__(self, profile: Profile, preview: int = 0):
        if preview < 0:
            raise ProfileError("preview length must be >= 0")
        self.profile, self.preview = profile, preview

    def at(self, cycle: int) -> tuple[float, float, bool, list[float]]:
        p = self.profile
        if not 0 <= cycle <= p.cycles:
            raise IndexError(f"cycle {cycle} outside the profile (0..{p.cycles})")
        # past the end the preview repeats the last demand, as a driver would keep it
        idx = [min(cycle + i, p.cycles) for i in range(1, self.preview + 1)]
        return (float(p.torque_ref_nm[cycle]), float(p.speed_rpm[cycle]), cycle == p.cycles,
                [float(p.torque_ref_nm[i]) for i in idx])


def write_builtin_profiles(folder: str | Path) -> None:
    """Regenerate the committed paper profiles (fixed seeds)."""
    folder = Path(folder)
    paper_profile(1500.0, 1500, "paper_1500").to_csv(folder / "paper_1500.csv")
    paper_profile(1200.0, 1200, "paper_1200").to_csv(folder / "paper_1200.csv")


if __name__ == "__main__":
    write_builtin_profiles(Path(__file__).parent / "profiles")
