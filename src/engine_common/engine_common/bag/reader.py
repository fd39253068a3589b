"""The bag reader: a rosbag2 directory (metadata.yaml + .mcap) or a bare .mcap, complete or cut
short (a writer killed mid-run): everything up to the last complete record is readable."""
from __future__ import annotations

import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

import yaml
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .errors import BagError
from .typesupport import message_class, message_definition
from .yamlfmt import bag_metadata, load_qos_profiles

MAGIC = b"\x89MCAP0\r\n"


class BagMessage(NamedTuple):
    topic: str
    msg: object
    log_time_ns: int
    publish_time_ns: int


class RawMessage(NamedTuple):
    topic: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    type: str
    sequence: int


@dataclass
class TopicInfo:
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0
    definition: str = ""


def _records(path: Path) -> Iterator:
    """Every record of the file in order (chunks opened), stopping quietly at a cut-off end."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
            if head != MAGIC:
                raise BagError(f"'{path}' is not an MCAP file")
            f.seek(0)
            reader = StreamReader(f, skip_magic=False, emit_chunks=False)
            it = iter(reader.records)
            while True:
                try:
                    rec = next(it)
                except StopIteration:
                    return
                except BagError:
                    raise
                except Exception:   # truncated or damaged tail: what came before stands
                    return
                yield rec
    except OSError as exc:
        raise BagError(f"cannot read '{path}': {exc.strerror}") from None


def file_order(path: Path) -> tuple:
    """`<bag>_2.mcap` before `<bag>_10.mcap`: the order a split bag was written in."""
    stem, _, n = path.stem.rpartition("_")
    return (stem, int(n)) if n.isdigit() else (path.stem, -1)


class Repeats:
    """The messages of a split bag that a later file holds again. A recorder that was killed
    and respawned mid-run continues the bag in a new file (rosbag2 names them `<bag>_N.mcap`)
    and gets, from every writer that keeps its history (qos.LOCKSTEP_KEPT), the last samples
    once more, some of which the earlier file already holds: a message of a later file whose
    bytes equal one of the last `window` messages of its topic in the earlier files is a
    repeat and is dropped. (Two equal messages within one file are both kept, as recorded.)"""

    def __init__(self, window: int = 8192):
        self.window = window
        self.tail: dict[str, deque] = {}        # topic -> the last digests
        self.before: dict[str, set] = {}        # topic -> digests of the earlier files' tails

    def again(self, topic: str, data: bytes) -> bool:
        digest = hash(data)
        if digest in self.before.get(topic, ()):
            return True
        tail = self.tail.get(topic)
        if tail is None:
            tail = self.tail[topic] = deque(maxlen=self.window)
        tail.append(digest)
        return False

    def next_file(self) -> None:
        self.before = {t: set(d) for t, d in self.tail.items()}


class BagReader:
    """`BagReader(path)`: `.topics` (name -> TopicInfo), `.metadata` (rosbag2 metadata dict),
    `.messages(topics=None)` -> BagMessage(topic, msg, log_time_ns, publish_time_ns) with rclpy
    messages, `.raw_messages(topics=None)` -> RawMessage with the CDR bytes. File order, which is
    receive order for bags this project writes. `.complete` is False for a file cut short."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag '{self.path}' does not exist")
        self.dir_metadata: dict | None = None
        if self.path.is_dir():
            meta = self.path / "metadata.yaml"
            files: list[Path] = []
            if meta.exists():
                try:
                    doc = yaml.safe_load(meta.read_text()) or {}
                    self.dir_metadata = doc["rosbag2_bagfile_information"]
                    files = [self.path / p for p in self.dir_metadata.get("relative_file_paths", [])]
                except (yaml.YAMLError, KeyError, TypeError) as exc:
                    raise BagError(f"'{meta}' is not rosbag2 metadata ({exc})") from None
            files = [f for f in files if f.exists()] or sorted(self.path.glob("*.mcap"),
                                                               key=file_order)
            if not files:
                raise BagError(f"bag folder '{self.path}' holds no .mcap file")
        else:
            files = [self.path]
        self.files = files
        # topic -> messages that did not decode (skipped): a bag keeps what came on the wire,
        # as rosbag2 does, malformed bytes from a rogue publisher included
        self.undecodable: dict[str, int] = {}
        self._scan()

    def _walk(self, want: set[str] | None = None, summary: bool = True) -> Iterator:
        """(file index, record, channel) for every record of every file in order: a message
        with its channel (ids are per file), other records with None. Left out: a message a
        later file holds again (Repeats), and with `want` those of other topics. `summary`
        False stops each file at the end of its data."""
        repeats = Repeats() if len(self.files) > 1 else None
        for i, f in enumerate(self.files):
            channels: dict[int, Channel] = {}
            for rec in _records(f):
                ch = None
                if isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None or (want is not None and ch.topic not in want) or \
                            (repeats is not None and repeats.again(ch.topic, rec.data)):
                        continue
                elif not summary and isinstance(rec, (DataEnd, Footer)):
                    break
                yield i, rec, ch
            if repeats is not None:
                repeats.next_file()

    def _scan(self) -> None:
        self.schemas: dict[int, Schema] = {}      # by id, as the first file that has it says
        self.channels: dict[int, Channel] = {}
        self.mcap_metadata: dict[str, dict] = {}
        self._schema_of: dict[str, Schema] = {}   # topic -> its schema (ids are per file)
        counts: dict[str, int] = {}
        first: dict[str, tuple[Channel, Schema | None]] = {}
        schemas: list[dict[int, Schema]] = [{} for _ in self.files]
        # per file: path, start_ns, end_ns, count (the bag's totals follow from them)
        stats = [{"path": f.name, "start_ns": None, "end_ns": 0, "count": 0} for f in self.files]
        footers = [False] * len(self.files)
        for i, rec, ch in self._walk():
            if isinstance(rec, Schema):
                schemas[i][rec.id] = rec
                self.schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                self.channels.setdefault(rec.id, rec)
                if rec.topic not in first:
                    first[rec.topic] = (rec, schemas[i].get(rec.schema_id))
            elif isinstance(rec, Message):
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
                st, t = stats[i], rec.log_time
                st["count"] += 1
                st["start_ns"] = t if st["start_ns"] is None else min(st["start_ns"], t)
                st["end_ns"] = max(st["end_ns"], t)
            elif isinstance(rec, Metadata):
                self.mcap_metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Footer):
                footers[i] = True
        self.complete = all(footers)
        self.file_stats = stats
        self.message_count = sum(st["count"] for st in stats)
        starts = [st["start_ns"] for st in stats if st["start_ns"] is not None]
        self.start_ns = min(starts) if starts else None
        self.end_ns = max(st["end_ns"] for st in stats)
        self.topics: dict[str, TopicInfo] = {}
        for topic, (ch, schema) in first.items():
            self._schema_of[topic] = schema
            self.topics[topic] = TopicInfo(
                name=ch.topic, type=schema.name if schema else "",
                serialization_format=ch.message_encoding,
                offered_qos_profiles=load_qos_profiles(ch.metadata.get("offered_qos_profiles", "")),
                type_description_hash=ch.metadata.get("topic_type_hash", ""),
                message_count=counts.get(topic, 0),
                definition=schema.data.decode(errors="replace") if schema else "")

    @property
    def metadata(self) -> dict:
        """rosbag2 metadata of what the file holds (counts from the file itself)."""
        name = self.files[0].name
        info = bag_metadata(name, [vars(t) for t in self.topics.values()], self.start_ns or 0,
                            self.end_ns, self.message_count, self.custom_data,
                            files=self.file_stats if len(self.files) > 1 else None)
        if self.dir_metadata and self.dir_metadata.get("ros_distro"):
            info["ros_distro"] = self.dir_metadata["ros_distro"]
        return info

    @property
    def custom_data(self) -> dict[str, str]:
        """rosbag2's custom_data: metadata.yaml's, else the MCAP file's rosbag2 record's (a bag
        whose recorder was killed has no metadata.yaml); {} where neither has any."""
        meta = self.dir_metadata
        if meta is None:
            text = self.mcap_metadata.get("rosbag2", {}).get("serialized_metadata", "")
            try:
                meta = yaml.safe_load(text) if text else None
            except yaml.YAMLError:
                meta = None
        custom = meta.get("custom_data") if isinstance(meta, dict) else None
        if not isinstance(custom, dict):
            custom = self.mcap_metadata.get("rosbag2_custom_data")
        return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}

    @property
    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.files)

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        want = set(topics) if topics is not None else None
        for _, rec, ch in self._walk(want, summary=False):
            if ch is not None:
                yield RawMessage(ch.topic, rec.data, rec.log_time, rec.publish_time,
                                 self.topics[ch.topic].type, rec.sequence)

    def older_definitions(self) -> list[str]:
        """Topics recorded with another version of their message definition than the one
        installed (docs/design.md, "Messages and bags: one rule"): decoded by the bag's own
        schema, their fields mapped by name onto the installed type (new fields keep their
        defaults)."""
        if not hasattr(self, "_older"):
            self._older = []
            for t in self.topics.values():
                try:
                    now = message_definition(t.type)
                except BagError:
                    continue   # not installed: messages() says so when asked
                if t.definition and t.definition != now:
                    self._older.append(t.name)
        return list(self._older)

    def _decoder(self, topic: str):
        """bytes -> rclpy message of the installed type, for one topic."""
        # rclpy is for decoding alone: the reader itself is pure
        from rclpy.serialization import deserialize_message
        info = self.topics[topic]
        cls = message_class(info.type)
        if topic not in self.older_definitions():
            return lambda data: deserialize_message(data, cls)
        # mcap_ros2 is optional: the reader's fallback decoder
        from mcap_ros2.decoder import DecoderFactory
        schema = self._schema_of.get(topic)
        if schema is None:
            raise BagError(f"{topic}: the bag holds no schema of {info.type}")
        decode = DecoderFactory().decoder_for("cdr", schema)
        if decode is None:
            raise BagError(f"{topic}: the bag's schema of {info.type} cannot be decoded")
        return lambda data: to_installed(decode(data), cls)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        decoders: dict[str, object] = {}
        for raw in self.raw_messages(topics):
            dec = decoders.get(raw.topic)
            if dec is None:
                dec = decoders[raw.topic] = self._decoder(raw.topic)
            try:
                msg = dec(raw.data)
            except Exception as exc:  # noqa: BLE001 (rclpy raises RMWError, mcap_ros2 others)
                self._undecodable(raw, exc)
                continue
            yield BagMessage(raw.topic, msg, raw.log_time_ns, raw.publish_time_ns)

    def _undecodable(self, raw: RawMessage, exc: Exception) -> None:
        """Skip a message that does not decode, counted, with a warning for the first of each
        topic: the rest of the bag stays readable."""
        n = self.undecodable[raw.topic] = self.undecodable.get(raw.topic, 0) + 1
        if n == 1:
            warnings.warn(f"bag '{self.path}': a message on {raw.topic} at {raw.log_time_ns} "
                          f"does not decode as {raw.type} ({str(exc).splitlines()[0]}): "
                          "skipped, as is every other such message (BagReader.undecodable "
                          "counts them)", stacklevel=3)

    def playable_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """raw_messages, with the messages of older definitions re-encoded as the installed
        type, so that today's subscribers can read what is played."""
        # rclpy is for decoding alone: the reader itself is pure
        from rclpy.serialization import serialize_message
        older = set(self.older_definitions())
        decoders: dict[str, object] = {}
        for raw in self.raw_messages(topics):
            if raw.topic in older:
                dec = decoders.get(raw.topic) or decoders.setdefault(raw.topic,
                                                                     self._decoder(raw.topic))
                try:
                    raw = raw._replace(data=serialize_message(dec(raw.data)))
                except Exception as exc:  # noqa: BLE001 (as in `messages`)
                    self._undecodable(raw, exc)
                    continue
            yield raw

    def by_cycle(self, topic: str) -> dict[int, object]:
        """One message per cycle (the first), as offline metrics keep them."""
        out: dict[int, object] = {}
        for m in self.messages([topic]):
            out.setdefault(m.msg.cycle, m.msg)
        return out

    def in_effect(self, topic: str, cycles: Iterable[int]) -> dict[int, object]:
        """For each of `cycles`, the last message of `topic` at or before it: the view of a
        status published on a change and once a second (/supervisor/status), cycle by cycle.
        A cycle before the topic's first message is left out."""
        return in_effect(self.by_cycle(topic), cycles)


def in_effect(by_cycle: dict[int, object], cycles: Iterable[int]) -> dict[int, object]:
    """`BagReader.in_effect` on messages already read by cycle."""
    known = sorted(by_cycle)
    out: dict[int, object] = {}
    i, last = 0, None
    for c in sorted(cycles):
        while i < len(known) and known[i] <= c:
            last = by_cycle[known[i]]
            i += 1
        if last is not None:
            out[c] = last
    return out


def to_installed(value, cls):
    """A message decoded by an older schema (attributes by field name) as an instance of the
    installed class: fields of both are copied (nested messages recursively), fields only the
    installed type has keep their defaults, fields it dropped are left behind."""
    msg = cls()
    for name, kind in cls.get_fields_and_field_types().items():
        if not hasattr(value, name):
            continue
        v = getattr(value, name)
        inner = kind.split("<", 1)[1].split(",")[0].rstrip(">") if kind.startswith("sequence<") \
            else kind.split("[", 1)[0]
        if "/" in inner:                      # a nested message, or a sequence/array of them
            sub = message_class(inner)
            v = [to_installed(x, sub) for x in v] if kind != inner else to_installed(v, sub)
        setattr(msg, name, v)
    return msg
