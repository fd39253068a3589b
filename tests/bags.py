"""Test bags: the committed reference bags, and copies of them cut to what a test needs."""
from pathlib import Path

from engine_common.bag import BagReader, BagWriter
from engine_common.bag.reader import BagMessage

REF = Path(__file__).resolve().parents[1] / "bags" / "reference"
NMPC, ECU = REF / "paper_1500_nmpc", REF / "paper_1500_ecu"


def cut(src: Path, dst: Path, *, drop_topics=(), rename=None, drop=None, cycles=None) -> Path:
    """A copy of a bag: without some topics, with a topic renamed, without the messages for
    which drop(topic, msg) is true, or only the first `cycles` cycles."""
    r = BagReader(src)
    rename = dict(rename or {})
    w = BagWriter(dst)
    for t in r.topics.values():
        if t.name not in drop_topics:
            w.add_topic(rename.get(t.name, t.name), t.type, t.offered_qos_profiles,
                        t.type_description_hash, definition=t.definition)
    dec = {}
    for raw in r.raw_messages():
        if raw.topic in drop_topics:
            continue
        if drop or cycles:
            msg = next(m.msg for m in _decode(r, raw, dec))
            c = getattr(msg, "cycle", 0)
            if (drop and drop(raw.topic, msg)) or (cycles and c > cycles):
                continue
        w.write(rename.get(raw.topic, raw.topic), raw.data, raw.log_time_ns, raw.publish_time_ns)
    w.close()
    return dst


def _decode(reader, raw, cache):
    if raw.topic not in cache:
        cache[raw.topic] = reader._decoder(raw.topic)
    yield BagMessage(raw.topic, cache[raw.topic](raw.data), raw.log_time_ns, raw.publish_time_ns)
