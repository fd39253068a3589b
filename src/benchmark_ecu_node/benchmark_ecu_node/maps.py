"""Calibration maps of the benchmark ECU: 2-D tables, their bilinear look-up, and the map file.

Pure Python (no numpy, no rclpy): the ECU core runs on plain floats so one look-up costs a few
microseconds. The file is YAML written by `engine-mpc calibrate-ecu`; its content hash names the
calibration every result is measured against, and a file whose hash does not match is refused.
"""
from __future__ import annotations

import hashlib
import json
import math
from bisect import bisect_right
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import yaml

from engine_common.limits import ACTUATORS

FORMAT = "engine-mpc/ecu-maps/1"
# name -> (x axis name, y axis name, unit of the values)
MAP_AXES = {
    "fq_mg": ("speed_rpm", "torque_demand_nm", "mg/cycle/cyl"),
    "soi_cad_atdc": ("speed_rpm", "fq_mg", "CAD aTDC"),
    "vgt_pct": ("speed_rpm", "fq_mg", "%"),
    "t_man_ref_k": ("speed_rpm", "fq_mg", "K"),
}
REQUIRED_MAPS = tuple(MAP_AXES)


class MapError(ValueError):
    """A map file that cannot be used; the message says where and what is wrong."""


def default_maps_path() -> Path:
    return Path(str(resources.files("benchmark_ecu_node") / "maps" / "ecu_maps.yaml"))


def _axis_index(axis: tuple[float, ...], v: float) -> tuple[int, float]:
    """Cell index and fraction in it; clamped to the table edges."""
    if v <= axis[0]:
        return 0, 0.0
    last = len(axis) - 1
    if v >= axis[last]:
        return last - 1, 1.0
    i = bisect_right(axis, v) - 1
    return i, (v - axis[i]) / (axis[i + 1] - axis[i])


@dataclass(frozen=True)
class Table2D:
    """values[i][j] at (x[i], y[j]); bilinear inside, held at the edge value outside."""

    name: str
    x: tuple[float, ...]
    y: tuple[float, ...]
    values: tuple[tuple[float, ...], ...]

    def __call__(self, x: float, y: float) -> float:
        i, tx = _axis_index(self.x, x)
        j, ty = _axis_index(self.y, y)
        r0, r1 = self.values[i], self.values[i + 1]
        # written as weights, not a + (b - a) t: exact table values at every node, edges included
        uy = 1.0 - ty
        a = r0[j] * uy + r0[j + 1] * ty
        b = r1[j] * uy + r1[j + 1] * ty
        return a * (1.0 - tx) + b * tx

    @classmethod
    def from_dict(cls, name: str, d: object, where: str) -> "Table2D":
        if not isinstance(d, dict):
            raise MapError(f"{where}: expected a mapping with x, y and values")
        for key in ("x", "y", "values"):
            if key not in d:
                raise MapError(f"{where}: missing '{key}'")
        x = _axis(d["x"], f"{where}.x")
        y = _axis(d["y"], f"{where}.y")
        rows = d["values"]
        if not isinstance(rows, list) or len(rows) != len(x):
            n = len(rows) if isinstance(rows, list) else "no"
            raise MapError(f"{where}.values: {n} rows, expected {len(x)} (one per x value)")
        values = []
        for i, row in enumerate(rows):
            if not isinstance(row, list) or len(row) != len(y):
                n = len(row) if isinstance(row, list) else "no"
                raise MapError(f"{where}.values[{i}]: {n} values, expected {len(y)} "
                               "(one per y value)")
            values.append(tuple(_number(v, f"{where}.values[{i}][{j}]") for j, v in enumerate(row)))
        return cls(name, x, y, tuple(values))

    def to_dict(self) -> dict:
        xn, yn, unit = MAP_AXES.get(self.name, ("x", "y", ""))
        return {"x_name": xn, "y_name": yn, "unit": unit, "x": list(self.x), "y": list(self.y),
                "values": [list(r) for r in self.values]}


def _number(v: object, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MapError(f"{where}: not a number: {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise MapError(f"{where}: not finite: {v!r}")
    return v


def _axis(v: object, where: str) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) < 2:
        raise MapError(f"{where}: an axis needs a list of at least 2 values")
    a = tuple(_number(x, f"{where}[{i}]") for i, x in enumerate(v))
    for i in range(1, len(a)):
        if not a[i] > a[i - 1]:
            raise MapError(f"{where}: axis must increase strictly, but [{i - 1}]={a[i - 1]:g} "
                           f">= [{i}]={a[i]:g}")
    return a


def content_hash(doc: dict) -> str:
    """sha256 of the canonical JSON of everything in the file but the hash itself (16 hex)."""
    body = {k: v for k, v in doc.items() if k != "hash"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class EcuMaps:
    """The tables the ECU runs on, the full-load FQ per speed, and the file's identity."""

    fq: Table2D
    soi: Table2D
    vgt: Table2D
    t_man_ref: Table2D
    full_load_speed_rpm: tuple[float, ...]
    full_load_fq_mg: tuple[float, ...]
    hash: str
    doc: dict
    path: str = ""

    @classmethod
    def from_doc(cls, doc: object, where: str = "map file") -> "EcuMaps":
        if not isinstance(doc, dict):
            raise MapError(f"{where}: not a YAML mapping")
        if doc.get("format") != FORMAT:
            raise MapError(f"{where}: format must be '{FORMAT}', got {doc.get('format')!r}")
        for key in ("hash", "maps", "full_load", "settings"):
            if key not in doc:
                raise MapError(f"{where}: missing '{key}'")
        maps = doc["maps"]
        if not isinstance(maps, dict):
            raise MapError(f"{where}: 'maps' must be a mapping of tables")
        missing = [m for m in REQUIRED_MAPS if m not in maps]
        if missing:
            raise MapError(f"{where}: incomplete: missing map(s) {', '.join(missing)}")
        tables = {m: Table2D.from_dict(m, maps[m], f"{where}: maps.{m}") for m in REQUIRED_MAPS}
        for m in ("soi_cad_atdc", "vgt_pct", "t_man_ref_k"):
            if tables[m].x != tables["fq_mg"].x:
                raise MapError(f"{where}: maps.{m}.x must equal maps.fq_mg.x (same speed axis)")
        for m in ("fq_mg", "soi_cad_atdc", "vgt_pct"):
            rng = ACTUATORS[m]
            for i, row in enumerate(tables[m].values):
                for j, v in enumerate(row):
                    if not rng.contains(v):
                        raise MapError(f"{where}: maps.{m}.values[{i}][{j}] = {v:g} outside the "
                                       f"actuator range {rng.lo:g}..{rng.hi:g}")
        fl = doc["full_load"]
        if not isinstance(fl, dict) or "speed_rpm" not in fl or "fq_mg" not in fl:
            raise MapError(f"{where}: full_load needs speed_rpm and fq_mg")
        fl_n = _axis(fl["speed_rpm"], f"{where}: full_load.speed_rpm")
        fl_fq = fl["fq_mg"]
        if not isinstance(fl_fq, list) or len(fl_fq) != len(fl_n):
            raise MapError(f"{where}: full_load.fq_mg must have one value per speed ({len(fl_n)})")
        fl_fq = tuple(_number(v, f"{where}: full_load.fq_mg[{i}]") for i, v in enumerate(fl_fq))
        h = content_hash(doc)
        if doc["hash"] != h:
            raise MapError(f"{where}: content hash mismatch: file says {doc['hash']!r}, content "
                           f"hashes to {h!r} (edited by hand? re-run engine-mpc calibrate-ecu)")
        return cls(tables["fq_mg"], tables["soi_cad_atdc"], tables["vgt_pct"],
                   tables["t_man_ref_k"], fl_n, fl_fq, h, doc)

    def full_load_fq(self, speed_rpm: float) -> float:
        i, t = _axis_index(self.full_load_speed_rpm, speed_rpm)
        return self.full_load_fq_mg[i] * (1.0 - t) + self.full_load_fq_mg[i + 1] * t


# libyaml's parser where PyYAML has it: the same documents (its scalars are constructed by the
# same Python code), a tenth of the pure-Python parser's 0.1 s of CPU for the committed maps,
# which every ECU node and every `engine-mpc run` reads at its start
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load_maps(path: str | Path | None = None) -> EcuMaps:
    """Read and check a map file (default: the committed calibration)."""
    path = Path(path) if path else default_maps_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise MapError(f"{path}: cannot read map file: {exc.strerror}") from None
    try:
        doc = yaml.load(text, Loader=_LOADER)
    except yaml.YAMLError as exc:
        raise MapError(f"{path}: not valid YAML: {exc}") from None
    maps = EcuMaps.from_doc(doc, str(path))
    return EcuMaps(maps.fq, maps.soi, maps.vgt, maps.t_man_ref, maps.full_load_speed_rpm,
                   maps.full_load_fq_mg, maps.hash, maps.doc, str(path))


HEADER = """\
# Benchmark ECU calibration maps (engine-mpc). Written by `engine-mpc calibrate-ecu`; do not edit:
# the loader refuses a file whose content no longer matches `hash`. See docs/ecu.md.
# Tables: values[i][j] is the value at x[i] (speed_rpm), y[j]; bilinear between nodes, held at
# the edge value outside the axes.
"""


def dump_doc(doc: dict, path: str | Path) -> None:
    """Write a map document (with its hash) as YAML: one table row per line."""
    body = {k: v for k, v in doc.items() if k not in ("format", "hash")}
    body = {"format": FORMAT, **body}
    doc = {"format": FORMAT, "hash": content_hash(body), **body}
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=10_000)
    Path(path).write_text(HEADER + text)
