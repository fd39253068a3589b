"""Data generation: file contents, shapes, APRBS holds, limits, determinism."""
import json

import numpy as np
import pytest

from engine_sim_node import datagen
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT


def _holds(x):
    """Run lengths of a piecewise-constant signal."""
    change = np.nonzero(np.diff(x) != 0)[0]
    edges = np.concatenate([[0], change + 1, [len(x)]])
    return np.diff(edges)


def test_aprbs_holds_and_levels():
    rng = np.random.default_rng(0)
    vals, holds = datagen.aprbs(5000, rng, 10.0, 80.0)
    assert sum(holds) == 5000
    assert all(2 <= h <= 50 for h in holds[:-1])
    assert 1 <= holds[-1] <= 50
    assert vals.min() >= 10.0 and vals.max() <= 80.0
    # log-uniform: more short holds than long ones, both ends present
    h = np.array(holds[:-1])
    assert (h <= 7).sum() > (h >= 30).sum() > 0
    assert h.min() == 2 and h.max() >= 45


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("dg") / "d.npz"
    rc = datagen.main(["--cycles", "400", "--segment-cycles", "200", "--seed", "5", "--out", str(out),
                       "--no-progress"])
    assert rc == 0
    return out


def test_file_contents_and_shapes(small):
    d = np.load(small)
    n = 400
    assert d["u"].shape == (n, 3) and d["y"].shape == (n, 3)
    assert list(d["input_names"]) == ["fq_mg", "soi_cad_atdc", "vgt_pct"]
    assert list(d["output_names"]) == ["torque_nm", "p_man_pa", "nox_ppm"]
    assert d["extra"].shape == (n, len(d["extra_names"]))
    assert "p_exh_pa" in list(d["extra_names"]) and "nox_cyl_ppm" in list(d["extra_names"])
    assert d["speed_rpm"].shape == (n,) and np.all(d["speed_rpm"] == 1500.0)
    np.testing.assert_array_equal(d["segment"], np.repeat([0, 1], 200))
    np.testing.assert_array_equal(d["cycle"], np.tile(np.arange(200), 2))
    s = json.loads(str(d["settings_json"]))
    assert s["cycles"] == n and s["seed"] == 5 and s["segment_cycles"] == 200 and "version" in s
    assert np.all(np.isfinite(d["u"])) and np.all(np.isfinite(d["y"])) and np.all(np.isfinite(d["extra"]))
    # plausible outputs
    assert d["y"][:, 0].min() > 0 and d["y"][:, 1].min() > 1.0e5 and d["y"][:, 2].min() >= 0


def test_inputs_in_limits_and_holds(small):
    d = np.load(small)
    u = d["u"]
    for j, r in enumerate((FQ_MG, SOI_CAD_ATDC, VGT_PCT)):
        assert u[:, j].min() >= r.lo and u[:, j].max() <= r.hi
        for seg in (0, 1):
            h = _holds(u[d["segment"] == seg, j])
            assert np.all(h[:-1] >= 2) and np.all(h <= 50)
            assert len(h) >= 4
    # the three inputs switch independently
    sw = np.diff(u[:200], axis=0) != 0
    assert not np.array_equal(sw[:, 0], sw[:, 1])


def test_segments_start_settled_and_independent(small):
    d = np.load(small)
    y = d["y"]
    # the two segments start from different random steady states
    assert abs(y[0, 1] - y[200, 1]) > 1.0
    # each first cycle is at the steady state of its first input: P_man barely moves in cycle 0
    e = list(d["extra_names"])
    assert abs(d["extra"][0, e.index("nox_cyl_ppm")] - y[0, 2]) < 1e-6 * max(1.0, y[0, 2])


def test_deterministic_per_seed():
    a = datagen.generate(cycles=60, seed=3, segment_cycles=30)
    b = datagen.generate(cycles=60, seed=3, segment_cycles=30)
    c = datagen.generate(cycles=60, seed=4, segment_cycles=30)
    np.testing.assert_array_equal(a["u"], b["u"])
    np.testing.assert_array_equal(a["y"], b["y"])
    assert not np.array_equal(a["u"], c["u"])
    an = datagen.generate(cycles=60, seed=3, segment_cycles=30, noise=True)
    bn = datagen.generate(cycles=60, seed=3, segment_cycles=30, noise=True)
    np.testing.assert_array_equal(an["y"], bn["y"])
    assert not np.array_equal(an["y"], a["y"])


def test_split_rows_follow_segments():
    d = datagen.generate(cycles=100, seed=1, segment_cycles=10)
    n = len(d["segment"])
    assert n == 100
    k = int(0.8 * n)
    assert d["segment"][:k].max() < d["segment"][k:].min()


def test_help_prog(capsys):
    with pytest.raises(SystemExit):
        datagen.main(["--help"])
    out = capsys.readouterr().out
    assert "engine-mpc datagen" in out and "--segment-cycles" in out and "--noise" in out


def test_speed_schedule_holds_and_ramps_at_a_dyno_rate():
    rng = np.random.default_rng(4)
    n = datagen.speed_schedule(6000, rng, 1000.0, 2000.0, hold_min=50, hold_max=400,
                               rate_min=50.0, rate_max=400.0)
    assert n.min() >= 1000.0 and n.max() <= 2000.0
    step = np.abs(np.diff(n))
    # never a step: a ramp moves at most 400 rpm/s over one cycle (120/n s)
    assert np.all(step <= 400.0 * 120.0 / np.minimum(n[:-1], n[1:]) + 1e-9)
    held = _holds(n)
    assert held.max() >= 50 and (held >= 50).sum() >= 5     # held levels between the ramps
    assert np.ptp(n) > 600                                   # the range is covered
    with pytest.raises(ValueError, match="inside"):
        datagen.speed_schedule(10, rng, 500.0, 2000.0)
    with pytest.raises(ValueError, match="rates"):
        datagen.speed_schedule(10, rng, 1000.0, 2000.0, rate_min=0.0)


def test_a_speed_schedule_leaves_the_actuator_sequences_of_a_seed_alone(tmp_path):
    fixed = datagen.generate(cycles=600, seed=3, segment_cycles=300)
    varied = datagen.generate(cycles=600, seed=3, segment_cycles=300, speed_range=(1000, 2000))
    assert np.array_equal(fixed["u"], varied["u"])
    n = varied["speed_rpm"]
    assert n.shape == (600,) and n.min() >= 1000 and n.max() <= 2000 and np.ptp(n) > 100
    assert np.all(fixed["speed_rpm"] == 1500.0)
    s = json.loads(str(varied["settings_json"]))
    assert s["speed_schedule"]["range_rpm"] == [1000.0, 2000.0] and s["speed_rpm"] is None
    assert "speed_schedule" not in json.loads(str(fixed["settings_json"]))
    # the plant ran at the scheduled speed: torque differs where only the speed does
    assert not np.allclose(fixed["y"], varied["y"])


def test_a_bad_speed_range_is_one_line_and_exit_2(tmp_path, capsys):
    rc = datagen.main(["--cycles", "10", "--speed-range", "2000", "1000", "--out",
                       str(tmp_path / "x.npz"), "--no-progress"])
    assert rc == 2 and "speed range" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()
