/* The engine simulation model's cycle in C (engine_sim_node.esm.compiled): the mean-value air
 * path (Wahlstrom & Eriksson 2011, no EGR) coupled once per cycle to the crank-angle resolved
 * closed cycle, a batch two engines at a time ("one cycle", below). The numpy form
 * (esm/model.py, esm/closed_cycle.py) is the definition and stays as the oracle: this file
 * follows it formula by formula, in its order of operations, and the two agree to ~1e-13
 * relative (tests/unit/test_esm_compiled.py). Where they differ in the last bits is the math
 * (pmath.h here, numpy's kernels there) and two sums (numpy sums pairwise, this file in order).
 *
 * Built with engine_common.cbuild.portable_flags() and pmath.h: a cycle is the same bits on every
 * CPU (docs/design.md, "Numerics").
 *
 * State per engine: p_im [Pa], p_em [Pa], omega_t [rad/s], u_vgt [%], NOx sensor [ppm], T_em
 * of the last cycle [K]. Outputs: the 25 fields of esm.model.EngineOutputs, in their order.
 */
#include <limits.h>
#include <math.h>       /* M_PI, INFINITY, NAN, isfinite: no libm call */
#include <stdlib.h>
#include <string.h>

#include "pmath.h"

/* EngineParams' fields, in the dataclass's order (the wrapper checks the names) */
#define ESM_PARAMS(X) \
  X(bore_m) X(stroke_m) X(n_cyl) X(compression_ratio) X(rod_m) X(ivc_cad) X(evo_cad) \
  X(area_factor_head) X(p_amb_pa) X(t_amb_k) X(ic_effectiveness) X(t_cool_k) X(r_air) X(r_exh) \
  X(cp_air) X(gamma_air) X(cp_exh) X(gamma_exh) X(cv_a) X(cv_b) X(lhv_j_per_kg) X(afr_stoich) \
  X(eta_comb) X(rich_sharpness) X(watson_a) X(watson_e_k) X(k_poly) X(pilot_beta) \
  X(pilot_dur_p_cad) X(pilot_dur_d_cad) X(main_beta_max) X(main_tau_ref_ms) X(main_dur_p_cad) \
  X(main_dur_d0_cad) X(main_dur_d_exp_m) X(main_dur_d_exp_n) X(main_dur_d_exp_l) X(wiebe_a) \
  X(wiebe_m_premixed) X(wiebe_m_diffusion) X(pilot_heat_to_delay) X(woschni_c1) X(woschni_c2) \
  X(t_wall_k) X(ht_mult) X(t_intake_heating_k) X(eta_v0) X(eta_v_bp) X(exh_port_retention) \
  X(cf_a_pa) X(cf_b) X(cf_c_pa_s_per_m) X(cf_d_pa_s2_per_m2) X(v_im_m3) X(v_em_m3) X(r_comp_m) \
  X(r_turb_m) X(j_turbo_kgm2) X(comp_psi_max) X(comp_phi_max) X(comp_eta_max) X(comp_phi_opt) \
  X(comp_pi_opt) X(comp_q_phi) X(comp_q_pi) X(comp_eta_min) X(a_turb_max_m2) X(vgt_close_k) \
  X(turb_kt) X(turb_delta) X(turb_eta_max) X(turb_bsr_opt) X(turb_c_m) X(turb_eta_min) \
  X(tau_vgt_s) X(omega_min) X(max_substep_s) X(dcad_coarse) X(dcad_fine) X(fine_start_cad) \
  X(fine_end_cad) X(nox_x_o2) X(nox_x_n2) X(nox_x_h2o) X(nox_phi_b) X(nox_dt_ad_k) \
  X(nox_k_unburned) X(nox_k_burned) X(nox_molar_mass_kg) X(nox_mult) X(tau_nox_sensor_s) \
  X(nox_freeze_k) X(noise_torque_nm) X(noise_p_man_pa) X(noise_nox_rel) X(noise_nox_abs_ppm) \
  X(ss_inertia_scale) X(ss_vim_scale) X(ss_tol) X(ss_max_cycles)

typedef struct {
#define X(n) double n;
  ESM_PARAMS(X)
#undef X
} Params;

#define X(n) #n " "
static const char PARAM_NAMES[] = ESM_PARAMS(X);
#undef X

/* LANES: the engines esm_cycle runs at once, their steps interleaved ("one cycle", below; 4
 * ran slower than 2 here, bench/bench_esm_ab.py) */
enum { N_STATE = 6, N_OUT = 25, LANES = 2 };
#define R_UNIV 8.314462618

/* one engine's crank-angle work arrays (G each) */
typedef struct { double *xb, *pres, *temp, *dq, *dts, *t_b; } Work;

typedef struct {
  Params p;
  double pilot_fq_mg, pilot_advance_cad;
  /* derived, as EngineParams' properties and _Physics.__init__ compute them */
  double v_disp_cyl, v_disp, v_clear, kc, ke, rho_amb, comp_k;
  /* geometry */
  int G;
  double *theta, *vol, *area, *dtheta, *dvol;
  double v_ivc, v_evo;
  /* (V_ivc / V)^k of the motored pressure, per grid point */
  double *pvr;
  /* the work arrays of the engines in their closed cycle at once (esm_cycle's lanes) */
  Work work[LANES];
} Esm;

/* numpy's maximum/minimum: a NaN operand wins (np.maximum propagates NaN) */
static double npmax(double a, double b) { return a != a || b != b ? a + b : (a > b ? a : b); }
static double npmin(double a, double b) { return a != a || b != b ? a + b : (a < b ? a : b); }
/* ceil of x for the sub-step count; x not finite, or out of int's range, gives INT_MIN (what
 * x86's conversion gives, without the undefined behaviour of converting it) */
static int ceil_pos(double x) {
  const int n = x > -2147483649.0 && x < 2147483648.0 ? (int)x : INT_MIN;
  return (double)n < x && n < INT_MAX ? n + 1 : n;
}
/* one NaN for every NaN: C leaves a NaN's sign and payload to the compiler, which picks them
 * differently where it lays two lanes side by side; an output NaN is the same bits either way */
static double canon(double x) { return x == x ? x : NAN; }

const char *esm_param_names(void) { return PARAM_NAMES; }
int esm_n_outputs(void) { return N_OUT; }

/* slider-crank volume [m3] at theta [CAD aTDC] (closed_cycle.volume) */
static double volume(const Esm *e, double theta_cad) {
  const Params *p = &e->p;
  const double th = theta_cad * (M_PI / 180.0);       /* np.radians */
  const double a = p->stroke_m / 2.0, l = p->rod_m;
  const double as = a * pm_sin(th);
  const double s = a * pm_cos(th) + sqrt(l * l - as * as);
  return e->v_clear + M_PI / 4 * (p->bore_m * p->bore_m) * (l + a - s);
}

void esm_free(void *h) {
  Esm *e = h;
  if (!e) return;
  free(e->theta);
  free(e);
}

/* linspace(a, b, n + 1): a + i (b - a) / n, the last exactly b (numpy's arithmetic) */
static int linspace(double *out, double a, double b, int n, int with_end) {
  const double step = (b - a) / n;
  for (int i = 0; i < n; i++) out[i] = i * step + a;
  if (with_end) out[n] = b;
  return n + with_end;
}

void *esm_new(const double *params, int n_params, double pilot_fq_mg, double pilot_advance_cad) {
  if (n_params != (int)(sizeof(Params) / sizeof(double))) return NULL;
  Esm *e = calloc(1, sizeof(Esm));
  if (!e) return NULL;
  memcpy(&e->p, params, sizeof(Params));
  const Params *p = &e->p;
  e->pilot_fq_mg = pilot_fq_mg;
  e->pilot_advance_cad = pilot_advance_cad;
  e->v_disp_cyl = M_PI / 4 * (p->bore_m * p->bore_m) * p->stroke_m;
  e->v_disp = e->v_disp_cyl * p->n_cyl;
  e->v_clear = e->v_disp_cyl / (p->compression_ratio - 1.0);
  e->kc = (p->gamma_air - 1.0) / p->gamma_air;
  e->ke = (p->gamma_exh - 1.0) / p->gamma_exh;
  e->rho_amb = p->p_amb_pa / (p->r_air * p->t_amb_k);
  e->comp_k = e->rho_amb * M_PI * (p->r_comp_m * p->r_comp_m * p->r_comp_m);
  /* the crank-angle grid (closed_cycle.make_geometry) */
  int n1 = 0, n2, n3;
  if (p->fine_start_cad > p->ivc_cad) {
    n1 = ceil_pos((p->fine_start_cad - p->ivc_cad) / p->dcad_coarse);
    if (n1 < 1) n1 = 1;
  }
  n2 = ceil_pos((p->fine_end_cad - p->fine_start_cad) / p->dcad_fine);
  if (n2 < 1) n2 = 1;
  n3 = ceil_pos((p->evo_cad - p->fine_end_cad) / p->dcad_coarse);
  if (n3 < 1) n3 = 1;
  const int G = n1 + n2 + n3 + 1;
  if (G < 2 || G > 1000000) { free(e); return NULL; }
  e->G = G;
  /* the grid (6 arrays) and each lane's work arrays (6 each), in one block */
  e->theta = malloc(sizeof(double) * (6 + 6 * LANES) * G);
  if (!e->theta) { free(e); return NULL; }
  double *w = e->theta;
  e->vol = w + G; e->area = w + 2 * G; e->dtheta = w + 3 * G; e->dvol = w + 4 * G;
  e->pvr = w + 5 * G;
  for (int l = 0; l < LANES; l++) {
    double *b = w + (6 + 6 * l) * G;
    e->work[l] = (Work){b, b + G, b + 2 * G, b + 3 * G, b + 4 * G, b + 5 * G};
  }
  int k = 0;
  if (n1) k += linspace(e->theta + k, p->ivc_cad, p->fine_start_cad, n1, 0);
  k += linspace(e->theta + k, p->fine_start_cad, p->fine_end_cad, n2, 0);
  k += linspace(e->theta + k, p->fine_end_cad, p->evo_cad, n3, 1);
  const double a_pist = M_PI / 4 * (p->bore_m * p->bore_m);
  for (int j = 0; j < G; j++) {
    e->vol[j] = volume(e, e->theta[j]);
    e->area[j] = 2.0 * a_pist * p->area_factor_head + 4.0 * e->vol[j] / p->bore_m;
  }
  for (int j = 0; j + 1 < G; j++) {
    e->dtheta[j] = e->theta[j + 1] - e->theta[j];
    e->dvol[j] = e->vol[j + 1] - e->vol[j];
  }
  e->v_ivc = e->vol[0];
  e->v_evo = e->vol[G - 1];
  /* (V_ivc / V)^k of the motored pressure depends on the grid alone */
  for (int j = 0; j < G; j++) e->pvr[j] = pm_pow(e->v_ivc / e->vol[j], p->k_poly);
  return e;
}

int esm_grid_size(const void *h) { return ((const Esm *)h)->G; }

/* ---------------- closed cycle ---------------- */

static double wiebe(double theta, double soc, double dur, double m, double a) {
  const double z = npmax(theta - soc, 0.0) / dur;
  return -pm_expm1(-a * pm_pow(z, m + 1.0));
}

/* the double Wiebe of one injection at a grid point: beta W(dur_p, m_p) + (1 - beta) W(dur_d,
 * m_d), with the two powers z^(m+1) of z = (theta - soc) / dur from one logarithm of
 * theta - soc (log_dp, log_dd: the durations' logarithms) */
static double wiebe2(double theta, double soc, double beta, double log_dp, double mp1,
                     double log_dd, double md1, double a) {
  const double d = theta - soc;
  if (!(d > 0.0)) return d == d ? 0.0 : d;      /* z = 0 before the start (NaN stays NaN) */
  const double l = pm_log(d);
  const double wp = -pm_expm1(-a * pm_exp(mp1 * (l - log_dp)));
  const double wd = -pm_expm1(-a * pm_exp(md1 * (l - log_dd)));
  return beta * wp + (1 - beta) * wd;
}

static double watson_delay_ms(const Params *p, double p_pa, double t_k) {
  return p->watson_a * pm_pow(p_pa / 1e5, -1.02) * pm_exp(p->watson_e_k / t_k);
}

static double smooth_min1(double lam, double sharp) {
  lam = npmax(lam, 1e-6);
  return pm_pow(1.0 + pm_pow(lam, -sharp), -1.0 / sharp);
}

/* moles of NO per cylinder at EVO (closed_cycle._zeldovich), one engine */
static double zeldovich(const Esm *e, const Work *w, double mfb, double m_max, double p_ivc,
                        double t_ivc) {
  const Params *p = &e->p;
  const int G = e->G;
  const double ku = p->nox_k_unburned;
  const double kb = (p->nox_k_burned - 1.0) / p->nox_k_burned;
  const double eu = (ku - 1.0) / ku;
  double num = 0.0, den = 0.0;
  for (int j = 0; j < G; j++) {
    double dxb = w->xb[j] - (j ? w->xb[j - 1] : 0.0);
    dxb = npmax(dxb, 0.0);
    const double pr = w->pres[j] / p_ivc;
    if (dxb == 0.0 && !(w->xb[j] > 1e-6) && pr > 0.0 && pr < INFINITY) {
      /* nothing burns here and the zone is not active: its sums gain exactly 0 (the numpy
       * form's 0 * finite), its T_b is unused */
      w->t_b[j] = 0.0;
      continue;
    }
    const double lpr = pm_log(pr);
    const double t_u = t_ivc * pm_exp(eu * lpr);
    const double s_is = pm_exp(kb * lpr);
    const double t_ad = t_u + p->nox_dt_ad_k;
    num += dxb * t_ad / s_is;
    den += dxb;
    w->t_b[j] = den > 0 ? s_is * num / npmax(den, 1e-300) : t_u;
  }
  const double afr_b = 1.0 + p->afr_stoich / p->nox_phi_b;
  double nno = 0.0;
  /* the last grid point is never integrated (the numpy slice ends at G - 1) */
  for (int j = 0; j + 1 < G; j++) {
    const double T = w->t_b[j];
    if (!(w->xb[j] > 1e-6 && T > p->nox_freeze_k)) continue;
    const double conc = w->pres[j] / (R_UNIV * T) * 1e-6;        /* mol/cm3 */
    const double o2 = p->nox_x_o2 * conc, n2 = p->nox_x_n2 * conc, h2o = p->nox_x_h2o * conc;
    const double o_e = 3.97e2 * (1.0 / sqrt(T)) * sqrt(o2) * pm_exp(-31090.0 / T);
    const double no_e = sqrt(20.3 * pm_exp(-21650.0 / T) * o2 * n2);
    const double oh_e = 2.129e2 * pm_exp(-0.57 * pm_log(T)) * pm_exp(-4595.0 / T)
                        * sqrt(o_e * h2o);
    const double k1f = 7.6e13 * pm_exp(-38000.0 / T);
    const double k1r = 1.6e13;
    const double k2r = 1.5e9 * T * pm_exp(-19500.0 / T);
    const double k3f = 4.1e13;
    const double r1 = k1f * o_e * n2;
    const double r2 = k2r * no_e * o_e;
    const double n_e = k1f * o_e * n2 / (k1r * no_e);
    const double r3 = k3f * n_e * oh_e;
    const double kk = r1 / (r2 + r3);
    const double mb = npmin(w->xb[j] * (mfb * afr_b), m_max);
    const double vb = (mb / p->nox_molar_mass_kg) / conc;         /* cm3 */
    const double two_r1 = 2.0 * r1 * 1.0;
    const double c = vb > 0 ? nno / npmax(vb, 1e-300) : 0.0;
    const double al = c / no_e;
    const double rate = two_r1 * (1.0 - al * al) / (1.0 + al * kk);
    double cn = c + rate * w->dts[j];
    cn = rate > 0 ? npmin(cn, no_e) : npmax(cn, npmin(no_e, c));
    nno = cn * vb;
  }
  return nno;
}

/* ---------------- air path ---------------- */

typedef struct { double w_c, p_c, t_im; } Comp;

static Comp compressor(const Esm *e, double p_im, double omega) {
  const Params *p = &e->p;
  Comp r;
  const double pi_c = p_im / p->p_amb_pa;
  const double tau = pm_pow(pi_c, e->kc) - 1.0;
  const double u = p->r_comp_m * omega;
  const double psi = 2.0 * p->cp_air * p->t_amb_k * tau / (u * u);
  const double x = 1.0 - psi / p->comp_psi_max;
  const double xs = 0.5 * (x + sqrt(x * x + 1e-4));        /* smooth max(x, 0) */
  const double phi = p->comp_phi_max * xs / sqrt(xs + 0.02) * sqrt(1.02);
  r.w_c = e->comp_k * omega * phi;
  const double d1 = phi / p->comp_phi_opt - 1.0, d2 = npmax(pi_c, 1.0) - p->comp_pi_opt;
  double eta = p->comp_eta_max - p->comp_q_phi * (d1 * d1) - p->comp_q_pi * (d2 * d2);
  eta = npmin(npmax(eta, p->comp_eta_min), p->comp_eta_max);
  r.p_c = r.w_c * p->cp_air * p->t_amb_k * tau / eta;
  const double t_c = p->t_amb_k * (1.0 + tau / eta);
  r.t_im = t_c - p->ic_effectiveness * (t_c - p->t_cool_k);
  return r;
}

static double eta_vol(const Params *p, double p_im, double p_em) {
  return npmin(npmax(p->eta_v0 - p->eta_v_bp * (p_em / p_im - 1.0), 0.5), 0.98);
}

/* ---------------- one cycle (model._Physics.cycle), in stages ----------------
 *
 * A cycle is bound by two sequential chains: the closed cycle's Woschni integration over the
 * crank angle and the air path's sub-steps, each step waiting for the one before. Two engines'
 * chains are independent, so esm_cycle runs the engines of a batch two at a time, their steps
 * interleaved in one loop (a lane each), and the CPU overlaps them. A lane does exactly the
 * operations, in exactly the order, of an engine run alone (the same statements; this file is
 * built without contraction or reassociation): the interleaving changes no bit
 * (tests/unit/test_esm_compiled.py: a batch equals its engines run one at a time). */

/* one engine's cycle between its stages */
typedef struct {
  /* inputs */
  const double *st;
  double fq, soi, vgt, speed, j_turbo, v_im;
  double *ns, *o;
  Work *w;
  /* the charge and the closed cycle */
  double m_air, m_cyl, p_ivc, t_ivc, mf, mfp, mf_tot, lam, eta_b, soc_p;
  /* the Woschni integration's constants and state */
  double w1, w2f, hk, inv_m, mr, pk, tk;
  /* the closed cycle's results */
  double work_j, p_max, ca50, t_evo, nox_cyl_ppm;
  /* the cycle's results and the air path's constants and state */
  double torque, imep, fmep, pmep, bmep, power_w, eff, bsfc, t_cyc, t_em, fuel_rate, dt, a_vgt,
      k_im, k_em, vd_tot_n, sq_rt, cpe_tem;
  int nsub;
  double s[4];
} Cyc;

/* the charge at IVC, the heat release, and the Woschni integration's start */
static void stage_charge(const Esm *e, Cyc *y) {
  const Params *p = &e->p;
  const double *st = y->st;
  const double p_im = st[0], p_em = st[1], omega = st[2], t_res = st[5];
  const double soi = y->soi, speed = y->speed;
  const Comp c0 = compressor(e, p_im, omega);
  const double eta_v = eta_vol(p, p_im, p_em);
  /* charge at IVC: fresh air + residual gas (clearance volume at p_em, T_res) */
  const double m_air = eta_v * p_im * e->v_disp_cyl / (p->r_air * c0.t_im);
  const double m_res = p_em * e->v_clear / (p->r_exh * t_res);
  const double m_cyl = m_air + m_res;
  const double t_ivc = (m_air * (c0.t_im + p->t_intake_heating_k) + m_res * t_res) / m_cyl;
  const double p_ivc = m_cyl * p->r_air * t_ivc / e->v_ivc;
  const double mf = y->fq * 1e-6, mfp = e->pilot_fq_mg * 1e-6;
  y->m_air = m_air; y->m_cyl = m_cyl; y->p_ivc = p_ivc; y->t_ivc = t_ivc; y->mf = mf;
  y->mfp = mfp;
  /* the closed cycle (closed_cycle.closed_cycle) */
  const double mf_main = mf, mf_pilot = mfp;
  const int G = e->G;
  const double *theta = e->theta;
  Work *w = y->w;
  const double mf_tot = mf_main + mf_pilot;
  const double lam = m_air / npmax(mf_tot * p->afr_stoich, 1e-12);
  const double eta_b = p->eta_comb * smooth_min1(lam, p->rich_sharpness);
  const double q_tot = eta_b * mf_tot * p->lhv_j_per_kg;
  const double cad_per_ms = 6.0 * speed / 1000.0;
  const double k = p->k_poly;
  /* motored (polytropic) state at the injection angles -> ignition delay */
  const double th_pil = soi - e->pilot_advance_cad;
  const double v_pil = volume(e, th_pil);
  const double p_pil = p_ivc * pm_pow(e->v_ivc / v_pil, k);
  const double t_pil = t_ivc * pm_pow(e->v_ivc / v_pil, k - 1.0);
  const double soc_p = th_pil + watson_delay_ms(p, p_pil, t_pil) * cad_per_ms;
  const double a = p->wiebe_a, mp_ = p->wiebe_m_premixed, md_ = p->wiebe_m_diffusion;
  /* pilot released fraction by main SOI (analytic Wiebe) */
  const double zp = npmax(soi - soc_p, 0.0);
  const double xp_soi =
      p->pilot_beta * -pm_expm1(-a * pm_pow(zp / p->pilot_dur_p_cad, mp_ + 1))
      + (1 - p->pilot_beta) * -pm_expm1(-a * pm_pow(zp / p->pilot_dur_d_cad, md_ + 1));
  const double v_soi = volume(e, soi);
  const double p_soi = p_ivc * pm_pow(e->v_ivc / v_soi, k);
  const double t_soi = t_ivc * pm_pow(e->v_ivc / v_soi, k - 1.0);
  const double cv_soi = p->cv_a + p->cv_b * t_soi;
  const double dt_pil = p->pilot_heat_to_delay * eta_b * mf_pilot * p->lhv_j_per_kg * xp_soi
                        / (m_cyl * cv_soi);
  const double t_eff = t_soi + dt_pil;
  const double p_eff = p_soi * t_eff / t_soi;
  const double tau_m = watson_delay_ms(p, p_eff, t_eff);
  const double soc_m = soi + tau_m * cad_per_ms;
  const double beta_m = p->main_beta_max * tau_m / (tau_m + p->main_tau_ref_ms);
  const double lam_c = npmax(lam, 0.3);
  double dur_md = (p->main_dur_d0_cad * pm_pow(npmax(mf_main, 1e-9) / 50e-6, p->main_dur_d_exp_m)
                   * pm_pow(speed / 1500.0, p->main_dur_d_exp_n)
                   * pm_pow(2.0 / lam_c, p->main_dur_d_exp_l));
  dur_md = npmax(dur_md, 1.0);
  const double mf_div = npmax(mf_tot, 1e-12);
  const double l_pp = pm_log(p->pilot_dur_p_cad), l_pd = pm_log(p->pilot_dur_d_cad);
  const double l_mp = pm_log(p->main_dur_p_cad), l_md = pm_log(dur_md);
  for (int j = 0; j < G; j++) {
    const double th = theta[j];
    const double pil = wiebe2(th, soc_p, p->pilot_beta, l_pp, mp_ + 1.0, l_pd, md_ + 1.0, a);
    const double mai = wiebe2(th, soc_m, beta_m, l_mp, mp_ + 1.0, l_md, md_ + 1.0, a);
    w->xb[j] = (mf_pilot * pil + mf_main * mai) / mf_div;
  }
  for (int j = 0; j + 1 < G; j++) w->dq[j] = q_tot * (w->xb[j + 1] - w->xb[j]);
  /* Woschni */
  const double sp = 2.0 * p->stroke_m * speed / 60.0;
  y->w1 = p->woschni_c1 * sp;
  y->w2f = p->woschni_c2 * e->v_disp_cyl * t_ivc / (p_ivc * e->v_ivc);
  y->hk = 3.26 * pm_pow(p->bore_m, -0.2) * pm_pow(1e-3, 0.8) * p->ht_mult;
  y->inv_m = 1.0 / m_cyl;
  y->mr = m_cyl * p->r_air;
  y->pk = p_ivc;
  y->tk = t_ivc;
  w->pres[0] = p_ivc;
  w->temp[0] = t_ivc;
  y->mf_tot = mf_tot; y->lam = lam; y->eta_b = eta_b; y->soc_p = soc_p;
}

/* the Woschni integration of L engines, their steps interleaved */
static inline __attribute__((always_inline)) void stage_woschni(const Esm *e, Cyc *const *y,
                                                                const int L) {
  const Params *p = &e->p;
  const int G = e->G;
  const double *theta = e->theta;
  const double ca = p->cv_a, cb = p->cv_b, R = p->r_air, tw = p->t_wall_k;
  for (int j = 0; j + 1 < G; j++) {
    for (int l = 0; l < L; l++) {
      Cyc *c_ = y[l];
      Work *w = c_->w;
      const double speed = c_->speed, pk = c_->pk, tk = c_->tk;
      const double p_mot = c_->p_ivc * e->pvr[j];
      const double comb_on = (theta[j] >= c_->soc_p ? 1.0 : 0.0) * c_->w2f;
      const double dt_s = e->dtheta[j] / (6.0 * speed);
      w->dts[j] = dt_s;
      const double hadt = c_->hk * e->area[j] * dt_s;
      const double half_r_dv_over_v = 0.5 * R * e->dvol[j] / e->vol[j + 1];
      const double ww = c_->w1 + comb_on * npmax(pk - p_mot, 0.0);
      const double h = pm_exp(0.8 * pm_log(pk * ww) - 0.55 * pm_log(tk));
      const double dqh = h * hadt * (tk - tw);
      const double c = tk * (ca + 0.5 * cb * tk) + (w->dq[j] - dqh - 0.5 * pk * e->dvol[j])
                       * c_->inv_m;
      const double bb = ca + half_r_dv_over_v;
      const double tn = 2.0 * c / (bb + sqrt(bb * bb + 2.0 * cb * c));
      const double pn = c_->mr * tn / e->vol[j + 1];
      c_->tk = tn;
      c_->pk = pn;
      w->pres[j + 1] = pn;
      w->temp[j + 1] = tn;
    }
  }
}

/* the closed cycle's results, the exhaust, the torque, and the air path's start */
static void stage_torque(const Esm *e, Cyc *y) {
  const Params *p = &e->p;
  const int G = e->G;
  const double *theta = e->theta;
  const Work *w = y->w;
  double work = 0.0;
  int jmax = 0;
  for (int j = 0; j + 1 < G; j++) work += 0.5 * (w->pres[j + 1] + w->pres[j]) * e->dvol[j];
  for (int j = 1; j < G; j++)
    if (w->pres[j] > w->pres[jmax] || (w->pres[j] != w->pres[j] && w->pres[jmax] == w->pres[jmax]))
      jmax = j;           /* np.argmax: the first maximum (a NaN counts as the maximum) */
  y->work_j = work;
  y->p_max = w->pres[jmax];
  /* CA50 of the cumulative heat release */
  const double target = 0.5 * w->xb[G - 1];
  int idx = 0;
  for (int j = 0; j < G; j++) if (w->xb[j] >= target) { idx = j; break; }
  if (idx < 1) idx = 1;
  if (idx > G - 1) idx = G - 1;
  const double x0 = w->xb[idx - 1], x1 = w->xb[idx];
  const double frac = (target - x0) / npmax(x1 - x0, 1e-300);
  y->ca50 = theta[idx - 1] + npmin(npmax(frac, 0.0), 1.0) * (theta[idx] - theta[idx - 1]);
  y->t_evo = w->temp[G - 1];
  const double mf_tot = y->mf_tot, m_cyl = y->m_cyl;
  const double nox_mol = zeldovich(e, w, y->eta_b * mf_tot, m_cyl + mf_tot, y->p_ivc, y->t_ivc);
  const double n_exh = (m_cyl + mf_tot) / p->nox_molar_mass_kg;
  y->nox_cyl_ppm = p->nox_mult * 1e6 * nox_mol / n_exh;
  /* exhaust: mass-averaged enthalpy of the gas leaving the cylinder */
  const double *st = y->st;
  const double p_im = st[0], p_em = st[1], t_res = st[5];
  const double speed = y->speed;
  const double m_res = p_em * e->v_clear / (p->r_exh * t_res);
  const double t_evo = y->t_evo;
  const double cv_bar = p->cv_a + 0.5 * p->cv_b * t_evo;
  const double ge = p->gamma_exh;
  const double h_out = m_cyl * cv_bar * t_evo + p_em * (e->v_evo - e->v_clear)
                       - p_em * e->v_clear / (ge - 1.0);
  const double m_out = npmax(m_cyl - m_res, 0.2 * m_cyl);
  const double t_out = h_out / (m_out * p->cp_exh);
  double t_em = p->t_amb_k + p->exh_port_retention * (t_out - p->t_amb_k);
  t_em = npmax(t_em, p->t_amb_k);
  /* work, friction, torque */
  const double imep = y->work_j / e->v_disp_cyl;
  const double pmep = p_em - p_im;
  const double sp = 2.0 * p->stroke_m * speed / 60.0;
  const double fmep = p->cf_a_pa + p->cf_b * y->p_max + p->cf_c_pa_s_per_m * sp
                      + p->cf_d_pa_s2_per_m2 * sp * sp;
  const double bmep = imep - pmep - fmep;
  const double torque = bmep * e->v_disp / (4.0 * M_PI);
  const double power_w = torque * speed * (2.0 * M_PI / 60.0);
  const double fuel_rate = (y->mf + y->mfp) * p->n_cyl * speed / 120.0;
  const double eff = power_w / (fuel_rate * p->lhv_j_per_kg);
  const double bsfc = power_w > 0 ? fuel_rate * 3.6e9 / npmax(power_w, 1e-9) : INFINITY;
  /* the air path over the cycle */
  const double t_cyc = 120.0 / speed;
  const int nsub = ceil_pos(t_cyc / p->max_substep_s - 1e-9);
  const double dt = t_cyc / nsub;
  y->a_vgt = -pm_expm1(-dt / p->tau_vgt_s);
  y->k_im = p->r_air / y->v_im;
  y->k_em = p->r_exh * t_em / p->v_em_m3;
  y->vd_tot_n = e->v_disp * speed / 120.0;
  y->sq_rt = sqrt(p->r_exh * t_em);
  y->cpe_tem = p->cp_exh * t_em;
  y->torque = torque; y->imep = imep; y->fmep = fmep; y->pmep = pmep; y->bmep = bmep;
  y->power_w = power_w; y->eff = eff; y->bsfc = bsfc; y->t_cyc = t_cyc; y->t_em = t_em;
  y->fuel_rate = fuel_rate; y->dt = dt; y->nsub = nsub;
  y->s[0] = st[0]; y->s[1] = st[1]; y->s[2] = st[2]; y->s[3] = st[3];
}

/* `steps` air-path sub-steps (model._air_scalar) of L engines, their steps interleaved */
static inline __attribute__((always_inline)) void stage_air(const Esm *e, Cyc *const *y,
                                                            const int L, int steps) {
  const Params *p = &e->p;
  const double sq_dlt = sqrt(1.0 + p->turb_delta);
  const double pim_min = 0.3 * p->p_amb_pa, pem_min = 0.5 * p->p_amb_pa;
  for (int it = 0; it < steps; it++) {
    for (int l = 0; l < L; l++) {
      Cyc *c_ = y[l];
      double p_im = c_->s[0], p_em = c_->s[1], omega = c_->s[2], u_s = c_->s[3];
      const double cpe_tem = c_->cpe_tem;
      const Comp c = compressor(e, p_im, omega);
      const double ev = eta_vol(p, p_im, p_em);
      const double w_ei = ev * p_im * c_->vd_tot_n / (p->r_air * c.t_im);
      /* turbine */
      const double pi_t = npmin(p->p_amb_pa / p_em, 1.0);
      const double lpt = pm_log(pi_t);
      const double xt = 1.0 - pm_exp(p->turb_kt * lpt);
      const double f = xt / sqrt(xt + p->turb_delta) * sq_dlt;
      const double uv = u_s / 100.0;
      const double area = p->a_turb_max_m2 * (1.0 - p->vgt_close_k * (uv * uv));
      const double w_t = area * p_em * f / c_->sq_rt;
      const double taut = 1.0 - pm_exp(e->ke * lpt);
      const double bsr = p->r_turb_m * omega / sqrt(2.0 * cpe_tem * taut + 1.0);
      const double db = bsr - p->turb_bsr_opt;
      const double etat = npmin(npmax(p->turb_eta_max - p->turb_c_m * (db * db),
                                      p->turb_eta_min), p->turb_eta_max);
      const double p_t = etat * w_t * cpe_tem * taut;
      const double dp_im = c_->k_im * c.t_im * (c.w_c - w_ei);
      const double dp_em = c_->k_em * (w_ei + c_->fuel_rate - w_t);
      const double dom = (p_t - c.p_c) / (c_->j_turbo * omega);
      const double dt = c_->dt;
      p_im = p_im + dt * dp_im;
      p_em = p_em + dt * dp_em;
      omega = npmax(omega + dt * dom, p->omega_min);
      u_s = u_s + c_->a_vgt * (c_->vgt - u_s);
      p_im = npmax(p_im, pim_min);
      p_em = npmax(p_em, pem_min);
      c_->s[0] = p_im; c_->s[1] = p_em; c_->s[2] = omega; c_->s[3] = u_s;
    }
  }
}

/* the NOx sensor, the new state and the outputs */
static void stage_outputs(const Esm *e, Cyc *y) {
  const Params *p = &e->p;
  const double *s = y->s;
  const double nox_s = y->st[4];
  const Comp c1 = compressor(e, s[0], s[2]);
  /* NOx sensor */
  const double a_nox = -pm_expm1(-y->t_cyc / p->tau_nox_sensor_s);
  const double nox_new = nox_s + a_nox * (y->nox_cyl_ppm - nox_s);
  double *ns = y->ns, *o = y->o;
  ns[0] = s[0]; ns[1] = s[1]; ns[2] = s[2]; ns[3] = s[3]; ns[4] = nox_new; ns[5] = y->t_em;
  /* EngineOutputs, in its field order */
  o[0] = y->torque; o[1] = s[0]; o[2] = nox_new; o[3] = y->nox_cyl_ppm; o[4] = s[1];
  o[5] = c1.t_im; o[6] = y->t_em; o[7] = s[2] * 60.0 / (2.0 * M_PI); o[8] = y->lam;
  o[9] = y->p_max; o[10] = y->ca50; o[11] = y->bsfc; o[12] = y->eff; o[13] = y->imep;
  o[14] = y->fmep; o[15] = y->pmep; o[16] = y->bmep; o[17] = y->power_w / 1e3;
  o[18] = y->m_air * 1e6; o[19] = c1.w_c; o[20] = s[3]; o[21] = y->fq; o[22] = y->soi;
  o[23] = y->vgt; o[24] = y->speed;
  for (int q = 0; q < N_STATE; q++) ns[q] = canon(ns[q]);
  for (int q = 0; q < N_OUT; q++) o[q] = canon(o[q]);
}

static void cyc_init(Esm *e, Cyc *y, int lane, const double *st, double fq, double soi,
                     double vgt, double speed, double j_turbo, double v_im, double *ns,
                     double *o) {
  y->st = st; y->fq = fq; y->soi = soi; y->vgt = vgt; y->speed = speed; y->j_turbo = j_turbo;
  y->v_im = v_im; y->ns = ns; y->o = o; y->w = &e->work[lane];
}

/* one engine's cycle */
static void cycle1(Esm *e, const double *st, double fq, double soi, double vgt, double speed,
                   double j_turbo, double v_im, double *ns, double *o) {
  Cyc a;
  Cyc *y[1] = {&a};
  cyc_init(e, &a, 0, st, fq, soi, vgt, speed, j_turbo, v_im, ns, o);
  stage_charge(e, &a);
  stage_woschni(e, y, 1);
  stage_torque(e, &a);
  stage_air(e, y, 1, a.nsub);
  stage_outputs(e, &a);
}

/* LANES engines' cycles, their chains interleaved: each the bits of cycle1 */
static void cycle_lanes(Esm *e, const double *st, const double *fq, const double *soi,
                        const double *vgt, const double *speed, double j_turbo, double v_im,
                        double *ns, double *o) {
  Cyc c[LANES];
  Cyc *y[LANES];
  int left[LANES];
  for (int l = 0; l < LANES; l++) {
    y[l] = &c[l];
    cyc_init(e, y[l], l, st + N_STATE * l, fq[l], soi[l], vgt[l], speed[l], j_turbo, v_im,
             ns + N_STATE * l, o + N_OUT * l);
    stage_charge(e, y[l]);
  }
  stage_woschni(e, y, LANES);
  for (int l = 0; l < LANES; l++) {
    stage_torque(e, y[l]);
    left[l] = c[l].nsub > 0 ? c[l].nsub : 0;   /* below 1 (a speed not finite): none, as cycle1 */
  }
  /* the air path's sub-steps: those every engine still has to take, together, then the rest
   * of those left (the counts differ where the speeds do) */
  for (;;) {
    Cyc *act[LANES];
    int k = 0, steps = 0;
    for (int l = 0; l < LANES; l++)
      if (left[l] > 0) {
        steps = k == 0 || left[l] < steps ? left[l] : steps;
        act[k++] = y[l];
      }
    if (k == 0) break;
    if (k == LANES)
      stage_air(e, act, LANES, steps);
    else
      for (int l = 0; l < k; l++) stage_air(e, &act[l], 1, steps);
    for (int l = 0; l < LANES; l++) if (left[l] > 0) left[l] -= steps;
  }
  for (int l = 0; l < LANES; l++) stage_outputs(e, y[l]);
}

/* one cycle of n engines: state (n x 6) -> new_state (n x 6), outs (n x 25) */
void esm_cycle(void *h, int n, const double *state, const double *fq, const double *soi,
               const double *vgt, const double *speed, double j_turbo, double v_im,
               double *new_state, double *outs) {
  Esm *e = h;
  int i = 0;
  for (; i + LANES <= n; i += LANES)
    cycle_lanes(e, state + N_STATE * i, fq + i, soi + i, vgt + i, speed + i, j_turbo, v_im,
                new_state + N_STATE * i, outs + N_OUT * i);
  for (; i < n; i++)
    cycle1(e, state + N_STATE * i, fq[i], soi[i], vgt[i], speed[i], j_turbo, v_im,
           new_state + N_STATE * i, outs + N_OUT * i);
}

/* the settled state of each engine (model._Physics.steady): the cycle map iterated from a fixed
 * guess with the turbo inertia and intake volume scaled down, each engine until its relative
 * state change is below ss_tol (or not finite), then one cycle with the true parameters */
void esm_steady(void *h, int n, const double *fq, const double *soi, const double *vgt,
                const double *speed, double *state_out, double *outs, int *done) {
  Esm *e = h;
  const Params *p = &e->p;
  const double j = p->j_turbo_kgm2 * p->ss_inertia_scale, v = p->v_im_m3 * p->ss_vim_scale;
  const int max_cycles = (int)p->ss_max_cycles;
  static const int cmp[4] = {0, 1, 2, 5};
  for (int i = 0; i < n; i++) {
    double s[N_STATE] = {1.6e5, 1.9e5, 12000.0, vgt[i], 300.0, 800.0}, ns[N_STATE], o[N_OUT];
    done[i] = 0;
    for (int it = 0; it < max_cycles && !done[i]; it++) {
      cycle1(e, s, fq[i], soi[i], vgt[i], speed[i], j, v, ns, o);
      ns[4] = o[3];
      double rel = -INFINITY;
      for (int q = 0; q < 4; q++) {
        const double r = pm_fabs(ns[cmp[q]] - s[cmp[q]]) / pm_fabs(s[cmp[q]]);
        rel = npmax(rel, r);       /* np.max: a NaN wins */
      }
      done[i] = !isfinite(rel) || rel < p->ss_tol;
      memcpy(s, ns, sizeof s);
    }
    cycle1(e, s, fq[i], soi[i], vgt[i], speed[i], p->j_turbo_kgm2, p->v_im_m3,
           state_out + N_STATE * i, outs + N_OUT * i);
    state_out[N_STATE * i + 4] = outs[N_OUT * i + 3];
    outs[N_OUT * i + 2] = outs[N_OUT * i + 3];
  }
}
