"""`bag info` text (as `ros2 bag info` prints it) and `reindex` (repair a cut-off bag)."""
from __future__ import annotations

import os
import time
from pathlib import Path

from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from .errors import BagError
from .reader import BagReader, _records
from .writer import LIBRARY
from .yamlfmt import ROS_DISTRO, bag_metadata, dump, dump_metadata_file


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return str(n)


def _stamp(ns: int) -> str:
    sec, frac = divmod(ns, 1_000_000_000)
    t = time.localtime(sec)
    return f"{time.strftime('%b', t)} {t.tm_mday:2d} {t.tm_year} " \
           f"{time.strftime('%H:%M:%S', t)}.{frac:09d} ({sec}.{frac:09d})"


def info_text(reader: BagReader) -> str:
    meta = reader.metadata
    dur = meta["duration"]["nanoseconds"]
    start = meta["starting_time"]["nanoseconds_since_epoch"]
    lines = [
        "",
        f"Files:             {reader.files[0].name}",
        *[f"                   {f.name}" for f in reader.files[1:]],
        f"Bag size:          {_size(reader.size_bytes)}",
        f"Storage id:        {meta['storage_identifier']}",
        f"ROS Distro:        {meta.get('ros_distro') or 'unknown'}",
        f"Duration:          {dur // 1_000_000_000}.{dur % 1_000_000_000:09d}s",
        f"Start:             {_stamp(start)}",
        f"End:               {_stamp(start + dur)}",
        f"Messages:          {meta['message_count']}",
    ]
    topics = sorted(reader.topics.values(), key=lambda t: t.name)
    for i, t in enumerate(topics):
        head = "Topic information: " if i == 0 else " " * 19
        lines.append(f"{head}Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
                     f"Serialization Format: {t.serialization_format}")
    if not topics:
        lines.append("Topic information: ")
    lines += ["Services:          0", "Service information: "]
    older = reader.older_definitions()
    if older:
        lines.append("(recorded with an older message definition, read by the bag's own schema: "
                     + ", ".join(f"{t} [{reader.topics[t].type}]" for t in older) + ")")
    if not reader.complete:
        lines.append("(the file has no summary: it was cut off; `engine-mpc bag reindex` repairs it)")
    return "\n".join(lines)


def reindex(path: str | Path) -> dict:
    """Rewrite a bag's .mcap from every complete record it holds (new summary, indexes and
    rosbag2 metadata record) and write metadata.yaml. Returns the new metadata."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"bag folder '{path}' does not exist" if not path.exists()
                       else f"'{path}' is not a bag folder")
    reader = BagReader(path)
    src = reader.files[0]
    tmp = src.with_suffix(".mcap.reindex")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[str, dict] = {}
    count, start, end = 0, None, 0
    with open(tmp, "wb") as out:
        w = Writer(out, chunk_size=1024 * 1024, compression=CompressionType.NONE)
        w.start(profile="ros2", library=LIBRARY)
        for rec in _records(src):
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in channel_ids:
                channel_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata))
                t = reader.topics[rec.topic]
                topics[rec.topic] = dict(name=t.name, type=t.type,
                                         serialization_format=t.serialization_format,
                                         offered_qos_profiles=t.offered_qos_profiles,
                                         type_description_hash=t.type_description_hash,
                                         message_count=0)
            elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                w.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data,
                              rec.publish_time, rec.sequence)
                topics[reader.channels[rec.channel_id].topic]["message_count"] += 1
                count += 1
                start = rec.log_time if start is None else min(start, rec.log_time)
                end = max(end, rec.log_time)
        info = bag_metadata(src.name, list(topics.values()), start or 0, end, count)
        w.add_metadata("rosbag2", {"serialized_metadata": dump(info).rstrip("\n"),
                                   "ROS_DISTRO": ROS_DISTRO})
        w.finish()
    os.replace(tmp, src)
    (path / "metadata.yaml").write_text(dump_metadata_file(info))
    return info
