"""Messages as `ros2 topic echo` prints them (the converter behind `engine-mpc topic echo`), and
the rate statistics of `topic hz`."""
import pytest
import yaml

from engine_common import msgs
from ros_tools.introspect import format_hz, hz_stats
from ros_tools.msgyaml import get_field, to_data, to_yaml
from engine_interfaces.msg import LstmState


def test_yaml_like_ros2_topic_echo():
    ref = msgs.reference(3, 250.0, 1500.0, False, "paper_1500", [1.0, 2.5], 0.24)
    text = to_yaml(ref)
    assert text.startswith("header:\n  stamp:\n    sec: 0\n    nanosec: 240000000\n  frame_id: ''\n"
                           "cycle: 3\ntorque_ref_nm: 250.0\n")
    assert "final: false\nprofile: paper_1500\ntorque_ref_preview_nm:\n- 1.0\n- 2.5\n" in text
    assert yaml.safe_load(text)["torque_ref_preview_nm"] == [1.0, 2.5]
    assert "torque_ref_preview_nm: []" in to_yaml(msgs.reference(1, 1.0, 1500.0, True, "p"))
    assert to_yaml(ref, flow_style=True).startswith("{header: {stamp: {sec: 0, nanosec: 240000000}")


def test_truncation_and_fields():
    s = LstmState(cycle=2, x=[0.5] * 200, reason="r" * 300)
    d = to_data(s, truncate_length=128)
    assert len(d["x"]) == 129 and d["x"][-1] == "..." and d["x"][0] == 0.5
    assert d["reason"] == "r" * 128 + "..."
    assert len(to_data(s)["x"]) == 200
    assert to_data(s, no_arr=True)["x"].startswith("<sequence type")
    assert get_field(s, "cycle") == 2 and get_field(msgs.reference(1, 1.0, 1.0, 0, "p"), "header.stamp.sec") == 0
    with pytest.raises(KeyError):
        get_field(s, "header.nope")


def test_hz_statistics():
    stamps = [0.0, 0.1, 0.2, 0.3, 0.5]
    rate, lo, hi, std, window = hz_stats(stamps)
    assert rate == pytest.approx(8.0) and lo == pytest.approx(0.1) and hi == pytest.approx(0.2)
    assert window == 5 and std == pytest.approx(0.0433, abs=1e-3)
    assert format_hz((8.0, 0.1, 0.2, 0.0433, 5)) == \
        "average rate: 8.000\n\tmin: 0.100s max: 0.200s std dev: 0.04330s window: 5"
    assert hz_stats([1.0]) is None
