"""QoS profiles and bag metadata as rosbag2 Jazzy writes them (yaml-cpp block style, v9)."""
from __future__ import annotations

import re

import yaml

from .errors import BagError

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_INFINITE_NS = 9223372036854775807
_PLAIN = re.compile(r"^[A-Za-z0-9_./][A-Za-z0-9_./ :-]*$")


def _scalar(v) -> str:
    if v is None:
        return "~"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return str(v)
    s = str(v)
    if s == "":
        return '""'
    if _PLAIN.match(s) and s.strip() == s and s.lower() not in ("true", "false", "null", "~", "yes", "no") \
            and not re.fullmatch(r"[-+]?[0-9.eE]+", s) and ": " not in s:
        return s
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def dump(node, indent: int = 0) -> str:
    """A small yaml-cpp-like emitter: maps `key: value`, sequences of maps as `- key: ...`
    indented under their key, empty maps as `~`/`{}`, empty lists as `[]`."""
    lines: list[str] = []
    _emit(node, indent, lines)
    return "\n".join(lines) + "\n"


def _emit(node, indent: int, lines: list[str], prefix: str = "") -> None:
    pad = " " * indent
    if isinstance(node, dict):
        first = True
        for k, v in node.items():
            lead = (prefix if first else " " * len(prefix)) if prefix else ""
            head = pad + lead + f"{k}:" if not prefix else (pad + lead + f"{k}:")
            first = False
            if isinstance(v, dict) and v:
                lines.append(head)
                _emit(v, indent + len(prefix) + 2, lines)
            elif isinstance(v, list) and v:
                lines.append(head)
                _emit(v, indent + len(prefix) + 2, lines)
            elif isinstance(v, list):
                lines.append(head + " []")
            elif isinstance(v, dict):
                lines.append(head + " {}")
            else:
                lines.append(head + " " + _scalar(v))
    elif isinstance(node, list):
        for item in node:
            if isinstance(item, dict) and item:
                _emit(item, indent, lines, prefix="- ")
            else:
                lines.append(pad + "- " + _scalar(item))
    else:
        lines.append(pad + _scalar(node))


# -- QoS ----------------------------------------------------------------------------------
def _duration(ns: int) -> dict:
    ns = int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy_name(policy) -> str:
    name = getattr(policy, "name", str(policy)).lower()
    return "unknown" if name in ("", "unknown") else name


def qos_to_dict(q) -> dict:
    """An rclpy QoSProfile as a rosbag2 v9 profile (history/reliability/... as rmw strings)."""
    return {
        "history": _policy_name(q.history),
        "depth": int(q.depth),
        "reliability": _policy_name(q.reliability),
        "durability": _policy_name(q.durability),
        "deadline": _duration(q.deadline.nanoseconds),
        "lifespan": _duration(q.lifespan.nanoseconds),
        "liveliness": _policy_name(q.liveliness),
        "liveliness_lease_duration": _duration(q.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: list[dict]) -> str:
    """The `offered_qos_profiles` channel metadata string (YAML::Dump of the sequence)."""
    return dump(profiles).rstrip("\n") if profiles else "[]"


def load_qos_profiles(value) -> list[dict]:
    """Profiles from channel metadata (a YAML string) or metadata.yaml (a list)."""
    if isinstance(value, str):
        if not value.strip():
            return []
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagError(f"unreadable offered_qos_profiles: {exc}") from None
    return [dict(p) for p in (value or []) if isinstance(p, dict)]


def profile_to_qos(profiles: list[dict], min_depth: int = 100):
    """rosbag2's adapt_offer_to_recorded_offers: the recorded offer when the publishers agree on
    what matters for compatibility, else the default. History as rosbag2's default (keep last),
    with a depth large enough that a lockstep replay loses nothing."""
    # rclpy is for the QoS objects alone: the YAML format itself is pure
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(10, min_depth))
    if not profiles:
        return q
    keys = ("reliability", "durability", "deadline", "liveliness", "liveliness_lease_duration")
    if any(any(p.get(k) != profiles[0].get(k) for k in keys) for p in profiles[1:]):
        return q
    p = profiles[0]

    def enum(cls, v):
        if isinstance(v, int):
            return cls(v)
        try:
            return cls[str(v).upper()]
        except KeyError:
            return cls.SYSTEM_DEFAULT

    def dur(d):
        if not isinstance(d, dict):
            return Duration()
        ns = int(d.get("sec", 0)) * 1_000_000_000 + int(d.get("nsec", 0))
        return Duration(nanoseconds=min(ns, _INFINITE_NS))

    q.reliability = enum(ReliabilityPolicy, p.get("reliability", "reliable"))
    q.durability = enum(DurabilityPolicy, p.get("durability", "volatile"))
    q.liveliness = enum(LivelinessPolicy, p.get("liveliness", "system_default"))
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        d = dur(p.get(name))
        if d.nanoseconds not in (0, _INFINITE_NS):
            setattr(q, name, d)
    return q


# -- metadata.yaml --------------------------------------------------------------------------
def bag_metadata(file_name: str, topics: list[dict], start_ns: int, end_ns: int,
                 count: int, custom_data: dict | None = None,
                 files: list[dict] | None = None) -> dict:
    """The `rosbag2_bagfile_information` mapping (BagMetadata, version 9).

    `topics`: dicts with name, type, serialization_format, offered_qos_profiles (list of dicts),
    type_description_hash, message_count. `custom_data`: rosbag2's string map (the project
    writes its numerics fingerprint there). `files`: a split bag's files in order, dicts with
    path, start_ns, end_ns, count (default: `file_name` alone, holding everything)."""
    duration = max(0, end_ns - start_ns) if count else 0
    start = start_ns if count else 0
    if files is None:
        files = [{"path": file_name, "start_ns": start, "end_ns": start + duration,
                  "count": count}]
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t["name"], "type": t["type"],
                                "serialization_format": t.get("serialization_format", "cdr"),
                                "offered_qos_profiles": list(t.get("offered_qos_profiles", [])),
                                "type_description_hash": t.get("type_description_hash", "")},
             "message_count": int(t.get("message_count", 0))}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": [{"path": f["path"],
                   "starting_time": {"nanoseconds_since_epoch": f["start_ns"] or 0},
                   "duration": {"nanoseconds": max(0, f["end_ns"] - (f["start_ns"] or 0))
                                if f["count"] else 0},
                   "message_count": f["count"]} for f in files],
        "custom_data": {str(k): str(v) for k, v in custom_data.items()} if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def dump_metadata_file(info: dict) -> str:
    return dump({"rosbag2_bagfile_information": info})
