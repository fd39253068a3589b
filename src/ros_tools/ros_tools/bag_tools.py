"""`bag info` text (as `ros2 bag info` prints it) and `reindex` (repair a cut-off bag)."""
from __future__ import annotations

import time
from pathlib import Path

from engine_common.bag.errors import BagError
from engine_common.bag.reader import BagReader
from engine_common.bag.repair import has_footer, repair_file, write_metadata_file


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
    """Repair a cut-off bag: rewrite each of its .mcap files that lacks its summary from every
    complete record it holds (new summary, indexes and rosbag2 metadata record), then write
    metadata.yaml over all of them (a split bag's files in order). Returns the new metadata."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"bag folder '{path}' does not exist" if not path.exists()
                       else f"'{path}' is not a bag folder")
    reader = BagReader(path)
    for f in reader.files:
        if not has_footer(f):
            repair_file(f)
    return write_metadata_file(path)
