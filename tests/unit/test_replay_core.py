"""The pure part of `engine-mpc replay` (engine_common.bag.replay): what a bag must hold to be
replayed into a controller, the lockstep order of the feed, and the diff report that decides
the exit status. Bags are cut from the committed reference bags."""
import json
import math

import pytest

from engine_common import topics
from ros_tools.bag_cli import subscriber_counts
from engine_common.bag.errors import BagError
from engine_common.bag.replay import Feed, ReplayError, compare_commands, load_inputs, ranges
from engine_mpc.replay import write_report

from bags import ECU, NMPC, cut


@pytest.fixture(scope="module")
def nmpc_inputs():
    return load_inputs(NMPC, "nmpc", preview=4)


def test_a_recorded_run_gives_every_cycle_in_order(nmpc_inputs):
    inp = nmpc_inputs
    assert inp.cycles == list(range(1, 1477))             # command c answers measurement c-1
    assert sorted(inp.measurements) == list(range(0, 1476))
    assert inp.references[1].cycle == 1 and len(inp.references[1].torque_ref_preview_nm) == 4
    # recorded under the supervisor: the NMPC's own command topic is what it answered
    assert inp.source == topics.controller_command("nmpc") and len(inp.recorded) == 1476
    assert not inp.notes
    assert load_inputs(NMPC, "nmpc", preview=4, cycles=10).cycles == list(range(1, 11))


def test_the_controllers_own_command_topic_is_preferred(tmp_path):
    """A supervised run records each controller's own commands: those are what it answered,
    whatever the supervisor forwarded."""
    bag = cut(ECU, tmp_path / "sup", rename={topics.COMMAND: topics.controller_command("ecu")},
              cycles=30)
    inp = load_inputs(bag, "ecu")
    assert inp.source == "/controller/ecu/command" and inp.cycles == list(range(1, 31))


def test_a_bag_of_another_controller_names_the_right_one():
    with pytest.raises(ReplayError, match=r"no command of controller 'nmpc' \(commands in it "
                                          r"come from: ecu\); replay it with --controller ecu"):
        load_inputs(ECU, "nmpc", preview=4)


def test_a_controller_needing_more_preview_than_recorded_is_refused():
    with pytest.raises(ReplayError, match="needs 4 cycles of reference preview; the references "
                                          "in bag .* carry 0"):
        load_inputs(ECU, "ecu", preview=4)


def test_missing_topics_are_named(tmp_path):
    bag = cut(ECU, tmp_path / "noref", drop_topics=(topics.REFERENCE,), cycles=20)
    with pytest.raises(ReplayError, match="has no /reference: it is not the record of a "
                                          "closed-loop run"):
        load_inputs(bag, "ecu")


def test_a_lost_input_is_named(tmp_path):
    bag = cut(ECU, tmp_path / "lost", cycles=40,
              drop=lambda t, m: t == topics.MEASUREMENT and m.cycle == 17)
    with pytest.raises(ReplayError, match="lost measurement 17"):
        load_inputs(bag, "ecu")


def test_a_cut_off_or_broken_file_is_refused(tmp_path):
    bag = cut(ECU, tmp_path / "cut", cycles=200)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(ReplayError, match="was cut off .* `engine-mpc bag reindex"):
        load_inputs(bag, "ecu")
    mcap.write_bytes(b"\x89MC")
    with pytest.raises(BagError, match="not an MCAP file"):
        load_inputs(bag, "ecu")
    with pytest.raises(BagError, match="does not exist"):
        load_inputs(tmp_path / "nothing", "ecu")


def test_a_bag_that_starts_late_says_so(tmp_path):
    bag = cut(ECU, tmp_path / "late", cycles=60, drop=lambda t, m: t in (
        topics.MEASUREMENT, topics.REFERENCE, topics.COMMAND) and m.cycle < 20)
    inp = load_inputs(bag, "ecu")
    assert inp.cycles[0] == 21 and "starts at cycle 20" in inp.notes[0]


def test_the_feed_moves_on_only_for_the_awaited_answer():
    f = Feed([1, 2, 3])
    assert f.current == 1
    assert not f.answered(2, (1, 2, 3))        # not asked for yet
    assert f.answered(1, (1, 2, 3)) and f.current == 2
    assert not f.answered(1, (9, 9, 9))        # a repeat of an earlier answer changes nothing
    assert f.answers[1] == (1.0, 2.0, 3.0)
    assert f.answered(2, (0, 0, 0)) and f.answered(3, (0, 0, 0)) and f.done
    assert f.current is None and not f.answered(4, (0, 0, 0))
    with pytest.raises(ValueError):
        Feed([])


def test_identical_commands_pass_and_any_difference_fails(nmpc_inputs):
    rec = nmpc_inputs.recorded
    same = compare_commands(nmpc_inputs, dict(rec), 1e-9)
    assert same.ok and same.cycles == 1476 and same.first_differing is None
    assert all(a.max_abs == 0 and a.max_at is None for a in same.actuators)
    changed = dict(rec)
    changed[300] = (rec[300][0] + 1e-6, rec[300][1], rec[300][2])
    changed[301] = (rec[301][0], rec[301][1], rec[301][2] - 0.5)
    r = compare_commands(nmpc_inputs, changed, 1e-9)
    assert not r.ok and r.differing == [300, 301] and r.first_differing == 300
    fq, soi, vgt = r.actuators
    assert fq.first_over == 300 and math.isclose(fq.max_abs, 1e-6, rel_tol=1e-3)
    assert soi.first_over is None and vgt.max_at == 301 and math.isclose(vgt.max_abs, 0.5)
    assert compare_commands(nmpc_inputs, changed, 1.0).ok     # within a loose tolerance


def test_nan_and_unanswered_cycles_fail(nmpc_inputs):
    rec = dict(nmpc_inputs.recorded)
    rec[5] = (math.nan, rec[5][1], rec[5][2])
    for c in range(1000, 1477):
        del rec[c]
    r = compare_commands(nmpc_inputs, rec, 1e-9)
    assert r.differing == [5] and r.unanswered == list(range(1000, 1477))
    assert not r.ok and "477 cycle(s) unanswered, the first at cycle 1000" in r.summary()
    with pytest.raises(ValueError):
        compare_commands(nmpc_inputs, rec, math.nan)


def test_the_report_files(nmpc_inputs, tmp_path):
    rec = dict(nmpc_inputs.recorded)
    rec[42] = (rec[42][0], rec[42][1] + 0.25, rec[42][2])
    r = compare_commands(nmpc_inputs, rec, 1e-9)
    files = write_report(r, nmpc_inputs, rec, tmp_path)
    assert [f.name for f in files] == ["report.json", "report.md", "commands.png"]
    d = json.loads(files[0].read_text())
    assert d["ok"] is False and d["first_differing"] == 42 and d["differing"] == "42"
    assert d["actuators"][1]["max_abs"] == pytest.approx(0.25)
    assert "| SOI [CAD aTDC] | 0.25 | 42 |" in files[1].read_text()
    assert files[2].stat().st_size > 10_000


def test_ranges():
    assert ranges([]) == ""
    assert ranges([7, 1, 2, 3, 9, 10]) == "1-3, 7, 9-10"


def test_wait_for_subscribers_arguments():
    names = ["/a", "/b"]
    assert subscriber_counts(["1"], names, {}) == {"/a": 1, "/b": 1}
    assert subscriber_counts(["1", "/b=2"], names, {}) == {"/a": 1, "/b": 2}
    assert subscriber_counts(["/x=3"], names, {"/a": "/x"}) == {"/a": 3}   # as remapped
    assert subscriber_counts(["0"], names, {}) == {}
    for bad in (["two"], ["/a=-1"], ["/c=1"]):
        with pytest.raises(BagError):
            subscriber_counts(bad, names, {})
