"""Messages and bags, one rule: bags recorded with an older message definition stay readable.
tests/fixtures/paper_1500_ecu_v1 is the first 60 cycles of the ECU's reference bag as it was
recorded before the reference bags were re-recorded with portable numerics: it holds
ActuatorCommand and RunStatus version 1 (before the command tag and the supervisor's counts) and
TorqueReference version 1 (before the speed preview). `messages`, `bag info` and what `bag play`
sends decode them by the bag's own schema into today's types. The committed reference bags hold
today's definitions."""
from pathlib import Path

from rclpy.serialization import deserialize_message

from engine_common import topics
from engine_common.bag import BagReader
from ros_tools.bag_tools import info_text
from engine_common.bag.typesupport import message_definition
from engine_interfaces.msg import ActuatorCommand, RunStatus

REF = Path(__file__).resolve().parents[1] / "fixtures" / "paper_1500_ecu_v1"
TODAY = Path(__file__).resolve().parents[2] / "bags" / "reference" / "paper_1500_ecu"


def test_reference_bags_hold_the_older_definitions():
    r = BagReader(REF)
    assert sorted(r.older_definitions()) == sorted([topics.COMMAND, topics.RUN_STATUS,
                                                    topics.REFERENCE])
    assert "speed_preview_rpm" not in r.topics[topics.REFERENCE].definition
    assert "auth_tag" not in r.topics[topics.COMMAND].definition
    assert "auth_tag" in message_definition("engine_interfaces/msg/ActuatorCommand")
    assert BagReader(TODAY).older_definitions() == []


def test_older_messages_decode_into_todays_types_field_by_field():
    r = BagReader(REF)
    cmds = r.by_cycle(topics.COMMAND)
    assert sorted(cmds) == list(range(1, len(cmds) + 1))
    c = cmds[10]
    assert isinstance(c, ActuatorCommand) and c.source == "ecu" and c.auth_tag == ""
    assert 10.0 <= c.fq_mg <= 80.0 and c.header.stamp.sec >= 0
    meas = r.by_cycle(topics.MEASUREMENT)
    assert meas[10].fq_mg == c.fq_mg             # the command applied at cycle 10
    ref = r.by_cycle(topics.REFERENCE)[10]
    assert ref.speed_rpm == 1500.0 and len(ref.speed_preview_rpm) == 0   # new field: its default
    status = [m.msg for m in r.messages([topics.RUN_STATUS])][-1]
    assert isinstance(status, RunStatus) and status.done and status.fallback_cycles == 0


def test_play_sends_older_messages_as_todays():
    r = BagReader(REF)
    raw = next(m for m in r.playable_messages([topics.COMMAND]))
    msg = deserialize_message(raw.data, ActuatorCommand)    # what a subscriber gets
    assert msg.cycle == 1 and msg.source == "ecu"
    same = next(m for m in r.playable_messages([topics.MEASUREMENT]))
    first = next(m for m in r.raw_messages([topics.MEASUREMENT]))
    assert same.data == first.data               # unchanged definitions pass as recorded


def test_info_names_the_topics_read_by_their_own_schema():
    text = info_text(BagReader(REF))
    assert "older message definition" in text and "/engine/command" in text
