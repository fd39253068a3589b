"""ESM API contract: batch == single, determinism, noise, state handling, finiteness."""
import dataclasses
import math

import numpy as np
import pytest

from engine_sim_node.esm import BatchEngineModel, EngineModel, EngineOutputs, EngineParams
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT

REQUIRED = ("torque_nm", "p_man_pa", "nox_ppm", "nox_cyl_ppm", "p_exh_pa", "t_man_k", "t_exh_k",
            "turbo_speed_rpm", "air_lambda", "p_max_pa", "ca50_cad_atdc", "bsfc_g_per_kwh",
            "brake_efficiency", "imep_pa", "fmep_pa", "air_mass_mg")


def _inputs(rng, n):
    return (rng.uniform(FQ_MG.lo, FQ_MG.hi, n), rng.uniform(SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi, n),
            rng.uniform(VGT_PCT.lo, VGT_PCT.hi, n), rng.uniform(1000.0, 2200.0, n))


def test_outputs_dataclass_fields():
    names = {f.name for f in dataclasses.fields(EngineOutputs)}
    assert set(REQUIRED) <= names
    o = EngineModel().reset()
    d = o.to_dict()
    for k in REQUIRED:
        assert isinstance(d[k], float), k
    assert isinstance(EngineParams(), EngineParams)


def test_batch_equals_single():
    rng = np.random.default_rng(3)
    n = 4
    u0 = _inputs(rng, n)
    b = BatchEngineModel(n)
    ob = [b.reset(*u0)]
    seq = [_inputs(rng, n) for _ in range(12)]
    for u in seq:
        ob.append(b.step(*u))
    for i in range(n):
        m = EngineModel()
        os_ = [m.reset(*(x[i] for x in u0))]
        for u in seq:
            os_.append(m.step(*(x[i] for x in u)))
        for k, (a, s) in enumerate(zip(ob, os_)):
            for name, sv in s.to_dict().items():
                bv = getattr(a, name)[i]
                if math.isinf(sv):
                    assert bv == sv
                    continue
                assert abs(bv - sv) <= 1e-12 * max(abs(sv), 1e-300), (i, k, name, bv, sv)
        np.testing.assert_allclose(m.get_state(), b.get_state()[i], rtol=1e-12)


def test_steady_state_does_not_disturb_state():
    m = EngineModel()
    m.reset(30.0, 4.0, 80.0, 1500.0)
    m.step(50.0, 0.0, 95.0, 1500.0)
    s0 = m.get_state().copy()
    m.steady_state(70.0, 8.0, 75.0, 1800.0)
    np.testing.assert_array_equal(m.get_state(), s0)
    # and the next step is the same as without the steady_state call
    a = m.step(50.0, 0.0, 95.0, 1500.0)
    m2 = EngineModel()
    m2.set_state(s0)
    b = m2.step(50.0, 0.0, 95.0, 1500.0)
    assert a.to_dict() == b.to_dict()


def test_reset_returns_the_steady_state():
    m = EngineModel()
    r = m.reset(46.0, 2.0, 85.0, 1500.0)
    ss = m.steady_state(46.0, 2.0, 85.0, 1500.0)
    for k in REQUIRED:
        assert getattr(r, k) == pytest.approx(getattr(ss, k), rel=1e-12), k
    # settled: stepping with the same inputs does not move
    for _ in range(5):
        o = m.step(46.0, 2.0, 85.0, 1500.0)
    for k in ("torque_nm", "p_man_pa", "nox_ppm", "turbo_speed_rpm", "p_exh_pa", "t_exh_k"):
        assert getattr(o, k) == pytest.approx(getattr(r, k), rel=1e-6), k
    assert r.nox_ppm == pytest.approx(r.nox_cyl_ppm, rel=1e-12)


def test_snapshot_restore():
    m = EngineModel()
    m.reset(40.0, 2.0, 85.0, 1500.0)
    m.step(60.0, 2.0, 90.0, 1500.0)
    s = m.get_state()
    a = [m.step(20.0, 8.0, 72.0, 1500.0).to_dict() for _ in range(3)]
    m.set_state(s)
    b = [m.step(20.0, 8.0, 72.0, 1500.0).to_dict() for _ in range(3)]
    assert a == b


def test_noise_off_by_default_and_deterministic_per_seed():
    m0 = EngineModel()
    assert m0.noise is False
    o0 = m0.reset(46.0, 2.0, 85.0, 1500.0)
    o0b = m0.step(46.0, 2.0, 85.0, 1500.0)
    assert o0b.torque_nm == pytest.approx(o0.torque_nm, rel=1e-6)
    runs = []
    for seed in (7, 7, 8):
        m = EngineModel(noise=True, seed=seed)
        m.reset(46.0, 2.0, 85.0, 1500.0)
        runs.append([m.step(46.0, 2.0, 85.0, 1500.0) for _ in range(20)])
    t = [np.array([o.torque_nm for o in r]) for r in runs]
    np.testing.assert_array_equal(t[0], t[1])
    assert not np.array_equal(t[0], t[2])
    # noise is on the measured signals, of the documented size, not on the physics
    assert 0.5 < np.std(t[0] - o0.torque_nm) < 5.0
    pm = np.array([o.p_man_pa for o in runs[0]])
    assert 100.0 < np.std(pm - o0.p_man_pa) < 2000.0
    nox = np.array([o.nox_ppm for o in runs[0]])
    assert np.std(nox) > 1.0
    cyl = np.array([o.nox_cyl_ppm for o in runs[0]])
    assert np.allclose(cyl, o0.nox_cyl_ppm, rtol=1e-6)


def test_batch_deterministic_with_noise():
    rng = np.random.default_rng(0)
    u = _inputs(rng, 5)
    res = []
    for _ in range(2):
        b = BatchEngineModel(5, noise=True, seed=42)
        b.reset(*u)
        res.append(np.array([b.step(*u).nox_ppm for _ in range(5)]))
    np.testing.assert_array_equal(res[0], res[1])


def test_inputs_clamped_silently():
    m = EngineModel()
    m.reset()
    s = m.get_state()
    a = m.step(200.0, -30.0, 10.0, 1500.0)
    m.set_state(s)
    b = m.step(FQ_MG.hi, SOI_CAD_ATDC.lo, VGT_PCT.lo, 1500.0)
    assert a.to_dict() == b.to_dict()
    assert a.fq_mg == FQ_MG.hi


def test_ten_thousand_random_cycles_finite():
    rng = np.random.default_rng(11)
    n = 1000
    b = BatchEngineModel(n)
    b.reset(*_inputs(rng, n))
    lo_speed, hi_speed = 800.0, 2500.0
    for _ in range(10):
        fq, soi, vgt, _ = _inputs(rng, n)
        speed = rng.uniform(lo_speed, hi_speed, n)
        o = b.step(fq, soi, vgt, speed)
        d = o.to_dict()
        for k, v in d.items():
            if k == "bsfc_g_per_kwh":
                ok = np.isfinite(v) | ((v == np.inf) & (d["power_kw"] <= 0))
                assert ok.all(), k
            else:
                assert np.all(np.isfinite(v)), k
        assert np.all(o.p_man_pa > 0.5e5) and np.all(o.p_man_pa < 5e5)
        assert np.all(o.nox_ppm >= 0) and np.all(o.nox_ppm < 1e4)
        assert np.all(o.air_lambda > 0.5)
        assert np.all(np.abs(o.torque_nm) < 800)
    assert np.all(np.isfinite(b.get_state()))


def test_esm_map_table_and_cli(tmp_path, capsys):
    from engine_sim_node import esm_map
    t = esm_map.steady_map([1500.0], [20.0, 46.0], [2.0], [85.0])
    assert t["converged"].all()
    assert t["torque_nm"][1] > t["torque_nm"][0]
    out = tmp_path / "m.csv"
    rc = esm_map.main(["--speeds", "1500", "--fq", "46", "--soi", "2", "--vgt", "85", "--csv", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "torque_nm" in text and "bsfc_g_per_kwh" in text
    lines = out.read_text().splitlines()
    assert len(lines) == 2 and "nox_ppm" in lines[0] and "air_lambda" in lines[0]
    with pytest.raises(SystemExit):
        esm_map.main(["--help"])
    assert "engine-mpc esm-map" in capsys.readouterr().out
