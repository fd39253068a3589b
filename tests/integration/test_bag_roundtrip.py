"""Bags of live lockstep runs: record with the bag_recorder, play back into a second recorder,
and replay a run into live nodes that answer it (`bag play --clock`)."""
import subprocess
import sys
import time
from pathlib import Path

import pytest

from engine_common import topics
from engine_common.bag import BagReader
from engine_common.procgraph import NodeSpec, ProcessGraph, isolated_env
from engine_common.loopgraph import closed_loop_graph

BIN = Path(sys.executable).parent
CYCLES = 100
RELIABLE = [topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND, topics.RUN_STATUS,
            topics.DIAGNOSTICS]
RECORDED = RELIABLE + [topics.CLOCK, topics.READY]


def wait_for_lines(graph, name, needles, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = "\n".join(graph.output[name])
        if all(n in text for n in needles):
            return
        time.sleep(0.05)
    raise AssertionError(f"{name} never said {needles}: {graph.output[name][-10:]}")


def play(domain, bag, *args, timeout=60):
    out = subprocess.run([str(BIN / "engine-mpc"), "bag", "play", str(bag), *args],
                         env=isolated_env(domain), capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, new_domain):
    bag = tmp_path_factory.mktemp("bags") / "run"
    domain = new_domain()
    specs = closed_loop_graph("fixed", "paper_1500", (1500.0, 46.0, 2.0, 85.0), cycles=CYCLES,
                              bag=str(bag), record=RECORDED, supervised=False,
                              node_params={"fixed_command_node": dict(
                                  fq_mg=46.0, soi_cad_atdc=2.0, vgt_pct=85.0)}).nodes
    with ProcessGraph(specs, domain) as graph:
        codes = graph.wait(90.0)
        out = dict(graph.output)
    assert codes == {n.name: 0 for n in specs}, out
    return bag, domain


def by_topic(reader, names):
    return {t: [m.msg for m in reader.messages([t])] for t in names}


def test_recorder_holds_the_whole_lockstep_run(recorded):
    bag, _ = recorded
    r = BagReader(bag)
    assert r.complete
    meas = [m.msg.cycle for m in r.messages([topics.MEASUREMENT])]
    assert meas == list(range(CYCLES + 1))          # nothing lost, in order, the final one too
    assert [m.msg.cycle for m in r.messages([topics.REFERENCE])] == list(range(1, CYCLES + 1))
    assert [m.msg.cycle for m in r.messages([topics.COMMAND])] == list(range(1, CYCLES + 1))
    status = [m.msg for m in r.messages([topics.RUN_STATUS])]
    assert status[-1].done and status[-1].cycle == CYCLES
    ready = {m.msg.node: m.msg.role for m in r.messages([topics.READY]) if m.msg.ready}
    assert ready["/bag_recorder"] == "recorder"
    # log time is the receive time; publish time the sender's timestamp, never after receipt
    for m in r.raw_messages([topics.MEASUREMENT]):
        assert 0 < m.publish_time_ns <= m.log_time_ns
    assert r.topics[topics.MEASUREMENT].offered_qos_profiles[0]["reliability"] == "reliable"
    assert r.topics[topics.CLOCK].offered_qos_profiles[0]["reliability"] == "best_effort"


def test_recorded_run_reads_in_rosbags(recorded):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    bag, _ = recorded
    store = get_typestore(Stores.EMPTY)
    with Reader(bag) as reader:
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        n = sum(1 for c, _, d in reader.messages() if store.deserialize_cdr(d, c.msgtype) is not None)
    assert n == BagReader(bag).message_count


def test_play_into_a_second_recorder_gives_the_same_bag(recorded, tmp_path, domain_id):
    bag, _ = recorded
    copy = tmp_path / "copy"
    played = RELIABLE + [topics.CLOCK]
    rec = subprocess.Popen([str(BIN / "engine-mpc"), "bag", "record", "-o", str(copy), *played],
                           env=isolated_env(domain_id), stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        play(domain_id, bag, "--topics", *played, "--wait-for-subscribers", "1")
        out, _ = rec.communicate(timeout=30)   # it stops by itself: run done, final measurement held
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0, out
    a, b = BagReader(bag), BagReader(copy)
    assert b.complete
    ma, mb = by_topic(a, played), by_topic(b, played)
    for t in RELIABLE:
        assert mb[t] == ma[t], t            # same messages, decoded equal, same order
    it = iter(ma[topics.CLOCK])             # /clock is best effort: in order, none invented
    assert all(any(c == x for x in it) for c in mb[topics.CLOCK]) and mb[topics.CLOCK]
    assert b.topics[topics.MEASUREMENT].offered_qos_profiles[0]["reliability"] == "reliable"


def test_play_waits_for_a_late_subscriber(recorded, tmp_path, domain_id):
    """--wait-for-subscribers: nothing is published before the reader is there, so a recorder
    started seconds after the player still gets every message; without it, all would be lost."""
    bag, _ = recorded
    d = domain_id
    copy = tmp_path / "late"
    played = [topics.MEASUREMENT, topics.RUN_STATUS]
    player = subprocess.Popen([str(BIN / "engine-mpc"), "bag", "play", str(bag), "--topics",
                               *played, "--wait-for-subscribers", "1"], env=isolated_env(d),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(3.0)             # the player is up and waiting
        assert player.poll() is None, player.communicate()[0]
        rec = subprocess.run([str(BIN / "engine-mpc"), "bag", "record", "-o", str(copy), *played],
                             env=isolated_env(d), capture_output=True, text=True, timeout=60)
        out, _ = player.communicate(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
    assert player.returncode == 0, out
    assert rec.returncode == 0, rec.stderr
    got = [m.msg.cycle for m in BagReader(copy).messages([topics.MEASUREMENT])]
    assert got == list(range(CYCLES + 1))


def test_play_gives_up_waiting_with_a_clear_line(recorded, domain_id):
    bag, _ = recorded
    out = subprocess.run([str(BIN / "engine-mpc"), "bag", "play", str(bag), "--topics",
                          topics.MEASUREMENT, "--wait-for-subscribers", "2", "--wait-timeout", "1"],
                         env=isolated_env(domain_id), capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert out.stderr.strip().splitlines() == [
        f"error: waited 1 s for subscribers, nothing played: {topics.MEASUREMENT} has 0 of 2"]


def test_replay_into_live_nodes_answers_as_recorded(recorded, tmp_path, domain_id):
    """The reference node answers the replayed measurements with references, the fixed-command
    controller answers measurements + recorded references with commands (remapped so that they
    do not mix with the recorded ones); both answers equal what the live run sent."""
    bag, _ = recorded
    d = domain_id
    answers = tmp_path / "answers"
    specs = [
        NodeSpec("reference_node", "reference_node",
                 dict(profile="paper_1500", cycles=CYCLES),
                 remaps={topics.REFERENCE: "/replay/reference"}),
        NodeSpec("fixed_command_node", "fixed_command_node",
                 dict(fq_mg=46.0, soi_cad_atdc=2.0, vgt_pct=85.0),
                 remaps={topics.COMMAND: "/replay/command"}),
        NodeSpec("bag_recorder", "bag_recorder",
                 dict(output=str(answers), topics=["/replay/reference", "/replay/command"],
                      final_topic="/replay/command")),
    ]
    with ProcessGraph(specs, d) as graph:
        wait_for_lines(graph, "bag_recorder", ["subscribed to /replay/reference",
                                               "subscribed to /replay/command"])
        play(d, bag, "--clock", "100", "--topics", topics.MEASUREMENT, topics.REFERENCE,
             topics.RUN_STATUS, "--wait-for-subscribers", "1", f"{topics.MEASUREMENT}=2")
        codes = graph.wait(30.0)
    assert codes == {"reference_node": 0, "fixed_command_node": 0, "bag_recorder": 0}, graph.output
    live, replay = BagReader(bag), BagReader(answers)
    assert replay.by_cycle("/replay/reference") == live.by_cycle(topics.REFERENCE)
    assert replay.by_cycle("/replay/command") == live.by_cycle(topics.COMMAND)
    assert len(replay.by_cycle("/replay/command")) == CYCLES
