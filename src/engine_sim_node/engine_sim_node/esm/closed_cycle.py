"""Crank-angle resolved closed-cycle model (IVC -> EVO), vectorised over engines.

Single zone, first law with c_v(T) = a + b T, double Wiebe heat release per injection (pilot, main),
Watson ignition delay, Woschni heat transfer, extended-Zeldovich NO in a burned-gas zone at the
adiabatic flame temperature of the (isentropically compressed) unburned gas.

All arrays have shape (n,) per engine or (n, G) over the crank-angle grid.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import EngineParams

R_UNIV = 8.314462618


@dataclass
class Geometry:
    theta: np.ndarray      # (G,) CAD aTDC
    vol: np.ndarray        # (G,) m3 per cylinder
    area: np.ndarray       # (G,) heat-transfer area m2
    dtheta: np.ndarray     # (G-1,)
    dvol: np.ndarray       # (G-1,)
    v_ivc: float
    v_evo: float
    v_clear: float
    v_disp: float          # per cylinder


def volume(p: EngineParams, theta_cad):
    """Slider-crank cylinder volume [m3] at crank angle(s) theta [CAD aTDC]."""
    th = np.radians(theta_cad)
    a = p.stroke_m / 2.0
    l = p.rod_m
    s = a * np.cos(th) + np.sqrt(l * l - (a * np.sin(th)) ** 2)
    return p.v_clear_m3 + math.pi / 4 * p.bore_m ** 2 * (l + a - s)


def make_geometry(p: EngineParams) -> Geometry:
    pieces = []
    if p.fine_start_cad > p.ivc_cad:
        nc = max(1, int(math.ceil((p.fine_start_cad - p.ivc_cad) / p.dcad_coarse)))
        pieces.append(np.linspace(p.ivc_cad, p.fine_start_cad, nc + 1)[:-1])
    nf = max(1, int(math.ceil((p.fine_end_cad - p.fine_start_cad) / p.dcad_fine)))
    pieces.append(np.linspace(p.fine_start_cad, p.fine_end_cad, nf + 1)[:-1])
    nc2 = max(1, int(math.ceil((p.evo_cad - p.fine_end_cad) / p.dcad_coarse)))
    pieces.append(np.linspace(p.fine_end_cad, p.evo_cad, nc2 + 1))
    theta = np.concatenate(pieces)
    vol = volume(p, theta)
    a_pist = math.pi / 4 * p.bore_m ** 2
    area = 2.0 * a_pist * p.area_factor_head + 4.0 * vol / p.bore_m
    return Geometry(theta=theta, vol=vol, area=area, dtheta=np.diff(theta), dvol=np.diff(vol),
                    v_ivc=float(vol[0]), v_evo=float(vol[-1]), v_clear=p.v_clear_m3,
                    v_disp=p.v_disp_cyl_m3)


def wiebe(theta, soc, dur, m, a):
    """Cumulative Wiebe burn fraction; theta (G,), soc/dur (n,) -> (n, G)."""
    z = np.maximum(theta[None, :] - soc[:, None], 0.0) / dur[:, None]
    return -np.expm1(-a * z ** (m + 1.0))


def watson_delay_ms(p: EngineParams, p_pa, t_k):
    return p.watson_a * (p_pa / 1e5) ** (-1.02) * np.exp(p.watson_e_k / t_k)


def u_int(p: EngineParams, t):
    """Specific internal energy relative to 0 K for c_v = a + b T [J/kg]."""
    return p.cv_a * t + 0.5 * p.cv_b * t * t


def smooth_min1(lam, sharp):
    """Smooth min(1, lambda): (1 + lambda^-p)^(-1/p)."""
    lam = np.maximum(lam, 1e-6)
    return (1.0 + lam ** (-sharp)) ** (-1.0 / sharp)


def run_closed_cycle(p: EngineParams, geo: Geometry, *, p_ivc, t_ivc, m_cyl, m_air, mf_main_kg,
                     mf_pilot_kg, soi_cad, speed_rpm, pilot_advance_cad, trace: bool = False) -> dict:
    """Integrate one closed cycle for n engines. Returns a dict of (n,) arrays (plus traces)."""
    n = p_ivc.shape[0]
    theta = geo.theta
    G = theta.shape[0]
    mf_tot = mf_main_kg + mf_pilot_kg
    lam = m_air / np.maximum(mf_tot * p.afr_stoich, 1e-12)
    eta_b = p.eta_comb * smooth_min1(lam, p.rich_sharpness)
    q_tot = eta_b * mf_tot * p.lhv_j_per_kg
    cad_per_ms = 6.0 * speed_rpm / 1000.0

    # motored (polytropic) state at the injection angles -> ignition delay
    k = p.k_poly
    th_pil = soi_cad - pilot_advance_cad
    v_pil = volume(p, th_pil)
    p_pil = p_ivc * (geo.v_ivc / v_pil) ** k
    t_pil = t_ivc * (geo.v_ivc / v_pil) ** (k - 1.0)
    soc_p = th_pil + watson_delay_ms(p, p_pil, t_pil) * cad_per_ms

    a = p.wiebe_a
    mp_, md_ = p.wiebe_m_premixed, p.wiebe_m_diffusion
    # pilot released fraction by main SOI (analytic Wiebe)
    zp = np.maximum(soi_cad - soc_p, 0.0)
    xp_soi = (p.pilot_beta * -np.expm1(-a * (zp / p.pilot_dur_p_cad) ** (mp_ + 1))
              + (1 - p.pilot_beta) * -np.expm1(-a * (zp / p.pilot_dur_d_cad) ** (md_ + 1)))
    v_soi = volume(p, soi_cad)
    p_soi = p_ivc * (geo.v_ivc / v_soi) ** k
    t_soi = t_ivc * (geo.v_ivc / v_soi) ** (k - 1.0)
    cv_soi = p.cv_a + p.cv_b * t_soi
    dt_pil = p.pilot_heat_to_delay * eta_b * mf_pilot_kg * p.lhv_j_per_kg * xp_soi / (m_cyl * cv_soi)
    t_eff = t_soi + dt_pil
    p_eff = p_soi * t_eff / t_soi
    tau_m = watson_delay_ms(p, p_eff, t_eff)
    soc_m = soi_cad + tau_m * cad_per_ms
    beta_m = p.main_beta_max * tau_m / (tau_m + p.main_tau_ref_ms)
    lam_c = np.maximum(lam, 0.3)
    dur_md = (p.main_dur_d0_cad * (np.maximum(mf_main_kg, 1e-9) / 50e-6) ** p.main_dur_d_exp_m
              * (speed_rpm / 1500.0) ** p.main_dur_d_exp_n * (2.0 / lam_c) ** p.main_dur_d_exp_l)
    dur_md = np.maximum(dur_md, 1.0)

    ones = np.ones(n)
    xb = (mf_pilot_kg[:, None] * (p.pilot_beta * wiebe(theta, soc_p, p.pilot_dur_p_cad * ones, mp_, a)
                                  + (1 - p.pilot_beta) * wiebe(theta, soc_p, p.pilot_dur_d_cad * ones, md_, a))
          + mf_main_kg[:, None] * (beta_m[:, None] * wiebe(theta, soc_m, p.main_dur_p_cad * ones, mp_, a)
                                   + (1 - beta_m[:, None]) * wiebe(theta, soc_m, dur_md, md_, a)))
    xb /= np.maximum(mf_tot, 1e-12)[:, None]
    dq = q_tot[:, None] * np.diff(xb, axis=1)  # (n, G-1)

    # Woschni constants
    sp = 2.0 * p.stroke_m * speed_rpm / 60.0
    w1 = p.woschni_c1 * sp
    w2f = p.woschni_c2 * geo.v_disp * t_ivc / (p_ivc * geo.v_ivc)
    p_mot = p_ivc[:, None] * (geo.v_ivc / geo.vol[None, :]) ** k
    comb_on = (theta[None, :] >= soc_p[:, None]).astype(float) * w2f[:, None]
    dt_s = geo.dtheta / (6.0 * speed_rpm[:, None])  # (n, G-1)
    hk = 3.26 * p.bore_m ** -0.2 * 1e-3 ** 0.8 * p.ht_mult
    hadt = hk * geo.area[None, :-1] * dt_s          # (n, G-1)

    ca, cb, R = p.cv_a, p.cv_b, p.r_air
    vol = geo.vol
    dvol = geo.dvol
    half_r_dv_over_v = 0.5 * R * dvol / vol[1:]     # (G-1,)
    inv_m = 1.0 / m_cyl
    pres = np.empty((n, G))
    temp = np.empty((n, G))
    qht = np.empty((n, G - 1))
    pres[:, 0] = p_ivc
    temp[:, 0] = t_ivc
    pk = p_ivc.copy()
    tk = t_ivc.copy()
    mr = m_cyl * R
    tw = p.t_wall_k
    for j in range(G - 1):
        w = w1 + comb_on[:, j] * np.maximum(pk - p_mot[:, j], 0.0)
        h = np.exp(0.8 * np.log(pk * w) - 0.55 * np.log(tk))
        dqh = h * hadt[:, j] * (tk - tw)
        c = tk * (ca + 0.5 * cb * tk) + (dq[:, j] - dqh - 0.5 * pk * dvol[j]) * inv_m
        bb = ca + half_r_dv_over_v[j]
        tk = 2.0 * c / (bb + np.sqrt(bb * bb + 2.0 * cb * c))
        pk = mr * tk / vol[j + 1]
        pres[:, j + 1] = pk
        temp[:, j + 1] = tk
        qht[:, j] = dqh

    work = np.sum(0.5 * (pres[:, 1:] + pres[:, :-1]) * dvol[None, :], axis=1)
    jmax = np.argmax(pres, axis=1)
    rows = np.arange(n)
    p_max = pres[rows, jmax]
    theta_pmax = theta[jmax]

    # CA50 of the cumulative heat release
    xend = xb[:, -1]
    target = 0.5 * xend
    idx = np.argmax(xb >= target[:, None], axis=1)
    idx = np.clip(idx, 1, G - 1)
    x0 = xb[rows, idx - 1]
    x1 = xb[rows, idx]
    frac = (target - x0) / np.maximum(x1 - x0, 1e-300)
    ca50 = theta[idx - 1] + np.clip(frac, 0.0, 1.0) * (theta[idx] - theta[idx - 1])

    # ---------------- NOx: extended Zeldovich in the burned zone ----------------
    nox_mol = _zeldovich(p, geo, pres, xb, eta_b * mf_tot, m_cyl + mf_tot, p_ivc, t_ivc, dt_s)
    n_exh = (m_cyl + mf_tot) / p.nox_molar_mass_kg
    nox_ppm = p.nox_mult * 1e6 * nox_mol / n_exh

    out = dict(m_cyl=m_cyl, work_j=work, p_max=p_max, theta_pmax=theta_pmax, ca50=ca50, p_evo=pres[:, -1],
               t_evo=temp[:, -1], q_released=q_tot * xend, q_ht=np.sum(qht, axis=1), lam=lam,
               eta_burn=eta_b, nox_cyl_ppm=nox_ppm, soc_main=soc_m, soc_pilot=soc_p,
               tau_main_ms=tau_m, beta_main=beta_m, dur_main_diff=dur_md)
    if trace:
        out.update(p_trace=pres, t_trace=temp, xb_trace=xb, qht_trace=qht, dq_trace=dq,
                   theta=theta, vol=vol)
    return out


def _zeldovich(p: EngineParams, geo: Geometry, pres, xb, mfb, m_max, p_ivc, t_ivc, dt_s):
    """Moles of NO per cylinder at EVO (frozen)."""
    ku = p.nox_k_unburned
    kb = (p.nox_k_burned - 1.0) / p.nox_k_burned
    t_u = t_ivc[:, None] * (pres / p_ivc[:, None]) ** ((ku - 1.0) / ku)
    # burned zone: each packet is formed at T_ad = T_u + dT_ad and then follows the pressure
    # isentropically (gamma_b); the zone temperature is the mass-weighted mean of its packets:
    # T_b,k = s_k * sum_i (dm_i T_ad,i / s_i) / m_b,k with s = (p/p_ivc)^((g_b-1)/g_b)
    s_is = (pres / p_ivc[:, None]) ** kb
    dxb = np.diff(xb, axis=1, prepend=0.0)
    dxb = np.maximum(dxb, 0.0)
    t_ad = t_u + p.nox_dt_ad_k
    num = np.cumsum(dxb * t_ad / s_is, axis=1)
    den = np.cumsum(dxb, axis=1)
    t_b = np.where(den > 0, s_is * num / np.maximum(den, 1e-300), t_u)
    active = (xb > 1e-6) & (t_b > p.nox_freeze_k)
    cols = np.nonzero(active.any(axis=0))[0]
    n = pres.shape[0]
    if cols.size == 0:
        return np.zeros(n)
    j0, j1 = int(cols[0]), int(min(cols[-1] + 1, pres.shape[1] - 1))
    sl = slice(j0, j1)
    T = t_b[:, sl]
    conc = pres[:, sl] / (R_UNIV * T) * 1e-6                      # mol/cm3
    o2 = p.nox_x_o2 * conc
    n2 = p.nox_x_n2 * conc
    h2o = p.nox_x_h2o * conc
    o_e = 3.97e2 * T ** -0.5 * np.sqrt(o2) * np.exp(-31090.0 / T)
    no_e = np.sqrt(20.3 * np.exp(-21650.0 / T) * o2 * n2)
    oh_e = 2.129e2 * T ** -0.57 * np.exp(-4595.0 / T) * np.sqrt(o_e * h2o)
    k1f = 7.6e13 * np.exp(-38000.0 / T)
    k1r = 1.6e13
    k2r = 1.5e9 * T * np.exp(-19500.0 / T)
    k3f = 4.1e13
    r1 = k1f * o_e * n2
    r2 = k2r * no_e * o_e
    n_e = k1f * o_e * n2 / (k1r * no_e)
    r3 = k3f * n_e * oh_e
    kk = r1 / (r2 + r3)
    mb = np.minimum(xb[:, sl] * (mfb[:, None] * (1.0 + p.afr_stoich / p.nox_phi_b)), m_max[:, None])
    vb = (mb / p.nox_molar_mass_kg) / conc                        # cm3
    act = active[:, sl]
    two_r1 = 2.0 * r1 * act
    dts = dt_s[:, sl]
    nno = np.zeros(n)
    for j in range(j1 - j0):
        vbj = vb[:, j]
        ne = no_e[:, j]
        c = np.where(vbj > 0, nno / np.maximum(vbj, 1e-300), 0.0)
        al = c / ne
        rate = two_r1[:, j] * (1.0 - al * al) / (1.0 + al * kk[:, j])
        cn = c + rate * dts[:, j]
        cn = np.where(rate > 0, np.minimum(cn, ne), np.maximum(cn, np.minimum(ne, c)))
        nno = np.where(act[:, j], cn * vbj, nno)
    return nno
