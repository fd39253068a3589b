"""A bag whose recorder was killed and respawned: the same recording goes on in a new file
(`<bag>_1.mcap`), the repeats that the writers' kept history sends it again are dropped on
reading, and the bag reads as one (BagReader, and with it `bag info`, `compare`, `replay`)."""
import pytest
import yaml
from rclpy.serialization import serialize_message

from engine_common import qos
from engine_common.bag import BagError, BagReader, BagWriter
from ros_tools.bag_tools import info_text, reindex
from engine_common.bag.yamlfmt import qos_to_dict

from test_bag_format import DIAG_T, MEAS_T, diag, measurement

T0 = 1_000_000_000
CUSTOM = {"numerics": "x86_64 test"}


def write(w, cycles, order=("/engine/measurement", "/diagnostics")):
    for topic in order:      # a respawned recorder meets the topics in another order
        w.add_topic(topic, MEAS_T if topic == "/engine/measurement" else DIAG_T,
                    [qos_to_dict(qos.LOCKSTEP)])
    for k in cycles:
        t = T0 + k * 1000
        w.write("/engine/measurement", serialize_message(measurement(k)), t)
        w.write("/diagnostics", serialize_message(diag(k)), t + 1)


def killed(path, session, cycles):
    """A writer that wrote `cycles` and was then killed: what it had flushed stays."""
    w = BagWriter(path, session=session, chunk_size=4096, custom_data=CUSTOM)
    write(w, cycles)
    w.flush()
    w._mcap.add_message(0, log_time=0, data=b"cut", publish_time=0)   # half a chunk, unflushed
    w._stream.close()


def test_a_respawned_recorder_continues_the_bag_and_repeats_are_dropped(tmp_path):
    bag = tmp_path / "run"
    killed(bag, "s1", range(0, 100))
    assert not (bag / "metadata.yaml").exists()
    with BagWriter(bag, session="s1", custom_data=CUSTOM) as w:
        assert w.file.name == "run_1.mcap"
        # the kept history: cycles 80..99 come again, byte for byte, then the run goes on
        write(w, range(80, 200), order=("/diagnostics", "/engine/measurement"))
    r = BagReader(bag)
    assert [f.name for f in r.files] == ["run_0.mcap", "run_1.mcap"]
    assert r.complete                                  # the cut file was repaired at close
    meas = [m.msg.cycle for m in r.messages(["/engine/measurement"])]
    assert meas == list(range(200))
    assert r.topics["/diagnostics"].message_count == 200 and r.message_count == 400
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == ["run_0.mcap", "run_1.mcap"]
    assert [f["message_count"] for f in info["files"]] == [200, 200]
    assert info["message_count"] == 400
    assert info["custom_data"] == r.custom_data == CUSTOM
    text = info_text(r)
    assert "Files:             run_0.mcap\n                   run_1.mcap" in text
    assert "Count: 200 " in text and "cut off" not in text


def test_a_bag_of_another_recording_or_a_closed_one_is_not_continued(tmp_path):
    bag = tmp_path / "run"
    killed(bag, "s1", range(10))
    with pytest.raises(BagError, match="another recording"):
        BagWriter(bag, session="s2")
    with pytest.raises(BagError, match="already exists"):
        BagWriter(bag)                                  # no session: as ros2 bag record
    with BagWriter(bag, session="s1") as w:
        write(w, range(10, 20))
    with pytest.raises(BagError, match="holds a closed bag"):
        BagWriter(bag, session="s1")


def test_reindex_repairs_every_cut_file_of_a_split_bag(tmp_path):
    bag = tmp_path / "run"
    killed(bag, "s1", range(0, 50))
    killed(bag, "s1", range(40, 90))                    # killed again, before it closed
    r = BagReader(bag)
    assert not r.complete and len(r.files) == 2
    assert [m.msg.cycle for m in r.messages(["/engine/measurement"])] == list(range(90))
    info = reindex(bag)
    assert info["relative_file_paths"] == ["run_0.mcap", "run_1.mcap"]
    r = BagReader(bag)
    assert r.complete and r.topics["/engine/measurement"].message_count == 90
    assert r.custom_data == CUSTOM                      # the fingerprint survives the repair
