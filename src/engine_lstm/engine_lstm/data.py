"""Data-set access for the LSTM: the paper's split and sequence windows within segments."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .artifact import file_sha256


@dataclass
class Dataset:
    u: np.ndarray          # (N, 3) fq, soi, vgt  (or 4 with speed)
    y: np.ndarray          # (N, 3) torque, p_man, nox
    speed_rpm: np.ndarray
    segment: np.ndarray
    sha256: str
    settings: dict

    def inputs(self, speed_input: bool) -> np.ndarray:
        return np.column_stack([self.u, self.speed_rpm]) if speed_input else self.u

    def split(self, train_fraction: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
        """Row masks: the first 80 % of rows train, the rest validate (the paper's split), cut at
        a segment boundary so that no window straddles the two."""
        n = len(self.u)
        cut = int(round(train_fraction * n))
        seg_at_cut = self.segment[min(cut, n - 1)]
        # move the cut to the start of the segment it falls in
        cut = int(np.argmax(self.segment == seg_at_cut)) if cut < n else n
        train = np.zeros(n, dtype=bool)
        train[:cut] = True
        return train, ~train


def load_dataset(path: str | Path) -> Dataset:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such data set (make one with `engine-mpc datagen`)")
    d = np.load(path, allow_pickle=False)
    missing = [k for k in ("u", "y", "speed_rpm", "segment") if k not in d.files]
    if missing:
        raise ValueError(f"{path}: not an ESM data set, missing {missing}")
    settings = json.loads(str(d["settings_json"])) if "settings_json" in d.files else {}
    return Dataset(d["u"].astype(float), d["y"].astype(float), d["speed_rpm"].astype(float),
                   d["segment"].astype(int), file_sha256(path), settings)


def windows(mask: np.ndarray, segment: np.ndarray, length: int, stride: int) -> np.ndarray:
    """Start indices of windows of `length` rows inside one segment and inside `mask`."""
    starts = []
    idx = np.nonzero(mask)[0]
    if len(idx) == 0:
        return np.array([], dtype=int)
    for seg in np.unique(segment[idx]):
        rows = idx[segment[idx] == seg]
        lo, hi = rows[0], rows[-1] + 1
        if hi - lo < length:
            continue
        s = list(range(lo, hi - length + 1, stride))
        if s[-1] != hi - length:
            s.append(hi - length)   # cover the segment's tail too
        starts += s
    return np.array(starts, dtype=int)
