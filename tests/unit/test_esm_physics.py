"""Physics of the ESM: checks a static map or a fitted polynomial could not pass."""
import math

import numpy as np
import pytest

from engine_sim_node.esm import BatchEngineModel, EngineModel, EngineParams
from engine_sim_node.esm.closed_cycle import make_geometry, run_closed_cycle, u_int, volume
from engine_common.limits import FQ_MG, SOI_CAD_ATDC, VGT_PCT


@pytest.fixture(scope="module")
def params():
    return EngineParams()


def _ss(fq, soi, vgt, speed):
    fq, soi, vgt, speed = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, float)) for x in (fq, soi, vgt, speed)))
    m = BatchEngineModel(fq.shape[0])
    return m.steady_state(fq, soi, vgt, speed)


# ---------------------------------------------------------------- closed cycle
def test_energy_balance_closes(params):
    """Fuel energy released = trapped work (trapezoid of the p trace) + wall heat + delta U."""
    m = EngineModel()
    m.reset(46.0, 2.0, 85.0, 1500.0)
    for fq, soi in ((46.0, 2.0), (80.0, -2.0), (12.0, 11.0)):
        tr = m.closed_cycle_trace(fq, soi, 85.0, 1500.0)
        p = tr["p_trace"][0]
        t = tr["t_trace"][0]
        v = tr["vol"]
        work = np.trapezoid(p, v)
        q_ht = tr["qht_trace"][0].sum()
        m_cyl = tr["m_cyl"][0]
        du = m_cyl * (u_int(params, t[-1]) - u_int(params, t[0]))
        q_fuel = tr["q_released"][0]
        # the released heat is (almost) all the injected fuel at these lean points
        mf = (fq + 9.0) * 1e-6
        assert q_fuel > 0.9 * mf * params.lhv_j_per_kg
        resid = q_fuel - (work + q_ht + du)
        assert abs(resid) / q_fuel < 0.02, (fq, soi, resid / q_fuel)
        # each term is substantial (the test would notice a missing one)
        assert work > 0.3 * q_fuel and q_ht > 0.05 * q_fuel and du > 0.1 * q_fuel


def test_motored_pressure_polytropic(params):
    geo = make_geometry(params)
    n = 3
    p_ivc = np.array([1.0e5, 1.6e5, 2.2e5])
    t_ivc = np.array([320.0, 340.0, 360.0])
    m_cyl = p_ivc * geo.v_ivc / (params.r_air * t_ivc)
    cc = run_closed_cycle(params, geo, p_ivc=p_ivc, t_ivc=t_ivc, m_cyl=m_cyl, m_air=m_cyl,
                          mf_main_kg=np.zeros(n), mf_pilot_kg=np.zeros(n), soi_cad=np.zeros(n),
                          speed_rpm=np.full(n, 1500.0), pilot_advance_cad=8.0, trace=True)
    j0 = int(np.argmin(np.abs(geo.theta)))
    assert abs(geo.theta[j0]) < 1e-9
    p_tdc = cc["p_trace"][:, j0]
    p_poly = p_ivc * (geo.v_ivc / volume(params, 0.0)) ** 1.35
    np.testing.assert_allclose(p_tdc, p_poly, rtol=0.10)
    assert np.all(cc["q_released"] == 0.0)
    # motored p_max at (or just before) TDC; peak temperature from compression ~ 850-1100 K
    assert np.all(np.abs(cc["theta_pmax"]) <= 2.0)
    assert np.all((cc["t_trace"][:, j0] > 800) & (cc["t_trace"][:, j0] < 1150))


def test_ca50_moves_with_soi():
    sois = np.array([-2.0, 1.0, 4.0, 7.0, 11.0])
    o = _ss(46.0, sois, 85.0, 1500.0)
    d = np.diff(o.ca50_cad_atdc)
    assert np.all(d > 1.5), o.ca50_cad_atdc
    # and is later than SOI (ignition delay + burn)
    assert np.all(o.ca50_cad_atdc > sois + 4.0)


def test_torque_rises_with_fq():
    fqs = np.linspace(10, 80, 15)
    for speed in (1200.0, 1500.0, 2000.0):
        o = _ss(fqs, 2.0, 85.0, speed)
        assert np.all(np.diff(o.torque_nm) > 0), (speed, o.torque_nm)


def test_nox_rises_with_advance_falls_with_retard():
    sois = np.linspace(SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi, 14)
    for fq in (20.0, 46.0, 70.0):
        o = _ss(fq, sois, 85.0, 1500.0)
        assert np.all(np.diff(o.nox_cyl_ppm) < 0), (fq, o.nox_cyl_ppm)
        assert o.nox_cyl_ppm[0] > 2.0 * o.nox_cyl_ppm[-1]


def test_nox_mid_load_in_hundreds_and_a_real_trade():
    o = _ss(46.0, np.array([2.0, 6.0, 11.0]), 85.0, 1500.0)
    assert 200.0 < o.nox_cyl_ppm[1] < 1000.0
    # retarding SOI lowers NOx below the 500 ppm limit ... at a torque (fuel) cost
    assert o.nox_cyl_ppm[2] < 500.0 < o.nox_cyl_ppm[0]
    assert o.torque_nm[2] < o.torque_nm[0] - 5.0
    assert o.bsfc_g_per_kwh[2] > o.bsfc_g_per_kwh[0] + 5.0


def test_pman_rises_with_vgt_closing_and_load():
    vgts = np.linspace(VGT_PCT.lo, VGT_PCT.hi, 7)
    for fq in (20.0, 46.0, 80.0):
        o = _ss(fq, 2.0, vgts, 1500.0)
        assert np.all(np.diff(o.p_man_pa) > 0), o.p_man_pa
        assert np.all(np.diff(o.p_exh_pa) > 0)
    fqs = np.linspace(10, 80, 8)
    o = _ss(fqs, 2.0, 85.0, 1500.0)
    assert np.all(np.diff(o.p_man_pa) > 0)
    # roughly 1.3-2.3 bar across the load range at the mid VGT position
    assert 1.1e5 < o.p_man_pa[0] < 1.5e5
    assert 2.0e5 < o.p_man_pa[-1] < 2.6e5


def test_torque_and_efficiency_targets_1500():
    o = _ss(np.array([46.0, 60.0, 80.0]), 2.0, 85.0, 1500.0)
    assert 250.0 <= o.torque_nm[0] <= 300.0
    assert np.all((o.brake_efficiency >= 0.35) & (o.brake_efficiency <= 0.40)), o.brake_efficiency
    assert np.all((o.bsfc_g_per_kwh >= 210) & (o.bsfc_g_per_kwh <= 240)), o.bsfc_g_per_kwh
    # max torque near the rated 488 N m at 1500 rpm
    assert 420.0 < o.torque_nm[2] < 520.0


def test_fq_step_torque_fast_boost_lags():
    m = EngineModel()
    o0 = m.reset(25.0, 2.0, 85.0, 1500.0)
    ss = m.steady_state(46.0, 2.0, 85.0, 1500.0)
    o1 = m.step(46.0, 2.0, 85.0, 1500.0)
    # torque: most of the change within the first cycle
    assert (o1.torque_nm - o0.torque_nm) > 0.8 * (ss.torque_nm - o0.torque_nm)
    pm = [o1.p_man_pa]
    for _ in range(59):
        pm.append(m.step(46.0, 2.0, 85.0, 1500.0).p_man_pa)
    frac = (np.array(pm) - o0.p_man_pa) / (ss.p_man_pa - o0.p_man_pa)
    k63 = int(np.argmax(frac >= 0.632)) + 1
    assert 5 <= k63 <= 40, k63
    assert frac[-1] > 0.95
    assert frac[0] < 0.3


def test_rich_combustion_graceful():
    """FQ 80 with the VGT open at low speed: lambda may be low, outputs stay finite and bounded."""
    m = EngineModel()
    m.reset(10.0, 2.0, 70.0, 800.0)
    o = m.step(80.0, 11.0, 70.0, 800.0)  # fuel step before the boost arrives
    assert o.air_lambda < 1.6
    for k, v in o.to_dict().items():
        assert math.isfinite(v), k
    assert 0.0 < o.torque_nm < 600.0


def test_vgt_trade_at_mid_load():
    """Closing the VGT raises boost and back-pressure: pumping work costs fuel, more air lowers NOx."""
    vgts = np.linspace(VGT_PCT.lo, VGT_PCT.hi, 7)
    o = _ss(46.0, 2.0, vgts, 1500.0)
    assert np.all(np.diff(o.pmep_pa) > 0)
    assert np.all(np.diff(o.bsfc_g_per_kwh) > 0)
    assert np.all(np.diff(o.nox_cyl_ppm) < 0)
    assert np.all(np.diff(o.air_lambda) > 0)


def test_smooth_in_soi():
    """No crank-angle-grid artefacts: torque and NOx are smooth in SOI (fine sweep)."""
    sois = np.linspace(-2.0, 11.0, 66)
    o = _ss(46.0, sois, 85.0, 1500.0)
    for y in (o.torque_nm, o.nox_cyl_ppm, o.p_man_pa):
        fit = np.polyval(np.polyfit(sois, y, 6), sois)
        assert np.max(np.abs(y - fit)) < 0.01 * (y.max() - y.min()) + 1e-9
