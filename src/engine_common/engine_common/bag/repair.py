"""Repair of cut-off bag files: each file rewritten from every complete record it holds, and
metadata.yaml written over all of a bag's files (`engine-mpc bag reindex`, and a respawned
recorder's close)."""
from __future__ import annotations

import os
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from .reader import MAGIC, BagReader, _records
from .records import CUSTOM_RECORD, LIBRARY
from .yamlfmt import ROS_DISTRO, bag_metadata, dump, dump_metadata_file, load_qos_profiles


def write_metadata_file(path: Path, custom_data: dict | None = None) -> dict:
    """metadata.yaml of the bag in `path` as its files hold it (repeats of a split bag
    dropped, as BagReader drops them); `custom_data` where the files do not carry it."""
    reader = BagReader(path)
    info = reader.metadata
    if custom_data and not info.get("custom_data"):
        info["custom_data"] = {str(k): str(v) for k, v in custom_data.items()}
    (path / "metadata.yaml").write_text(dump_metadata_file(info))
    return info


def has_footer(f: Path) -> bool:
    """Does the file end in an MCAP footer and magic (it was closed, not cut off)?"""
    try:
        with open(f, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            if fh.tell() < 2 * len(MAGIC):
                return False
            fh.seek(-len(MAGIC), os.SEEK_END)
            return fh.read() == MAGIC
    except OSError:
        return False


def repair_file(src: Path) -> dict:
    """Rewrite one .mcap from every complete record it holds. Returns its rosbag2 metadata."""
    tmp = src.with_suffix(".mcap.reindex")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topic_of: dict[int, str] = {}
    topics: dict[str, dict] = {}
    custom: dict | None = None
    count, start, end = 0, None, 0
    with open(tmp, "wb") as out:
        w = Writer(out, chunk_size=1024 * 1024, compression=CompressionType.NONE)
        w.start(profile="ros2", library=LIBRARY)
        schema_name: dict[int, str] = {}
        for rec in _records(src):
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                schema_name[rec.id] = rec.name
            elif isinstance(rec, Channel) and rec.id not in channel_ids:
                channel_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata))
                topic_of[rec.id] = rec.topic
                topics.setdefault(rec.topic, dict(
                    name=rec.topic, type=schema_name.get(rec.schema_id, ""),
                    serialization_format=rec.message_encoding,
                    offered_qos_profiles=load_qos_profiles(
                        rec.metadata.get("offered_qos_profiles", "")),
                    type_description_hash=rec.metadata.get("topic_type_hash", ""),
                    message_count=0))
            elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                w.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data,
                              rec.publish_time, rec.sequence)
                topics[topic_of[rec.channel_id]]["message_count"] += 1
                count += 1
                start = rec.log_time if start is None else min(start, rec.log_time)
                end = max(end, rec.log_time)
            elif isinstance(rec, Metadata) and rec.name != "rosbag2":
                w.add_metadata(rec.name, dict(rec.metadata))
                if rec.name == CUSTOM_RECORD:
                    custom = dict(rec.metadata)
        info = bag_metadata(src.name, list(topics.values()), start or 0, end, count, custom)
        w.add_metadata("rosbag2", {"serialized_metadata": dump(info).rstrip("\n"),
                                   "ROS_DISTRO": ROS_DISTRO})
        w.finish()
    os.replace(tmp, src)
    return info
