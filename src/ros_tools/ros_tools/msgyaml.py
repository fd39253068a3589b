"""rclpy messages as plain data and YAML, as `ros2 topic echo` prints them (rosidl_runtime_py's
message_to_ordereddict / message_to_yaml, which the PyPI wheels lack)."""
from __future__ import annotations

import array
import sys
from collections import OrderedDict

import yaml

try:
    import numpy
except ImportError:  # pragma: no cover
    numpy = None


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(OrderedDict, lambda d, data: d.represent_dict(data.items()))


def is_message(value) -> bool:
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "__slots__")


def to_data(value, truncate_length: int | None = None, no_arr: bool = False,
            no_str: bool = False):
    """Messages as OrderedDicts of their fields, arrays as lists (cut after truncate_length with
    a trailing '...'), numpy scalars as Python numbers."""
    if is_message(value):
        return OrderedDict((name, to_data(getattr(value, name), truncate_length, no_arr, no_str))
                           for name in value.get_fields_and_field_types())
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    if isinstance(value, (list, tuple, array.array)) or (numpy is not None and isinstance(value, numpy.ndarray)):
        if no_arr:
            return f"<sequence type: , length: {len(value)}>"
        items = [to_data(v, truncate_length, no_arr, no_str) for v in
                 (value.tolist() if hasattr(value, "tolist") else value)]
        if truncate_length is not None and len(items) > truncate_length:
            items = items[:truncate_length] + ["..."]
        return items
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if numpy is not None and isinstance(value, numpy.generic):
        return value.item()
    return value


def to_yaml(value, truncate_length: int | None = None, flow_style: bool = False,
            no_arr: bool = False, no_str: bool = False) -> str:
    return yaml.dump(to_data(value, truncate_length, no_arr, no_str), Dumper=_Dumper,
                     allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style,
                     sort_keys=False)


def get_field(msg, path: str):
    """`a.b.c` of a message (what `ros2 topic echo --field` takes)."""
    value = msg
    for part in path.split("."):
        if not is_message(value) or part not in value.get_fields_and_field_types():
            raise KeyError(f"'{path}': no field '{part}'")
        value = getattr(value, part)
    return value
