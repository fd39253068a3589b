"""Bags written by engine_common.bag: rosbag2 Jazzy layout, read back by our reader, by `rosbags`
and by `mcap_ros2`; cut-off files read up to the last chunk and `reindex` repairs them."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import serialize_message

from engine_common import msgs, qos
from engine_common.bag import BagError, BagReader, BagWriter
from ros_tools.bag_tools import reindex
from engine_common.bag.typesupport import message_definition, type_hash
from engine_common.bag.yamlfmt import qos_to_dict
from engine_interfaces.msg import EngineMeasurement

BIN = Path(sys.executable).parent
SHARE = Path(sys.prefix) / "share"
MEAS_T = "engine_interfaces/msg/EngineMeasurement"
DIAG_T = "diagnostic_msgs/msg/DiagnosticArray"


def measurement(k):
    out = {n: 100.0 + k for n in msgs.MEASUREMENT_PHYSICS_FIELDS}
    return msgs.measurement(k, 0.08 * k, 1500.0, out, (46.0, 2.0, 85.0), reason=f"cycle {k}")


def diag(k):
    return msgs.diagnostics("plant", "esm", k % 3, "ok", {"cycle": k, "x": 1.5}, 0.08 * k)


def write_bag(path, cycles=50, chunk_size=64 * 1024):
    with BagWriter(path, chunk_size=chunk_size) as w:
        w.add_topic("/engine/measurement", MEAS_T, [qos_to_dict(qos.LOCKSTEP)])
        w.add_topic("/diagnostics", DIAG_T, [qos_to_dict(qos.DIAGNOSTICS)])
        for k in range(cycles):
            t = 1_000_000_000 + k * 1000
            w.write("/engine/measurement", serialize_message(measurement(k)), t, t - 5)
            w.write("/diagnostics", serialize_message(diag(k)), t + 1)
    return path


def rosbag2_full_text(type_name):
    """rosbag2's algorithm, written out independently: .msg text, then each dependency (a std::set,
    so sorted) depth first, once, after a line of 80 '=' and 'MSG: pkg/Type'."""
    seen = set()

    def text_of(t):
        pkg, _, name = t.split("/") if t.count("/") == 2 else (*t.split("/")[:1], "msg", t.split("/")[1])
        return pkg, (SHARE / pkg / "msg" / f"{name}.msg").read_text()

    def rec(t):
        pkg, text = text_of(t)
        deps = set()
        for m in re.finditer(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+", text):
            f = m.group(1)
            if f not in {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string"}:
                deps.add(f if "/" in f else f"{pkg}/{f}")
        out = text
        for d in sorted(deps):
            if d not in seen:
                seen.add(d)
                out += "\n" + "=" * 80 + "\nMSG: " + d + "\n" + rec(d)
        return out
    return rec(type_name)


def test_schema_text_follows_rosbag2():
    for t in (MEAS_T, DIAG_T):
        assert message_definition(t) == rosbag2_full_text(t)
    text = message_definition(DIAG_T)
    heads = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert text.startswith((SHARE / "diagnostic_msgs/msg/DiagnosticArray.msg").read_text())
    meas = message_definition(MEAS_T)
    assert [l for l in meas.splitlines() if l.startswith("MSG: ")] == \
        ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in meas


def test_layout_and_metadata_v9(tmp_path):
    bag = write_bag(tmp_path / "run1")
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["message_count"] == 100
    assert info["starting_time"]["nanoseconds_since_epoch"] == 1_000_000_000
    assert info["duration"]["nanoseconds"] == 49 * 1000 + 1
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["files"] == [{"path": "run1_0.mcap", "starting_time": {"nanoseconds_since_epoch":
                              1_000_000_000}, "duration": {"nanoseconds": 49001}, "message_count": 100}]
    assert "custom_data" in info
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    m = topics["/engine/measurement"]
    assert m["message_count"] == 50
    tm = m["topic_metadata"]
    assert tm["type"] == MEAS_T and tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"] == type_hash(MEAS_T) and tm["type_description_hash"].startswith("RIHS01_")
    (p,) = tm["offered_qos_profiles"]
    assert p["history"] == "keep_last" and p["depth"] == qos.LOCKSTEP.depth
    assert p["reliability"] == "reliable"
    assert p["durability"] == "volatile" and set(p["deadline"]) == {"sec", "nsec"}
    assert set(p) == {"history", "depth", "reliability", "durability", "deadline", "lifespan",
                      "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"}


def test_mcap_records_as_rosbag2_writes_them(tmp_path):
    from mcap.reader import make_reader
    bag = write_bag(tmp_path / "b")
    with open(bag / "b_0.mcap", "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        summary = r.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {MEAS_T, DIAG_T}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        assert schemas[DIAG_T].data.decode() == message_definition(DIAG_T)
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta["rosbag2"]["ROS_DISTRO"] == "jazzy"
        assert yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["version"] == 9
        # log time is the receive time, publish time the source timestamp given
        first = next(iter(r.iter_messages(topics=["/engine/measurement"])))
        assert (first[2].log_time, first[2].publish_time) == (1_000_000_000, 1_000_000_000 - 5)


def test_our_reader_round_trip(tmp_path):
    r = BagReader(write_bag(tmp_path / "b"))
    assert r.complete and r.message_count == 100
    got = [m for m in r.messages(["/engine/measurement"])]
    assert [m.msg.cycle for m in got] == list(range(50))
    assert got[7].msg == measurement(7) and isinstance(got[7].msg, EngineMeasurement)
    topic, msg, log_ns, pub_ns = got[3]
    assert topic == "/engine/measurement" and log_ns - pub_ns == 5
    raw = next(r.raw_messages(["/diagnostics"]))
    assert raw.data == serialize_message(diag(0)) and raw.type == DIAG_T
    assert r.by_cycle("/engine/measurement")[49].reason == "cycle 49"
    assert BagReader(r.files[0]).message_count == 100     # the bare .mcap too


def test_rosbags_reads_the_directory_and_the_mcap(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    bag = write_bag(tmp_path / "b")
    store = get_typestore(Stores.EMPTY)
    with Reader(bag) as reader:
        assert reader.message_count == 100
        conns = {c.topic: c for c in reader.connections}
        for c in conns.values():
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        n = 0
        for conn, ts, data in reader.messages():
            msg = store.deserialize_cdr(data, conn.msgtype)
            n += 1
            if conn.topic == "/engine/measurement":
                assert msg.reason == f"cycle {msg.cycle}" and msg.header.stamp.sec == int(0.08 * msg.cycle)
            else:
                assert msg.status[0].values[0].key == "cycle"
        assert n == 100
    with AnyReader([bag / "b_0.mcap"]) as any_reader:   # the bare .mcap, types from the schemas
        assert sum(1 for _ in any_reader.messages()) == 100
        for conn, _, data in any_reader.messages():
            any_reader.deserialize(data, conn.msgtype)


def test_mcap_ros2_decodes_every_message(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag = write_bag(tmp_path / "b")
    with open(bag / "b_0.mcap", "rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(decoded) == 100
    meas = [d for s, c, m, d in decoded if c.topic == "/engine/measurement"]
    assert [m.cycle for m in meas] == list(range(50)) and meas[5].torque_nm == 105.0


def test_cut_off_file_reads_to_its_last_chunk_and_reindex_repairs_it(tmp_path):
    bag = write_bag(tmp_path / "b", cycles=400, chunk_size=4096)
    mcap = bag / "b_0.mcap"
    data = mcap.read_bytes()
    (bag / "metadata.yaml").unlink()
    mcap.write_bytes(data[: len(data) * 2 // 3])       # as a writer killed mid-chunk leaves it
    r = BagReader(bag)
    assert not r.complete and 0 < r.message_count < 800
    cycles = [m.msg.cycle for m in r.messages(["/engine/measurement"])]
    assert cycles == list(range(len(cycles)))             # a prefix, nothing garbled
    kept = r.message_count
    reindex(bag)
    fixed = BagReader(bag)
    assert fixed.complete and fixed.message_count == kept
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == kept and info["relative_file_paths"] == ["b_0.mcap"]
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        assert reader.message_count == kept


def test_bad_input_gets_a_clear_error(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nope")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(tmp_path / "junk")
    write_bag(tmp_path / "exists", cycles=1)
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "exists")
    for args in (["info", str(tmp_path / "nope")], ["info", str(tmp_path / "junk")],
                 ["reindex", str(tmp_path / "nope")], ["play", str(tmp_path / "junk")]):
        out = subprocess.run([str(BIN / "engine-mpc"), "bag", *args], capture_output=True,
                             text=True, timeout=60)
        assert out.returncode != 0 and "Traceback" not in out.stderr, out.stderr
        assert "error:" in out.stderr


def test_bag_info_prints_like_ros2_bag_info(tmp_path):
    bag = write_bag(tmp_path / "b")
    out = subprocess.run([str(BIN / "engine-mpc"), "bag", "info", str(bag)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for needle in ("Files:             b_0.mcap", "Bag size:", "Storage id:        mcap",
                   "ROS Distro:        jazzy", "Duration:", "Start:", "End:",
                   "Messages:          100",
                   "Topic information: Topic: /diagnostics | Type: diagnostic_msgs/msg/DiagnosticArray"
                   " | Count: 50 | Serialization Format: cdr",
                   "\n                   Topic: /engine/measurement | "
                   "Type: engine_interfaces/msg/EngineMeasurement | Count: 50 | "
                   "Serialization Format: cdr"):
        assert needle in text, text


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "engine"])
def test_the_recorders_cycle_reader_agrees_with_deserialising(frame_id):
    """The recorder reads the cycle of every lockstep message straight from its CDR bytes:
    the same number a full deserialisation gives, whatever the header's frame_id pads to."""
    from engine_common.bag.typesupport import cycle_reader
    from engine_interfaces.msg import (ActuatorCommand, EngineMeasurement, LstmState,
                                       RunStatus, TorqueReference)
    for cls, name in ((EngineMeasurement, "engine_interfaces/msg/EngineMeasurement"),
                      (ActuatorCommand, "engine_interfaces/msg/ActuatorCommand"),
                      (TorqueReference, "engine_interfaces/msg/TorqueReference"),
                      (LstmState, "engine_interfaces/msg/LstmState"),
                      (RunStatus, "engine_interfaces/msg/RunStatus")):
        m = cls(cycle=4_000_000_007 % 2**32)
        m.header.frame_id = frame_id
        m.header.stamp = msgs.stamp(123.456)
        assert cycle_reader(name)(serialize_message(m)) == m.cycle, (name, frame_id)
    from engine_common.bag import BagError
    with pytest.raises(BagError):
        cycle_reader("std_msgs/msg/Int64")
    with pytest.raises(ValueError):
        cycle_reader("engine_interfaces/msg/EngineMeasurement")(b"\x00\x01\x00\x00")


def test_a_status_sent_on_change_reads_cycle_by_cycle():
    from engine_common.bag.reader import in_effect
    sent = {3: "a", 7: "b", 8: "c"}
    assert in_effect(sent, range(1, 11)) == {3: "a", 4: "a", 5: "a", 6: "a", 7: "b",
                                              8: "c", 9: "c", 10: "c"}
    assert in_effect(sent, [10, 5]) == {5: "a", 10: "c"}
    assert in_effect({}, range(3)) == {}
