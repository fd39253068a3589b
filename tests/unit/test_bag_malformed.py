"""A bag with malformed bytes in it (a rogue publisher's, recorded as they came, as rosbag2
does): every other message still reads, the bad ones are counted and said once per topic, and
`compare` gives the same row as for the clean bag."""
import pytest

from bags import ECU
from engine_common import topics
from engine_common.bag import BagReader, BagWriter
from engine_mpc import compare

BAD = {topics.REFERENCE: b"\x00\x01\x00\x00\xff\xff\xff\x7f",   # a string length past the end
       topics.COMMAND: b"\x00\x01\x00\x00"}                      # a CDR header alone


def with_malformed(src, dst, every=50):
    """A copy of `src` with a malformed message after every `every`th one on each BAD topic."""
    r = BagReader(src)
    w = BagWriter(dst)
    for t in r.topics.values():
        w.add_topic(t.name, t.type, t.offered_qos_profiles, t.type_description_hash,
                    definition=t.definition)
    seen, added = {t: 0 for t in BAD}, {t: 0 for t in BAD}
    for raw in r.raw_messages():
        w.write(raw.topic, raw.data, raw.log_time_ns, raw.publish_time_ns)
        if raw.topic in BAD:
            seen[raw.topic] += 1
            if seen[raw.topic] % every == 0:
                w.write(raw.topic, BAD[raw.topic], raw.log_time_ns + 1, raw.publish_time_ns + 1)
                added[raw.topic] += 1
    w.close()
    return added


def test_malformed_messages_are_skipped_counted_and_said_once(tmp_path):
    added = with_malformed(ECU, tmp_path / "dirty")
    assert all(n > 10 for n in added.values())
    clean, dirty = BagReader(ECU), BagReader(tmp_path / "dirty")
    with pytest.warns(UserWarning, match="does not decode") as said:
        got = [(m.topic, m.log_time_ns, m.msg) for m in dirty.messages()]
    # once per topic, not per message
    assert sorted(str(w.message).split(" on ")[1].split()[0] for w in said
                  if "does not decode" in str(w.message)) == sorted(BAD)
    assert dirty.undecodable == added
    assert got == [(m.topic, m.log_time_ns, m.msg) for m in clean.messages()]
    assert clean.undecodable == {}


def test_compare_reads_a_bag_with_malformed_messages_as_the_clean_one(tmp_path):
    with_malformed(ECU, tmp_path / "dirty")
    with pytest.warns(UserWarning, match="does not decode"):
        dirty = compare.read_run(tmp_path / "dirty")
    clean = compare.read_run(ECU)
    assert compare.json_rows([dirty]) == compare.json_rows([clean])
