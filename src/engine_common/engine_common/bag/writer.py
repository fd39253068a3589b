"""The bag writer: rosbag2 Jazzy layout with MCAP storage, in small chunks flushed at least once a
second, so that a writer killed without warning leaves a file readable up to its last chunk."""
from __future__ import annotations

import time
from pathlib import Path

from mcap.records import Message, Metadata
from mcap.writer import CompressionType, Writer

from .errors import BagError
from .reader import _records, file_order
from .records import CUSTOM_RECORD, LIBRARY, SESSION_RECORD
from .repair import has_footer, repair_file, write_metadata_file
from .typesupport import SCHEMA_ENCODING, full_type, schema, type_hash
from .yamlfmt import ROS_DISTRO, bag_metadata, dump, dump_metadata_file, dump_qos_profiles


def mcap_name(bag_dir: Path, index: int = 0) -> str:
    return f"{bag_dir.name}_{index}.mcap"


def resumable(path: Path, session: str) -> list[Path] | str:
    """The files of a bag in `path` that the recording `session` began and that was cut off
    (its writer killed: no metadata.yaml), to continue in a new file; else why not."""
    if not session:
        return f"output folder '{path}' already exists"
    if (path / "metadata.yaml").exists():
        return f"output folder '{path}' already exists and holds a closed bag"
    files = sorted(path.glob("*.mcap"), key=file_order)
    if not files:
        return f"output folder '{path}' already exists and holds no bag file"
    began = None
    try:
        # the session record comes first, before any message: no need to read the whole file
        for rec in _records(files[0]):
            if isinstance(rec, Metadata) and rec.name == SESSION_RECORD:
                began = dict(rec.metadata).get("session")
                break
            if isinstance(rec, Message):
                break
    except BagError as exc:
        return f"output folder '{path}' already exists ({exc})"
    if began != session:
        return (f"output folder '{path}' already exists and holds a bag of another recording "
                f"(session {began or 'unknown'}, not {session})")
    return files


class BagWriter:
    """`BagWriter(dir, custom_data=...)`; `add_topic(...)` once per topic, `write(topic,
    cdr_bytes, log_time_ns, publish_time_ns)`, `close()` (writes the summary, the rosbag2
    metadata record and metadata.yaml, both with `custom_data`). Refuses an existing directory,
    as `ros2 bag record` does, except one that the same recording `session` began and that was
    cut off (its writer killed): that bag goes on in a new file, `<bag>_N.mcap`, as rosbag2
    splits a bag, and close() then repairs the earlier files and writes metadata.yaml over all
    of them."""

    def __init__(self, path: str | Path, chunk_size: int = 64 * 1024, flush_period_s: float = 1.0,
                 custom_data: dict[str, str] | None = None, session: str = ""):
        self.dir = Path(path)
        self.earlier: list[Path] = []
        if self.dir.exists():
            got = resumable(self.dir, session)
            if isinstance(got, str):
                raise BagError(got)
            self.earlier = got
        else:
            try:
                self.dir.mkdir(parents=True)
            except OSError as exc:
                raise BagError(f"cannot create bag folder '{self.dir}': {exc.strerror}") from None
        self.file = self.dir / mcap_name(self.dir, len(self.earlier))
        self._stream = open(self.file, "wb")
        self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library=LIBRARY)
        self.flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, dict] = {}
        self._channels: dict[str, int] = {}
        self.count = 0
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        if session:
            self._mcap.add_metadata(SESSION_RECORD, {"session": session})
        if self.custom_data:
            # at the start too, as a record of its own: a writer killed before close() leaves
            # no rosbag2 record and no metadata.yaml, and the reader finds it here
            self._mcap.add_metadata(CUSTOM_RECORD, self.custom_data)
        # the header (and the fingerprint) reach the OS at once: a writer killed within its
        # first flush period leaves a bag that says it was cut off, not an empty file
        self._stream.flush()

    def add_topic(self, name: str, type_name: str, offered_qos_profiles: list[dict] | None = None,
                  type_description_hash: str = "", serialization_format: str = "cdr",
                  definition: str | None = None) -> None:
        if name in self.topics:
            return
        type_name = full_type(type_name)
        if type_name not in self._schemas:
            schema_name, encoding, text = schema(type_name) if definition is None else \
                (type_name, SCHEMA_ENCODING, definition)
            self._schemas[type_name] = self._mcap.register_schema(
                name=schema_name, encoding=encoding, data=text.encode())
        profiles = list(offered_qos_profiles or [])
        digest = type_description_hash or type_hash(type_name)
        self._channels[name] = self._mcap.register_channel(
            topic=name, message_encoding=serialization_format, schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": dump_qos_profiles(profiles),
                      "topic_type_hash": digest})
        self.topics[name] = dict(name=name, type=type_name, serialization_format=serialization_format,
                                 offered_qos_profiles=profiles, type_description_hash=digest,
                                 message_count=0)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int = 0) -> None:
        if self.closed:
            raise BagError("write to a closed bag")
        if topic not in self._channels:
            raise BagError(f"topic '{topic}' was not added to the bag")
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        self._mcap.add_message(self._channels[topic], log_time=int(log_time_ns), data=bytes(data),
                               publish_time=int(pub), sequence=int(sequence))
        self.topics[topic]["message_count"] += 1
        self.count += 1
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)
        self.flush_if_due()

    def flush_if_due(self) -> None:
        if not self.closed and time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """End the open chunk and hand everything to the OS."""
        self._mcap.flush()
        self._last_flush = time.monotonic()

    def metadata(self) -> dict:
        return bag_metadata(self.file.name, list(self.topics.values()), self.start_ns or 0,
                            self.end_ns, self.count, self.custom_data)

    def close(self) -> dict:
        if self.closed:
            return self.metadata()
        info = self.metadata()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": dump(info).rstrip("\n"),
                                            "ROS_DISTRO": ROS_DISTRO})
        self._mcap.finish()
        self._stream.close()
        self.closed = True
        if self.earlier:
            for f in self.earlier:
                if not has_footer(f):
                    repair_file(f)
            return write_metadata_file(self.dir, self.custom_data)
        (self.dir / "metadata.yaml").write_text(dump_metadata_file(info))
        return info

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
