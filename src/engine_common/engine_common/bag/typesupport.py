"""Message types by name: the rclpy class, the full definition text as rosbag2 stores it in a
schema, and the RIHS01 type hash, all from what the message packages install."""
from __future__ import annotations

import functools
import importlib
import json
import re
import struct
from pathlib import Path
from typing import Callable

from ..ament import PackageNotFound, package_share
from .errors import BagError

# rosbag2 (local_message_definition_source.cpp) finds dependencies with this pattern on the raw
# .msg text and keeps them in a std::set: sorted, each type expanded once, depth first.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string"}
DELIMITER = "=" * 80 + "\n"
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"


def split_type(type_name: str) -> tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, 'msg', Type)."""
    m = re.fullmatch(rf"({_NAME})/({_NAME})/({_NAME})", type_name) or \
        re.fullmatch(rf"({_NAME})/({_NAME})", type_name)
    if not m:
        raise BagError(f"invalid message type name '{type_name}'")
    if len(m.groups()) == 2:
        return m.group(1), "msg", m.group(2)
    return m.group(1), m.group(2), m.group(3)


def full_type(type_name: str) -> str:
    pkg, ns, name = split_type(type_name)
    return f"{pkg}/{ns}/{name}"


@functools.lru_cache(maxsize=None)
def message_class(type_name: str):
    pkg, ns, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type '{type_name}' is not installed ({exc})") from None


def _share(pkg: str) -> Path:
    try:
        return package_share(pkg)
    except PackageNotFound:
        raise BagError(f"package '{pkg}' of a message type is not installed") from None


def _interface_file(type_name: str, ext: str) -> Path:
    pkg, ns, name = split_type(type_name)
    return _share(pkg) / ns / f"{name}.{ext}"


def msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The schema text of `type_name` exactly as rosbag2 Jazzy builds it (encoding ros2msg)."""
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {type_name} nests too deeply")
        path = _interface_file(name, "msg")
        try:
            text = path.read_text()
        except OSError:
            raise BagError(f"no .msg definition for '{name}' (looked in {path})") from None
        out = text
        for dep in msg_dependencies(text, split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + expand(dep, depth - 1)
        return out

    return expand(type_name, 50)


SCHEMA_ENCODING = "ros2msg"


def schema(type_name: str) -> tuple[str, str, str]:
    """(name, encoding, text) of the schema a bag records for `type_name`; the live view
    advertises its channels with the same one."""
    name = full_type(type_name)
    return name, SCHEMA_ENCODING, message_definition(name)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01_... of the type, from the type description the generator installs beside the .msg."""
    try:
        data = json.loads(_interface_file(type_name, "json").read_text())
    except (OSError, ValueError, BagError):
        return ""
    want = full_type(type_name)
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == want:
            return entry.get("hash_string", "")
    return ""


def _header_cycle(data: bytes) -> int:
    """`cycle` of a CDR message that starts `std_msgs/Header header` then `uint32 cycle`."""
    if len(data) < 20 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a plain CDR message")
    order = "<" if data[1] == 1 else ">"
    # encapsulation (4 bytes), stamp.sec, stamp.nanosec, frame_id (length, bytes with its NUL);
    # alignment counts from the end of the encapsulation
    (n,) = struct.unpack_from(order + "I", data, 12)
    at = 16 + n
    at += -(at - 4) % 4
    if at + 4 > len(data):
        raise ValueError("message shorter than its header and cycle")
    return struct.unpack_from(order + "I", data, at)[0]


def cycle_reader(type_name: str) -> Callable[[bytes], int]:
    """A function that reads the `cycle` field of a serialized message of this type: straight
    from the CDR bytes when the type starts with a header and a uint32 cycle (every lockstep
    message of the project: a full deserialisation costs the recorder more than the write),
    else by deserialising it. Raises BagError for a type without a cycle field."""
    cls = message_class(type_name)
    fields = list(cls.get_fields_and_field_types().items())
    if fields[:2] == [("header", "std_msgs/Header"), ("cycle", "uint32")]:
        return _header_cycle
    if "cycle" not in dict(fields):
        raise BagError(f"'{type_name}' has no cycle field")
    # rclpy is for decoding alone: the type support itself is pure
    from rclpy.serialization import deserialize_message
    return lambda data: int(deserialize_message(data, cls).cycle)
