"""Parameters of the engine simulation model (ESM).

Every number carries its source or the reason it was chosen; docs/esm.md repeats them in a table.
SI units throughout unless the name says otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, asdict, replace

# --- Wahlstrom & Eriksson (2011) scaling from their 13 L Scania engine to the 4.5 L QSB4.5 --------
#: displacement ratio used to scale volumes, flow areas and (via sqrt) radii
W_E_DISPLACEMENT_M3 = 12.7e-3
SCALE_DISP = 4.5e-3 / W_E_DISPLACEMENT_M3  # ~0.354
#: turbocharger length scale: flow ~ R^2 => R ~ sqrt(displacement ratio)
SCALE_LEN = math.sqrt(SCALE_DISP)  # ~0.595


@dataclass(frozen=True)
class EngineParams:
    # ---------------- geometry (Cummins QSB4.5 Tier 3 spec sheet) ----------------
    bore_m: float = 0.102
    stroke_m: float = 0.138
    n_cyl: int = 4
    compression_ratio: float = 17.3
    #: connecting rod: not published; rod/stroke = 1.55 (typical for this class of engine)
    rod_m: float = 1.55 * 0.138
    #: valve events (typical for a 2-valve/4-valve HD diesel): IVC 35 CAD aBDC, EVO 55 CAD bBDC
    ivc_cad: float = -145.0
    evo_cad: float = 125.0
    #: heat-transfer area factor on piston+head (bowl, squish surfaces)
    area_factor_head: float = 1.25

    # ---------------- ambient / intercooler ----------------
    p_amb_pa: float = 101_325.0
    t_amb_k: float = 298.0
    #: intercooler effectiveness and coolant temperature (air-to-air charge cooler)
    ic_effectiveness: float = 0.82
    t_cool_k: float = 305.0

    # ---------------- gas properties ----------------
    r_air: float = 287.0
    r_exh: float = 287.0       # W&E use the same R for exhaust
    cp_air: float = 1005.0
    gamma_air: float = 1.4
    cp_exh: float = 1150.0     # W&E: c_pe around 1100-1200 J/(kg K) for exhaust at 600-900 K
    gamma_exh: float = 1.33
    #: in-cylinder c_v(T) = cv_a + cv_b*T [J/(kg K)], linear fit to air / lean products 300-2200 K
    cv_a: float = 700.0
    cv_b: float = 0.13

    # ---------------- fuel ----------------
    lhv_j_per_kg: float = 42.8e6          # diesel LHV
    afr_stoich: float = 14.5
    #: combustion efficiency at lean conditions
    eta_comb: float = 0.985
    #: sharpness of the smooth min(1, lambda) that caps burned fuel by available oxygen
    rich_sharpness: float = 8.0

    # ---------------- injection / combustion ----------------
    #: Watson ignition delay tau[ms] = A p[bar]^-1.02 exp(E/T)
    watson_a: float = 3.45
    watson_e_k: float = 2100.0
    #: polytropic exponent used for the motored state estimate (ignition delay, Woschni p_mot)
    k_poly: float = 1.36
    #: pilot double-Wiebe: premixed fraction, durations [CAD], shape exponents
    pilot_beta: float = 0.75
    pilot_dur_p_cad: float = 7.0
    pilot_dur_d_cad: float = 20.0
    #: main injection: premixed fraction beta = beta_max * tau/(tau+tau_ref) (Watson-like saturation)
    main_beta_max: float = 0.45
    main_tau_ref_ms: float = 0.6
    main_dur_p_cad: float = 9.0
    #: diffusion duration [CAD] = d0 * (m_f/50 mg)^e_m * (n/1500)^e_n * (2/lambda)^e_l
    main_dur_d0_cad: float = 55.0
    main_dur_d_exp_m: float = 0.35
    main_dur_d_exp_n: float = 0.4
    main_dur_d_exp_l: float = 0.3
    wiebe_a: float = 6.908
    wiebe_m_premixed: float = 2.0
    wiebe_m_diffusion: float = 0.8
    #: main injection delay is shortened by the pilot's heat: T at SOI raised by the pilot release
    pilot_heat_to_delay: float = 1.0

    # ---------------- heat transfer (Woschni 1967) ----------------
    woschni_c1: float = 2.28
    woschni_c2: float = 3.24e-3
    t_wall_k: float = 450.0
    #: calibration multiplier on h (sets the indicated efficiency)
    ht_mult: float = 1.35

    # ---------------- residual gas / intake ----------------
    #: intake charge heating by ports and walls [K]
    t_intake_heating_k: float = 12.0
    #: volumetric efficiency eta_v = eta_v0 - eta_v_bp * (p_em/p_im - 1), clipped [0.5, 0.98]
    eta_v0: float = 0.93
    eta_v_bp: float = 0.05

    # ---------------- exhaust ----------------
    #: fraction of exhaust temperature rise above ambient kept to the turbine (port/manifold loss)
    exh_port_retention: float = 0.92

    # ---------------- friction (Chen-Flynn) FMEP = A + B pmax + C Sp + D Sp^2 ----------------
    cf_a_pa: float = 0.30e5
    cf_b: float = 0.004
    cf_c_pa_s_per_m: float = 0.08e5
    cf_d_pa_s2_per_m2: float = 0.0006e5

    # ---------------- air path (W&E 2011, scaled to 4.5 L) ----------------
    #: manifold volumes: W&E V_im = 0.022 m3, V_em = 0.020 m3 (12.7 L) scaled by displacement
    v_im_m3: float = 0.022 * SCALE_DISP
    v_em_m3: float = 0.020 * SCALE_DISP
    #: compressor radius: W&E R_c = 0.040 m scaled by sqrt(displacement) -> 0.0238 m (48 mm wheel)
    r_comp_m: float = 0.040 * SCALE_LEN
    #: turbine blade radius for BSR (W&E R_t = 0.040 m, scaled by sqrt(displacement))
    r_turb_m: float = 0.040 * SCALE_LEN
    #: turbo inertia. W&E J_t = 2.0e-4 kg m2 at R = 0.040 m; geometric similarity (J ~ R^5) gives
    #  1.5e-5 kg m2; we use 3x that (4.5e-5), calibrated so that boost reaches 63 % of an FQ step in
    #  ~10 cycles at 1500 rpm (turbo lag of a 4.5 L engine, ~0.8 s)
    j_turbo_kgm2: float = 4.5e-5
    #: compressor dimensionless map: Phi = phi_max * sqrt(1 - Psi/psi_max)  (W&E ellipse, centred)
    comp_psi_max: float = 1.75
    comp_phi_max: float = 0.21
    #: compressor efficiency quadratic: eta = eta_max - q_phi (Phi/phi_opt-1)^2 - q_pi (Pi-pi_opt)^2
    comp_eta_max: float = 0.76
    comp_phi_opt: float = 0.12
    comp_pi_opt: float = 2.0
    comp_q_phi: float = 0.35
    comp_q_pi: float = 0.06
    comp_eta_min: float = 0.35
    #: turbine effective area: A = a_turb_max * f_vgt(u) with f_vgt = 1 - k * (u/100)^2
    #  (our convention: u = 100 % vanes most closed = smallest area, still > 0)
    #  W&E A_vgtmax = 8.4558e-4 m2 with f_vgt,max = c_f1 + c_f2 = 1.17 (12.7 L); scaled by
    #  displacement their largest effective area is 3.5e-4 m2. Ours: A(70 %) = 3.58e-4 m2 (~1.02x),
    #  A(100 %) = 2.15e-4 m2, i.e. a_turb_max = 1.657 * A_vgtmax * SCALE_DISP, calibrated for P_man
    a_turb_max_m2: float = 1.4e-3 * SCALE_DISP
    vgt_close_k: float = 0.567
    #: turbine flow function f = (1 - Pi^Kt)/sqrt(1 - Pi^Kt + delta): W&E sqrt(1-Pi^Kt), regularised at Pi->1
    turb_kt: float = 1.5
    turb_delta: float = 0.01
    #: turbine (incl. mechanical) efficiency eta = eta_max - c_m (BSR - BSR_opt)^2, clipped
    turb_eta_max: float = 0.68
    turb_bsr_opt: float = 0.65
    turb_c_m: float = 1.2
    turb_eta_min: float = 0.15
    #: VGT actuator first-order lag [s]  (W&E: tau_vgt = 0.025 s plus a 0.04 s delay; lumped here)
    tau_vgt_s: float = 0.05
    #: minimum turbo speed [rad/s] (guards the division in d omega/dt)
    omega_min: float = 500.0

    # ---------------- integration ----------------
    max_substep_s: float = 1.0e-3
    #: crank-angle grid (IVC..EVO): coarse steps outside the combustion window
    dcad_coarse: float = 2.5
    dcad_fine: float = 1.0
    fine_start_cad: float = -30.0
    fine_end_cad: float = 70.0

    # ---------------- NOx (extended Zeldovich) ----------------
    #: burned-zone composition (mole fractions, near-stoichiometric, phi_b ~ 0.9, with dissociation)
    nox_x_o2: float = 0.02
    nox_x_n2: float = 0.74
    nox_x_h2o: float = 0.12
    #: burned zone mass per unit burned fuel: 1 + AFR_st/phi_b
    nox_phi_b: float = 0.9
    #: adiabatic temperature rise of the burned zone above the unburned gas [K]
    #  (dT = f LHV / ((1+f) cp_b), cp_b with dissociation -> ~1700-1900 K)
    nox_dt_ad_k: float = 1550.0
    #: unburned gas polytropic exponent for T_u = T_ivc (p/p_ivc)^((k-1)/k)
    nox_k_unburned: float = 1.36
    #: burned-gas isentropic exponent for the expansion of formed packets
    nox_k_burned: float = 1.28
    nox_molar_mass_kg: float = 0.0288
    #: calibration multiplier on engine-out NOx (absorbs zone mixing/cooling the model lacks)
    nox_mult: float = 1.0
    #: NOx sensor first-order time constant [s]
    tau_nox_sensor_s: float = 0.10
    #: temperature below which NO chemistry is frozen [K]
    nox_freeze_k: float = 1800.0

    # ---------------- measurement noise (only with noise=True) ----------------
    noise_torque_nm: float = 2.0
    noise_p_man_pa: float = 500.0
    noise_nox_rel: float = 0.02
    noise_nox_abs_ppm: float = 2.0

    # ---------------- steady-state solver ----------------
    ss_inertia_scale: float = 0.05
    ss_vim_scale: float = 0.25
    ss_tol: float = 1e-13
    ss_max_cycles: int = 600

    def replace(self, **kw) -> "EngineParams":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    # derived geometry
    @property
    def v_disp_cyl_m3(self) -> float:
        return math.pi / 4 * self.bore_m ** 2 * self.stroke_m

    @property
    def v_disp_m3(self) -> float:
        return self.v_disp_cyl_m3 * self.n_cyl

    @property
    def v_clear_m3(self) -> float:
        return self.v_disp_cyl_m3 / (self.compression_ratio - 1.0)
