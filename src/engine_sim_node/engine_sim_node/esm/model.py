"""Engine simulation model: mean-value air path (Wahlstrom & Eriksson 2011, no EGR) coupled once per
engine cycle to the crank-angle resolved closed cycle (closed_cycle.py).

State per engine (columns of the state array):
    0 p_im [Pa]  1 p_em [Pa]  2 omega_t [rad/s]  3 u_vgt actuator state [%]
    4 NOx sensor output [ppm]  5 T_em of the last cycle [K] (residual-gas temperature)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from engine_common.limits import (FQ_MG, SOI_CAD_ATDC, VGT_PCT, SPEED_RPM, PILOT_FQ_MG,
                                  PILOT_ADVANCE_CAD)

from .params import EngineParams
from .closed_cycle import make_geometry, run_closed_cycle, Geometry
from . import compiled

N_STATE = 6
STATE_NAMES = ("p_im_pa", "p_em_pa", "omega_t_rad_s", "u_vgt_pct", "nox_sensor_ppm", "t_em_k")


@dataclass
class EngineOutputs:
    torque_nm: object
    p_man_pa: object
    nox_ppm: object
    nox_cyl_ppm: object
    p_exh_pa: object
    t_man_k: object
    t_exh_k: object
    turbo_speed_rpm: object
    air_lambda: object
    p_max_pa: object
    ca50_cad_atdc: object
    bsfc_g_per_kwh: object
    brake_efficiency: object
    imep_pa: object
    fmep_pa: object
    pmep_pa: object
    bmep_pa: object
    power_kw: object
    air_mass_mg: object
    air_flow_kg_s: object
    vgt_state_pct: object
    fq_mg: object
    soi_cad_atdc: object
    vgt_pct: object
    speed_rpm: object

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def index(self, i) -> "EngineOutputs":
        """One engine (or a subset) of a batch result."""
        vals = {}
        for f in fields(self):
            v = getattr(self, f.name)[i]
            vals[f.name] = float(v) if np.ndim(v) == 0 else v
        return EngineOutputs(**vals)


OUTPUT_NAMES = tuple(f.name for f in fields(EngineOutputs))


def clamp_inputs(fq, soi, vgt, speed, n):
    fq = np.clip(np.broadcast_to(np.asarray(fq, dtype=float), (n,)), FQ_MG.lo, FQ_MG.hi)
    soi = np.clip(np.broadcast_to(np.asarray(soi, dtype=float), (n,)), SOI_CAD_ATDC.lo, SOI_CAD_ATDC.hi)
    vgt = np.clip(np.broadcast_to(np.asarray(vgt, dtype=float), (n,)), VGT_PCT.lo, VGT_PCT.hi)
    speed = np.clip(np.broadcast_to(np.asarray(speed, dtype=float), (n,)), SPEED_RPM.lo, SPEED_RPM.hi)
    # non-finite commands: fall back to the box centre (never propagate NaN into the states)
    for arr, rng in ((fq, FQ_MG), (soi, SOI_CAD_ATDC), (vgt, VGT_PCT), (speed, SPEED_RPM)):
        bad = ~np.isfinite(arr)
        if bad.any():
            arr[bad] = 0.5 * (rng.lo + rng.hi)
    return fq, soi, vgt, speed


def _clamp1(fq, soi, vgt, speed) -> tuple[float, float, float, float]:
    """clamp_inputs for one engine, on floats: clipped to the box, a NaN to its centre."""
    out = []
    for v, rng in ((fq, FQ_MG), (soi, SOI_CAD_ATDC), (vgt, VGT_PCT), (speed, SPEED_RPM)):
        v = float(v)
        out.append(0.5 * (rng.lo + rng.hi) if v != v else min(max(v, rng.lo), rng.hi))
    return out[0], out[1], out[2], out[3]


class _Physics:
    """Stateless physics functions bound to a parameter set (vectorised over engines)."""

    def __init__(self, p: EngineParams):
        self.p = p
        self.geo: Geometry = make_geometry(p)
        ga = p.gamma_air
        self.kc = (ga - 1.0) / ga
        ge = p.gamma_exh
        self.ke = (ge - 1.0) / ge
        self.rho_amb = p.p_amb_pa / (p.r_air * p.t_amb_k)
        self.comp_k = self.rho_amb * math.pi * p.r_comp_m ** 3

    # ---------------- compressor + intercooler ----------------
    def compressor(self, p_im, omega):
        p = self.p
        pi_c = p_im / p.p_amb_pa
        tau = pi_c ** self.kc - 1.0
        u = p.r_comp_m * omega
        psi = 2.0 * p.cp_air * p.t_amb_k * tau / (u * u)
        x = 1.0 - psi / p.comp_psi_max
        xs = 0.5 * (x + np.sqrt(x * x + 1e-4))       # smooth max(x, 0)
        phi = p.comp_phi_max * xs / np.sqrt(xs + 0.02) * math.sqrt(1.02)
        w_c = self.comp_k * omega * phi
        eta = (p.comp_eta_max - p.comp_q_phi * (phi / p.comp_phi_opt - 1.0) ** 2
               - p.comp_q_pi * (np.maximum(pi_c, 1.0) - p.comp_pi_opt) ** 2)
        eta = np.minimum(np.maximum(eta, p.comp_eta_min), p.comp_eta_max)
        p_c = w_c * p.cp_air * p.t_amb_k * tau / eta
        t_c = p.t_amb_k * (1.0 + tau / eta)
        t_im = t_c - p.ic_effectiveness * (t_c - p.t_cool_k)
        return w_c, p_c, t_im

    def eta_vol(self, p_im, p_em):
        p = self.p
        return np.minimum(np.maximum(p.eta_v0 - p.eta_v_bp * (p_em / p_im - 1.0), 0.5), 0.98)

    # ---------------- turbine ----------------
    def turbine(self, p_em, t_em, omega, u_vgt):
        p = self.p
        pi_t = np.minimum(p.p_amb_pa / p_em, 1.0)
        x = 1.0 - pi_t ** p.turb_kt
        f = x / np.sqrt(x + p.turb_delta) * math.sqrt(1.0 + p.turb_delta)
        area = p.a_turb_max_m2 * (1.0 - p.vgt_close_k * (u_vgt / 100.0) ** 2)
        w_t = area * p_em * f / np.sqrt(p.r_exh * t_em)
        tau = 1.0 - pi_t ** self.ke
        cpe_tem = p.cp_exh * t_em
        bsr = p.r_turb_m * omega / np.sqrt(2.0 * cpe_tem * tau + 1.0)
        eta = np.minimum(np.maximum(p.turb_eta_max - p.turb_c_m * (bsr - p.turb_bsr_opt) ** 2,
                                    p.turb_eta_min), p.turb_eta_max)
        p_t = eta * w_t * cpe_tem * tau
        return w_t, p_t

    # ---------------- one engine cycle ----------------
    def cycle(self, state, fq, soi, vgt, speed, j_turbo, v_im, trace=False):
        """Advance all engines one cycle. Returns (new_state, outputs dict, closed-cycle dict)."""
        p = self.p
        geo = self.geo
        n = state.shape[0]
        p_im, p_em, omega, u_s, nox_s, t_res = (state[:, i] for i in range(N_STATE))
        w_c0, _, t_im0 = self.compressor(p_im, omega)
        eta_v = self.eta_vol(p_im, p_em)
        # charge at IVC: fresh air + residual gas (clearance volume at p_em, T_res)
        m_air = eta_v * p_im * geo.v_disp / (p.r_air * t_im0)
        m_res = p_em * geo.v_clear / (p.r_exh * t_res)
        m_cyl = m_air + m_res
        t_ivc = (m_air * (t_im0 + p.t_intake_heating_k) + m_res * t_res) / m_cyl
        p_ivc = m_cyl * p.r_air * t_ivc / geo.v_ivc
        mf = fq * 1e-6
        mfp = np.full(n, PILOT_FQ_MG * 1e-6)
        cc = run_closed_cycle(p, geo, p_ivc=p_ivc, t_ivc=t_ivc, m_cyl=m_cyl, m_air=m_air,
                              mf_main_kg=mf, mf_pilot_kg=mfp, soi_cad=soi, speed_rpm=speed,
                              pilot_advance_cad=PILOT_ADVANCE_CAD, trace=trace)
        # exhaust: mass-averaged enthalpy of the gas leaving the cylinder (blowdown + displacement)
        t_evo = cc["t_evo"]
        cv_bar = p.cv_a + 0.5 * p.cv_b * t_evo
        ge = p.gamma_exh
        h_out = m_cyl * cv_bar * t_evo + p_em * (geo.v_evo - geo.v_clear) - p_em * geo.v_clear / (ge - 1.0)
        m_out = np.maximum(m_cyl - m_res, 0.2 * m_cyl)
        t_out = h_out / (m_out * p.cp_exh)
        t_em = p.t_amb_k + p.exh_port_retention * (t_out - p.t_amb_k)
        t_em = np.maximum(t_em, p.t_amb_k)

        # ---------------- work, friction, torque ----------------
        vd = geo.v_disp
        imep = cc["work_j"] / vd
        pmep = p_em - p_im
        sp = 2.0 * p.stroke_m * speed / 60.0
        fmep = p.cf_a_pa + p.cf_b * cc["p_max"] + p.cf_c_pa_s_per_m * sp + p.cf_d_pa_s2_per_m2 * sp * sp
        bmep = imep - pmep - fmep
        torque = bmep * p.v_disp_m3 / (4.0 * math.pi)
        power_w = torque * speed * (2.0 * math.pi / 60.0)
        fuel_rate = (mf + mfp) * p.n_cyl * speed / 120.0   # kg/s
        eff = power_w / (fuel_rate * p.lhv_j_per_kg)
        with np.errstate(divide="ignore", invalid="ignore"):
            bsfc = np.where(power_w > 0, fuel_rate * 3.6e9 / np.maximum(power_w, 1e-9), np.inf)

        # ---------------- air path over the cycle ----------------
        t_cyc = 120.0 / speed
        nsub = np.ceil(t_cyc / p.max_substep_s - 1e-9).astype(int)
        dt = t_cyc / nsub
        nmax = int(nsub.max())
        a_vgt = -np.expm1(-dt / p.tau_vgt_s)
        k_im = p.r_air / v_im
        k_em = p.r_exh * t_em / p.v_em_m3
        vd_tot_n = p.v_disp_m3 * speed / 120.0
        if n == 1:
            # scalar fast path (same formulas, Python floats): ~5x faster for one engine
            r = self._air_scalar(float(p_im[0]), float(p_em[0]), float(omega[0]), float(u_s[0]),
                                 float(vgt[0]), float(t_em[0]), float(fuel_rate[0]), float(dt[0]),
                                 int(nsub[0]), float(a_vgt[0]), float(k_im), float(k_em[0]),
                                 float(vd_tot_n[0]), float(j_turbo))
            p_im, p_em, omega, u_s = (np.array([x]) for x in r)
        else:
            p_im, p_em, omega, u_s = self._air_vector(p_im, p_em, omega, u_s, vgt, t_em, fuel_rate, dt,
                                                      nsub, a_vgt, k_im, k_em, vd_tot_n, j_turbo)
        w_c, _, t_im_end = self.compressor(p_im, omega)

        # ---------------- NOx sensor ----------------
        a_nox = -np.expm1(-t_cyc / p.tau_nox_sensor_s)
        nox_cyl = cc["nox_cyl_ppm"]
        nox_s = nox_s + a_nox * (nox_cyl - nox_s)

        new_state = np.stack([p_im, p_em, omega, u_s, nox_s, t_em], axis=1)
        outs = dict(torque_nm=torque, p_man_pa=p_im, nox_ppm=nox_s, nox_cyl_ppm=nox_cyl,
                    p_exh_pa=p_em, t_man_k=t_im_end, t_exh_k=t_em,
                    turbo_speed_rpm=omega * 60.0 / (2.0 * math.pi), air_lambda=cc["lam"],
                    p_max_pa=cc["p_max"], ca50_cad_atdc=cc["ca50"], bsfc_g_per_kwh=bsfc,
                    brake_efficiency=eff, imep_pa=imep, fmep_pa=fmep, pmep_pa=pmep, bmep_pa=bmep,
                    power_kw=power_w / 1e3, air_mass_mg=m_air * 1e6, air_flow_kg_s=w_c,
                    vgt_state_pct=u_s, fq_mg=fq, soi_cad_atdc=soi, vgt_pct=vgt, speed_rpm=speed)
        return new_state, outs, cc

    def _air_vector(self, p_im, p_em, omega, u_s, vgt, t_em, fuel_rate, dt, nsub, a_vgt, k_im, k_em,
                    vd_tot_n, j_turbo):
        p = self.p
        nmax = int(nsub.max())
        same = bool(np.all(nsub == nmax))
        for k in range(nmax):
            w_c, p_c, t_im = self.compressor(p_im, omega)
            w_ei = self.eta_vol(p_im, p_em) * p_im * vd_tot_n / (p.r_air * t_im)
            w_t, p_t = self.turbine(p_em, t_em, omega, u_s)
            dp_im = k_im * t_im * (w_c - w_ei)
            dp_em = k_em * (w_ei + fuel_rate - w_t)
            dom = (p_t - p_c) / (j_turbo * omega)
            if same:
                p_im = p_im + dt * dp_im
                p_em = p_em + dt * dp_em
                omega = np.maximum(omega + dt * dom, p.omega_min)
                u_s = u_s + a_vgt * (vgt - u_s)
            else:
                act = k < nsub
                p_im = np.where(act, p_im + dt * dp_im, p_im)
                p_em = np.where(act, p_em + dt * dp_em, p_em)
                omega = np.where(act, np.maximum(omega + dt * dom, p.omega_min), omega)
                u_s = np.where(act, u_s + a_vgt * (vgt - u_s), u_s)
            p_im = np.maximum(p_im, 0.3 * p.p_amb_pa)
            p_em = np.maximum(p_em, 0.5 * p.p_amb_pa)
        return p_im, p_em, omega, u_s

    def _air_scalar(self, p_im, p_em, omega, u_s, vgt, t_em, fuel_rate, dt, nsub, a_vgt, k_im, k_em,
                    vd_tot_n, j_turbo):
        """The air-path sub-steps of _air_vector for one engine, written on floats.

        Mirrors compressor(), eta_vol() and turbine() operation by operation (tested equal to the
        vectorised path to 1e-12 relative in tests/unit/test_esm_api.py)."""
        p = self.p
        sqrt = math.sqrt
        p_amb, t_amb, cp_a, kc = p.p_amb_pa, p.t_amb_k, p.cp_air, self.kc
        r_c, psi_max, phi_max, comp_k = p.r_comp_m, p.comp_psi_max, p.comp_phi_max, self.comp_k
        eta_cmax, eta_cmin, q_phi, phi_opt = p.comp_eta_max, p.comp_eta_min, p.comp_q_phi, p.comp_phi_opt
        q_pi, pi_opt, eps, t_cool = p.comp_q_pi, p.comp_pi_opt, p.ic_effectiveness, p.t_cool_k
        eta_v0, eta_vbp, r_a = p.eta_v0, p.eta_v_bp, p.r_air
        kt, dlt, ke = p.turb_kt, p.turb_delta, self.ke
        sq_dlt = sqrt(1.0 + dlt)
        sq_102 = sqrt(1.02)
        sq_rt = sqrt(p.r_exh * t_em)
        cpe_tem = p.cp_exh * t_em
        r_t, bsr_opt, c_m = p.r_turb_m, p.turb_bsr_opt, p.turb_c_m
        eta_tmax, eta_tmin = p.turb_eta_max, p.turb_eta_min
        om_min, pim_min, pem_min = p.omega_min, 0.3 * p_amb, 0.5 * p_amb
        a_max = p.a_turb_max_m2
        vk = p.vgt_close_k
        for _ in range(nsub):
            # compressor + intercooler
            pi_c = p_im / p_amb
            tau = pi_c ** kc - 1.0
            u = r_c * omega
            psi = 2.0 * cp_a * t_amb * tau / (u * u)
            x = 1.0 - psi / psi_max
            xs = 0.5 * (x + sqrt(x * x + 1e-4))
            phi = phi_max * xs / sqrt(xs + 0.02) * sq_102
            w_c = comp_k * omega * phi
            eta = (eta_cmax - q_phi * (phi / phi_opt - 1.0) ** 2
                   - q_pi * (max(pi_c, 1.0) - pi_opt) ** 2)
            eta = min(max(eta, eta_cmin), eta_cmax)
            p_c = w_c * cp_a * t_amb * tau / eta
            t_c = t_amb * (1.0 + tau / eta)
            t_im = t_c - eps * (t_c - t_cool)
            # engine
            ev = min(max(eta_v0 - eta_vbp * (p_em / p_im - 1.0), 0.5), 0.98)
            w_ei = ev * p_im * vd_tot_n / (r_a * t_im)
            # turbine
            pi_t = min(p_amb / p_em, 1.0)
            xt = 1.0 - pi_t ** kt
            f = xt / sqrt(xt + dlt) * sq_dlt
            area = a_max * (1.0 - vk * (u_s / 100.0) ** 2)
            w_t = area * p_em * f / sq_rt
            taut = 1.0 - pi_t ** ke
            bsr = r_t * omega / sqrt(2.0 * cpe_tem * taut + 1.0)
            etat = min(max(eta_tmax - c_m * (bsr - bsr_opt) ** 2, eta_tmin), eta_tmax)
            p_t = etat * w_t * cpe_tem * taut
            dp_im = k_im * t_im * (w_c - w_ei)
            dp_em = k_em * (w_ei + fuel_rate - w_t)
            dom = (p_t - p_c) / (j_turbo * omega)
            p_im = p_im + dt * dp_im
            p_em = p_em + dt * dp_em
            omega = max(omega + dt * dom, om_min)
            u_s = u_s + a_vgt * (vgt - u_s)
            p_im = max(p_im, pim_min)
            p_em = max(p_em, pem_min)
        return p_im, p_em, omega, u_s

    @staticmethod
    def initial_guess(n):
        s = np.empty((n, N_STATE))
        s[:, 0] = 1.6e5
        s[:, 1] = 1.9e5
        s[:, 2] = 12000.0
        s[:, 3] = 85.0
        s[:, 4] = 300.0
        s[:, 5] = 800.0
        return s

    def steady(self, fq, soi, vgt, speed):
        """Converge the cycle map from a fixed initial guess (pure function of the inputs).

        The equilibrium of the air-path ODEs does not depend on the turbo inertia or the intake
        manifold volume, so both are scaled down here to converge in fewer cycles; each engine is
        frozen once its own relative state change is below ss_tol (so batch == single exactly).
        """
        p = self.p
        n = fq.shape[0]
        s = self.initial_guess(n)
        s[:, 3] = vgt
        j = p.j_turbo_kgm2 * p.ss_inertia_scale
        v = p.v_im_m3 * p.ss_vim_scale
        done = np.zeros(n, dtype=bool)
        idx = np.arange(n)
        for _ in range(p.ss_max_cycles):
            live = idx[~done]
            if live.size == 0:
                break
            sl = s[live]
            ns, outs, _ = self.cycle(sl, fq[live], soi[live], vgt[live], speed[live], j, v)
            ns[:, 4] = outs["nox_cyl_ppm"]
            rel = np.max(np.abs(ns[:, [0, 1, 2, 5]] - sl[:, [0, 1, 2, 5]]) / np.abs(sl[:, [0, 1, 2, 5]]),
                         axis=1)
            ok = ~np.isfinite(rel) | (rel < p.ss_tol)
            s[live] = ns
            done[live[ok]] = True
        # one cycle with the true parameters at the converged state: outputs and the settled state
        ns, outs, _ = self.cycle(s, fq, soi, vgt, speed, p.j_turbo_kgm2, p.v_im_m3)
        ns[:, 4] = outs["nox_cyl_ppm"]
        outs["nox_ppm"] = outs["nox_cyl_ppm"].copy()
        return ns, outs, done


BACKENDS = ("auto", "compiled", "numpy")


def physics(params: EngineParams, backend: str = "auto"):
    """(physics, note): the compiled cycle (esm/compiled.py: the same bits on every CPU) for
    'compiled', the numpy form (the definition; its last bits depend on the CPU's SIMD kernels)
    for 'numpy', and for 'auto' the compiled one where it builds here, else numpy, with the
    reason in the note."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend != "numpy":
        why = compiled.available()
        if why is None:
            return compiled.CompiledPhysics(params, OUTPUT_NAMES), ""
        if backend == "compiled":
            raise RuntimeError(f"the compiled engine model is not available: {why}")
        return _Physics(params), f"compiled ESM not available ({why}): numpy form (CPU-dependent)"
    return _Physics(params), ""


class BatchEngineModel:
    """n independent engines, advanced together (compiled, or numpy-vectorised)."""

    def __init__(self, n: int, params: EngineParams | None = None, noise: bool = False,
                 seed: int | None = None, backend: str = "auto"):
        self.n = int(n)
        self.params = params or EngineParams()
        self.noise = bool(noise)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._phys, self.backend_note = physics(self.params, backend)
        self.backend = "numpy" if isinstance(self._phys, _Physics) else "compiled"
        self._numpy = self._phys if self.backend == "numpy" else None
        self.state = _Physics.initial_guess(self.n)
        self.cycle_count = np.zeros(self.n, dtype=np.int64)
        self._reset_done = False

    # -------- helpers --------
    def _inputs(self, fq, soi, vgt, speed):
        return clamp_inputs(fq, soi, vgt, speed, self.n)

    def _pack(self, outs: dict, noisy: bool) -> EngineOutputs:
        d = {k: np.array(v, dtype=float, copy=True) for k, v in outs.items()}
        if noisy and self.noise:
            p = self.params
            e = self.rng.standard_normal((3, self.n))
            d["torque_nm"] = d["torque_nm"] + p.noise_torque_nm * e[0]
            d["p_man_pa"] = d["p_man_pa"] + p.noise_p_man_pa * e[1]
            d["nox_ppm"] = np.maximum(
                d["nox_ppm"] + (p.noise_nox_rel * np.abs(d["nox_ppm"]) + p.noise_nox_abs_ppm) * e[2], 0.0)
        return EngineOutputs(**d)

    # -------- API --------
    def reset(self, fq_mg=40.0, soi_cad_atdc=2.0, vgt_pct=85.0, speed_rpm=1500.0) -> EngineOutputs:
        fq, soi, vgt, speed = self._inputs(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
        s, outs, _ = self._phys.steady(fq, soi, vgt, speed)
        self.state = s
        self.cycle_count[:] = 0
        return self._pack(outs, noisy=True)

    def step(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm) -> EngineOutputs:
        fq, soi, vgt, speed = self._inputs(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
        p = self.params
        s, outs, _ = self._phys.cycle(self.state, fq, soi, vgt, speed, p.j_turbo_kgm2, p.v_im_m3)
        self.state = s
        self.cycle_count += 1
        return self._pack(outs, noisy=True)

    def steady_state(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm) -> EngineOutputs:
        fq, soi, vgt, speed = self._inputs(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
        _, outs, _ = self._phys.steady(fq, soi, vgt, speed)
        return self._pack(outs, noisy=False)

    def steady_state_with_state(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm):
        """(outputs, settled state array (n, 6), converged flags) without touching this model."""
        fq, soi, vgt, speed = self._inputs(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
        s, outs, done = self._phys.steady(fq, soi, vgt, speed)
        return self._pack(outs, noisy=False), s, done

    def get_state(self) -> np.ndarray:
        return self.state.copy()

    def set_state(self, state) -> None:
        s = np.array(state, dtype=float, copy=True).reshape(self.n, N_STATE)
        self.state = s

    def closed_cycle_trace(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm) -> dict:
        """Run one cycle on a copy of the state and return the crank-angle traces (diagnostics)."""
        fq, soi, vgt, speed = self._inputs(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
        p = self.params
        if self._numpy is None:          # only the numpy form records the crank-angle traces
            self._numpy = _Physics(self.params)
        _, outs, cc = self._numpy.cycle(self.state.copy(), fq, soi, vgt, speed, p.j_turbo_kgm2,
                                        p.v_im_m3, trace=True)
        cc = dict(cc)
        cc["outputs"] = outs
        return cc


class EngineModel:
    """One engine. Shares the batch code with n = 1, so it equals BatchEngineModel exactly."""

    def __init__(self, params: EngineParams | None = None, noise: bool = False,
                 seed: int | None = None, backend: str = "auto"):
        self._b = BatchEngineModel(1, params=params, noise=noise, seed=seed, backend=backend)

    @property
    def backend(self) -> str:
        return self._b.backend

    @property
    def backend_note(self) -> str:
        return self._b.backend_note

    @property
    def params(self) -> EngineParams:
        return self._b.params

    @property
    def noise(self) -> bool:
        return self._b.noise

    @staticmethod
    def _scalar(o: EngineOutputs) -> EngineOutputs:
        return o.index(0)

    def reset(self, fq_mg=40.0, soi_cad_atdc=2.0, vgt_pct=85.0, speed_rpm=1500.0) -> EngineOutputs:
        return self._scalar(self._b.reset(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm))

    def step(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm) -> EngineOutputs:
        b = self._b
        if b.backend == "compiled" and not b.noise:
            # one engine without noise: the batch path's arithmetic, without its arrays (the
            # plant node steps one engine per cycle; this is most of its cost otherwise)
            p = b.params
            vals = b._phys.step1(b.state, *_clamp1(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm),
                                 p.j_turbo_kgm2, p.v_im_m3)
            b.cycle_count += 1
            return EngineOutputs(*vals)
        return self._scalar(b.step(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm))

    def steady_state(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm) -> EngineOutputs:
        return self._scalar(self._b.steady_state(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm))

    def steady_state_with_state(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm):
        """(settled outputs, settled state (6,), converged flag) without touching this model."""
        o, s, done = self._b.steady_state_with_state(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
        return self._scalar(o), s[0].copy(), bool(done[0])

    def get_state(self) -> np.ndarray:
        return self._b.get_state()[0]

    def set_state(self, state) -> None:
        self._b.set_state(np.asarray(state, dtype=float).reshape(1, N_STATE))

    def closed_cycle_trace(self, fq_mg, soi_cad_atdc, vgt_pct, speed_rpm) -> dict:
        return self._b.closed_cycle_trace(fq_mg, soi_cad_atdc, vgt_pct, speed_rpm)
