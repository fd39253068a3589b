"""Reference profiles: the committed paper profiles, CSV parsing errors, the player."""
import numpy as np
import pytest

from engine_sim_node.reference import (PAPER_CYCLES, UNSEEN, Profile, ProfileError,
                                       ReferencePlayer, builtin_path, load, load_csv,
                                       paper_profile, random_profile, unseen_profile)


@pytest.mark.parametrize("name,speed,windows", [("paper_1500", 1500.0, (800, 1050)),
                                                ("paper_1200", 1200.0, (450, 650))])
def test_paper_profiles_shape(name, speed, windows):
    p = load(name)
    assert p.cycles == PAPER_CYCLES
    assert np.all(p.speed_rpm == speed)
    assert p.torque_ref_nm.min() >= 120.0 and p.torque_ref_nm.max() <= 320.0
    steps = np.nonzero(np.diff(p.torque_ref_nm))[0] + 1
    dwells = np.diff(np.r_[0, steps, p.cycles + 1])
    assert dwells.min() >= 50
    assert dwells[:-1].max() <= 150
    for lo, hi in ((800, 1050), (450, 650)):
        assert np.any((steps >= lo) & (steps <= hi)), f"no step in {lo}-{hi}"


def test_committed_profiles_are_the_generator_output(tmp_path):
    for name, speed, seed in (("paper_1500", 1500.0, 1500), ("paper_1200", 1200.0, 1200)):
        paper_profile(speed, seed, name).to_csv(tmp_path / f"{name}.csv")
        assert (tmp_path / f"{name}.csv").read_text() == builtin_path(name).read_text()


def test_the_unseen_profile_is_committed_as_generated_and_sweeps_the_range(tmp_path):
    unseen_profile().to_csv(tmp_path / "u.csv")
    assert (tmp_path / "u.csv").read_text() == builtin_path(UNSEEN).read_text()
    p = load(UNSEEN)
    assert p.cycles == PAPER_CYCLES
    assert p.speed_rpm.min() <= 1175 and p.speed_rpm.max() >= 1725
    assert 1150 <= p.speed_rpm.min() and p.speed_rpm.max() <= 1750
    assert np.abs(np.diff(p.speed_rpm)).max() <= 6.0
    assert 120.0 <= p.torque_ref_nm.min() and p.torque_ref_nm.max() <= 320.0
    moves = np.abs(np.diff(p.torque_ref_nm))
    assert (moves >= 40.0).sum() >= 3, "torque steps"
    assert ((moves > 0) & (moves < 10.0)).sum() >= 60, "torque ramps"
    # torque steps while the speed ramps as well as while it holds
    ramping = np.diff(p.speed_rpm) != 0
    assert np.any(ramping & (moves >= 40.0)) and np.any(~ramping & (moves >= 40.0))
    assert not np.array_equal(unseen_profile(seed=1).speed_rpm, p.speed_rpm)


def test_random_profile_is_seeded_and_in_range():
    a, b = random_profile(3, 2000), random_profile(3, 2000)
    assert np.array_equal(a.torque_ref_nm, b.torque_ref_nm)
    assert not np.array_equal(a.torque_ref_nm, random_profile(4, 2000).torque_ref_nm)
    assert a.cycles == 2000
    assert 1200 <= a.speed_rpm.min() and a.speed_rpm.max() <= 1800
    assert len(np.unique(a.speed_rpm)) > 2


def write(tmp_path, text):
    f = tmp_path / "p.csv"
    f.write_text(text)
    return f


@pytest.mark.parametrize("text,needle", [
    ("cycle,torque\n0,1\n", ":1: header"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,abc,1500\n", ":3: not a number"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n2,100,1500\n", ":3: cycle 2 out of order"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,100\n", ":3: expected 3 columns"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,nan,1500\n", ":3: torque_ref_nm"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,100,9000\n", ":3: speed_rpm"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,1e9,1500\n",
     ":3: torque_ref_nm must lie in 0..600 N m, got 1e.09"),
    ("cycle,torque_ref_nm,speed_rpm\n0,100,1500\n", "at least one cycle"),
])
def test_malformed_csv_is_refused_naming_the_line(tmp_path, text, needle):
    with pytest.raises(ProfileError, match=needle.replace("(", r"\(")):
        load_csv(write(tmp_path, text))


def test_a_csv_saved_with_a_utf8_bom_reads_as_any_other(tmp_path):
    f = tmp_path / "bom.csv"
    f.write_bytes("cycle,torque_ref_nm,speed_rpm\r\n0,100,1500\r\n1,120,1500\r\n"
                  .encode("utf-8-sig"))
    prof = load_csv(f)
    assert prof.cycles == 1 and list(prof.torque_ref_nm) == [100.0, 120.0]


def test_csv_round_trip_and_truncation(tmp_path):
    f = write(tmp_path, "cycle,torque_ref_nm,speed_rpm\n0,100,1500\n1,150,1500\n2,200,1400\n")
    p = load(str(f))
    assert p.cycles == 2 and p.speed_rpm[2] == 1400
    assert p.truncated(1).cycles == 1
    r = p.repeated(7)
    assert r.cycles == 7 and list(r.torque_ref_nm) == [100, 150, 200] * 2 + [100, 150]
    assert list(r.speed_rpm[2:4]) == [1400, 1500]
    with pytest.raises(ProfileError, match="at least one cycle"):
        p.repeated(0)
    with pytest.raises(ProfileError, match="unknown profile"):
        load("no_such_profile")


def test_player_final_flag_and_preview():
    p = Profile("t", np.array([100.0, 110.0, 120.0, 130.0]), np.full(4, 1500.0))
    pl = ReferencePlayer(p, preview=2)
    assert pl.at(1) == (110.0, 1500.0, False, [120.0, 130.0])
    assert pl.at(3) == (130.0, 1500.0, True, [130.0, 130.0])
    with pytest.raises(IndexError):
        pl.at(4)
    ramp = ReferencePlayer(Profile("r", np.full(4, 200.0), np.array([1000.0, 1100.0, 1200.0,
                                                                      1300.0])), preview=2)
    assert ramp.speed_preview(1) == [1200.0, 1300.0]      # the cycles the torque preview covers
    assert ramp.speed_preview(3) == [1300.0, 1300.0]      # held past the end, as the torque is


def test_sweep_profiles_are_paper_1500_scaled_to_each_speeds_torque_range(tmp_path):
    from benchmark_ecu_node.maps import load_maps
    from engine_mpc.sweep import sweep_profiles, torque_range, write_profiles
    from engine_sim_node.reference import SWEEP
    maps = load_maps()
    base = load("paper_1500")
    lo0, hi0 = torque_range(maps, 1500.0)
    for name, prof in sweep_profiles(maps).items():
        assert name in SWEEP and load(name).cycles == base.cycles
        n = float(prof.speed_rpm[0])
        assert np.all(prof.speed_rpm == n)
        lo, hi = torque_range(maps, n)
        # the same steps at the same cycles, mapped onto the speed's min-to-full-load range
        frac0 = (base.torque_ref_nm - lo0) / (hi0 - lo0)
        assert np.allclose((prof.torque_ref_nm - lo) / (hi - lo), frac0, atol=0.1 / (hi - lo))
    assert np.array_equal(load("sweep_1500").torque_ref_nm, base.torque_ref_nm)
    # the committed CSVs are the generator's output
    for p in write_profiles(tmp_path):
        assert p.read_text() == builtin_path(p.stem).read_text()


def test_references_run_one_cycle_ahead_of_the_measurements():
    from engine_sim_node.reference import answer_cycles
    # measurement 0 opens the run with references 1 and 2; measurement k then sends k+2
    assert list(answer_cycles(0, 1, 100)) == [1, 2]
    assert list(answer_cycles(5, 1, 100)) == [7]
    # none past the profile's last cycle: measurement 99 of 100 sends nothing more
    assert list(answer_cycles(98, 1, 100)) == [100]
    assert list(answer_cycles(99, 1, 100)) == []
    # ahead 0 is the plain protocol: reference k+1 on measurement k
    assert [list(answer_cycles(k, 0, 3)) for k in range(4)] == [[1], [2], [3], []]
    assert list(answer_cycles(0, 3, 2)) == [1, 2]
    # every cycle 1..N is sent exactly once over a run, whatever the lead
    for ahead in (0, 1, 2, 5):
        sent = [c for k in range(50) for c in answer_cycles(k, ahead, 49)]
        assert sent == list(range(1, 50))
    with pytest.raises(ValueError):
        answer_cycles(0, -1, 10)
