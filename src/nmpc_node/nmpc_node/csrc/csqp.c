/* The LSTM-NMPC's Gauss-Newton SQP as one compiled call (solver `sqp_compiled`).
 *
 * The same algorithm as nmpc_node.ocp.SqpSolver (docs/nmpc.md): single shooting through the
 * two-level LSTM, residuals r and NOx rows g, QP with the Hessian 2 Jr'Jr solved by DAQP (the
 * QP solver CasADi's `daqp` plugin wraps, linked from the CasADi wheel), box trust region on the
 * scaled moves judged on the soft problem's own cost (slack lifted). What differs is where the
 * time goes: the rollout carries the value and its 3M tangent directions together as small dense
 * matrix-matrix products (one pass gives r, g and their Jacobians), and no Python runs between
 * the pieces of an iteration.
 *
 * The model's arithmetic is engine_lstm's csrc/lstm_model.h (one definition with the state
 * estimator's step): a fixed order of operations (products summed over the inner index, bias
 * after), no fused multiply-add, exp/tanh/log1p from the project's pmath.h, so that a solve is
 * the same bits on every CPU (built with engine_common.cbuild.portable_flags()). DAQP, linked
 * from the CasADi wheel, is baseline x86-64 code that calls no libm function but sqrt.
 */
#include <math.h>           /* INFINITY, NAN, isfinite, isnan: macros, no libm call */
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "daqp/api.h"
#include "lstm_model.h"       /* the model's step (engine_lstm csrc/), with pmath.h */

typedef struct {
  LstmModel mod;            /* the two-level LSTM */
  double beta;              /* softplus sharpness of the OCP's copy (0: exact ReLU) */
  /* problem */
  int P, M, n_w, n_r, nd, nc;
  double sw_t, t_s, sw_n, n_s, sw_f, f_s, sw_du, du_s[3], n_max, sw_sq, w_sq, w_sl;
  const double *lbw, *ubw, *w_scale;
  double sqp_tol;
  int gap;                  /* add the exact-minus-smoothed one-step gap to the bias */
  /* work */
  double *buf;
} Ctx;

enum { ST_MAX_ITER = 0, ST_CONVERGED, ST_STALLED, ST_BUDGET, ST_QP_FAILED, ST_FAILED, ST_RTI };
enum { WHY_NONE = 0, WHY_QP_EXIT, WHY_QP_NONFINITE, WHY_QP_VIOLATION };

static double *take(double **p, int n) { double *r = *p; *p += n; return r; }
/* fmin/fmax as C99 defines them (a NaN operand loses), written out: no libm call */
static double mind(double a, double b) { return a < b || b != b ? a : b; }
static double maxd(double a, double b) { return a > b || b != b ? a : b; }
static double clampd(double x, double lo, double hi) { return mind(maxd(x, lo), hi); }

/* problem data of one cycle */
typedef struct {
  const double *x0, *u_prev, *t_ref;
  const double *speed;          /* P: the dyno speed of each predicted cycle */
  double bias[3], du_on;
} Par;

/* a linearised point: r, g, their Jacobians (row-major n x n_w), J, predictions */
typedef struct {
  double *w, *r, *g, *Jr, *Jg, *tq, *nx;
  double J;
} Pt;

static size_t work_size(const Ctx *m) {
  const int nc = m->nc, nx = m->mod.n_x;
  return (size_t)(2 * nx * nc + 3 * nc + m->mod.n_um * nc + lstm_step_tmp(&m->mod, nc));
}

/* r, g, Jr, Jg, J and the predictions at p->w (one rollout with 3M tangents, in the first
 * nt of nc columns) */
static void linearize(const Ctx *m, const Par *q, Pt *p, double *work) {
  const int nc = m->nc, nt = 1 + m->nd, nx = m->mod.n_x, M = m->M, n_w = m->n_w;
  const LstmModel *mod = &m->mod;
  double *x = work, *xn = x + nx * nc, *y = xn + nx * nc, *un = y + 3 * nc, *tmp = un + mod->n_um * nc;
  const double *w = p->w;
  const double s = w[n_w - 1];
  for (int i = 0; i < nx; i++) {
    x[i * nc] = q->x0[i];
    for (int c = 1; c < nc; c++) x[i * nc + c] = 0.0;
  }
  memset(p->Jr, 0, sizeof(double) * m->n_r * n_w);
  memset(p->Jg, 0, sizeof(double) * m->P * n_w);
  int k = 0;                      /* residual row */
  for (int i = 0; i < m->P; i++) {
    const int mv = i < M - 1 ? i : M - 1;
    const double *ui = w + 3 * mv;
    for (int j = 0; j < mod->n_um; j++) {
      double *uj = un + j * nc;
      const double uval = j < 3 ? ui[j] : q->speed[i];
      uj[0] = (uval - mod->u_mean[j]) / mod->u_std[j];
      for (int c = 1; c < nc; c++) uj[c] = 0.0;
      if (j < 3) uj[1 + 3 * mv + j] = 1.0 / mod->u_std[j];
    }
    lstm_step(mod, x, un, xn, y, nc, m->beta, tmp);
    double *t = x; x = xn; xn = t;
    const double ti = y[0] + q->bias[0], ni = y[2 * nc] + q->bias[2];
    p->tq[i] = ti;
    p->nx[i] = ni;
    /* torque, NOx, fuel residuals */
    p->r[k] = m->sw_t * (ti - q->t_ref[i]) / m->t_s;
    for (int c = 1; c < nt; c++) p->Jr[k * n_w + c - 1] = m->sw_t * y[c] / m->t_s;
    k++;
    p->r[k] = m->sw_n * ni / m->n_s;
    for (int c = 1; c < nt; c++) p->Jr[k * n_w + c - 1] = m->sw_n * y[2 * nc + c] / m->n_s;
    k++;
    p->r[k] = m->sw_f * ui[0] / m->f_s;
    p->Jr[k * n_w + 3 * mv] = m->sw_f / m->f_s;
    k++;
    if (i < M) {
      for (int j = 0; j < 3; j++) {
        const double last = i == 0 ? q->u_prev[j] : w[3 * (i - 1) + j];
        const double a = m->sw_du * q->du_on;
        p->r[k] = a * (ui[j] - last) / m->du_s[j];
        p->Jr[k * n_w + 3 * i + j] = a / m->du_s[j];
        if (i > 0) p->Jr[k * n_w + 3 * (i - 1) + j] = -a / m->du_s[j];
        k++;
      }
    }
    p->g[i] = ni / m->n_max - 1.0 - s;
    for (int c = 1; c < nt; c++) p->Jg[i * n_w + c - 1] = y[2 * nc + c] / m->n_max;
    p->Jg[i * n_w + n_w - 1] = -1.0;
  }
  p->r[k] = m->sw_sq * s;
  p->Jr[k * n_w + n_w - 1] = m->sw_sq;
  double J = 0.0;
  for (int j = 0; j < m->n_r; j++) J += p->r[j] * p->r[j];
  p->J = J + m->w_sl * s;
  /* the slack is an auxiliary variable: set it to the NOx violation left (OcpProblem.lifted) */
  double gmax = -INFINITY;
  for (int i = 0; i < m->P; i++) gmax = p->g[i] > gmax ? p->g[i] : gmax;
  double s_new = s + gmax;
  if (!(s_new > 0.0)) s_new = 0.0;
  if (s_new != s) {
    p->w[n_w - 1] = s_new;
    p->J += m->w_sq * (s_new * s_new - s * s) + m->w_sl * (s_new - s);
    p->r[m->n_r - 1] = m->sw_sq * s_new;
    for (int i = 0; i < m->P; i++) p->g[i] -= s_new - s;
  }
}

/* the model's output one step from x0 with u (no tangents) */
static void output1(const Ctx *m, const double *x0, const double *u, double speed, double beta,
                    double *y, double *work) {
  double *xn = work, *un = xn + m->mod.n_x, *tmp = un + 4;
  lstm_normalise(&m->mod, u, speed, un);
  lstm_step(&m->mod, x0, un, xn, y, 1, beta, tmp);
}

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

/* ---- public interface (ctypes) ---- */

/* dims: [P, M, gap, model (LSTM_MODEL_DIMS: lstm_model.h)]
 * data: beta, sw_t t_s sw_n n_s sw_f f_s sw_du du_s[3] n_max sw_sq w_sq w_sl sqp_tol,
 *       lbw[n_w] ubw[n_w] w_scale[n_w], then the model's data */
void *csqp_new(const int *dims, const double *data, int n_data) {
  Ctx *m = calloc(1, sizeof(Ctx));
  if (!m) return NULL;
  m->P = dims[0]; m->M = dims[1]; m->gap = dims[2];
  m->n_w = 3 * m->M + 1;
  m->n_r = 3 * m->P + 3 * m->M + 1;
  m->nd = 3 * m->M;
  /* the value and the tangents, padded with zero columns to a multiple of 4: the model's
   * vector kernel (lstm_lin) takes 4 columns at a time and gives the scalar loop's bits */
  m->nc = (1 + m->nd + 3) / 4 * 4;
  const int head = 1 + 15 + 3 * m->n_w;
  const int model = lstm_model_size(dims + 3);
  /* the shapes the kernels assume (the artifact and NmpcConfig guarantee them today) */
  if (model < 0 || n_data != head + model || m->M < 1 || m->M > m->P) {
    free(m);
    return NULL;
  }
  m->buf = malloc(sizeof(double) * n_data);
  if (!m->buf) { free(m); return NULL; }
  memcpy(m->buf, data, sizeof(double) * n_data);
  double *p = m->buf;
  m->beta = *p++;
  m->sw_t = *p++; m->t_s = *p++; m->sw_n = *p++; m->n_s = *p++; m->sw_f = *p++; m->f_s = *p++;
  m->sw_du = *p++;
  for (int j = 0; j < 3; j++) m->du_s[j] = *p++;
  m->n_max = *p++; m->sw_sq = *p++; m->w_sq = *p++; m->w_sl = *p++; m->sqp_tol = *p++;
  m->lbw = take(&p, m->n_w); m->ubw = take(&p, m->n_w); m->w_scale = take(&p, m->n_w);
  if (lstm_model_load(&m->mod, dims + 3, p, model) != 0) { free(m->buf); free(m); return NULL; }
  return m;
}

void csqp_free(void *h) {
  Ctx *m = h;
  if (m) { free(m->buf); free(m); }
}

/* the model's output y (3) one step from x0 with u: beta < 0 takes the OCP's own sharpness */
void csqp_output(void *h, const double *x0, const double *u, double speed, double beta, double *y) {
  Ctx *m = h;
  double *work = malloc(sizeof(double) * work_size(m));
  if (!work) { y[0] = y[1] = y[2] = NAN; return; }
  output1(m, x0, u, speed, beta < 0 ? m->beta : beta, y, work);
  free(work);
}

/* r, g, Jr, Jg and J at w (for tests against the CasADi problem) */
void csqp_linearize(void *h, const double *par, double *w, double *r, double *g, double *Jr,
                    double *Jg, double *tq, double *nx, double *J) {
  Ctx *m = h;
  const int n_x = m->mod.n_x;
  Par q = {par, par + n_x, par + n_x + 3, par + n_x + 7 + m->P,
           {par[n_x + 3 + m->P], par[n_x + 4 + m->P], par[n_x + 5 + m->P]},
           par[n_x + 6 + m->P]};
  Pt p = {w, r, g, Jr, Jg, tq, nx, 0.0};
  double *work = malloc(sizeof(double) * work_size(m));
  if (!work) { *J = NAN; return; }
  linearize(m, &q, &p, work);
  free(work);
  *J = p.J;
}

/* One cycle's solve.
 * par: [x0 (n_x), u_prev (3), t_ref (P), bias (3), du_on, speed (P)] (OcpProblem.params without the
 *      smoothing gap, which is added here when the context was built with gap = 1)
 * w (in: warm start, out: the point reached), io[0] (in: max_iter, out: iterations),
 * io[1] (in: rti, out: status), io[2] (in: a QP failure to inject at this iteration for tests,
 * 0 none; out: reason), fo[0] (in: radius carried, out: radius),
 * fo[1] (in: budget_s, NaN none), fo[2] (out: J), fo[3] (out: reason value), tq, nx (P, out) */
int csqp_solve(void *h, const double *par, double *w, int *io, double *fo, double *tq_out,
               double *nx_out) {
  const double t_start = now_s();
  Ctx *m = h;
  const int n_w = m->n_w, P = m->P, n_r = m->n_r, max_iter = io[0], rti = io[1], inject = io[2];
  const double budget = fo[1];
  const int n_x = m->mod.n_x;
  Par q = {par, par + n_x, par + n_x + 3, par + n_x + 7 + P,
           {par[n_x + 3 + P], par[n_x + 4 + P], par[n_x + 5 + P]},
           par[n_x + 6 + P]};
  const size_t pt_size = (size_t)(n_w + n_r + P + n_r * n_w + P * n_w + 2 * P);
  const size_t n_work = work_size(m);
  const int n_con = n_w + P;
  double *mem = malloc(sizeof(double) * (2 * pt_size + n_work + n_w * n_w + 2 * n_w + P * n_w
                                         + 3 * n_con + n_w));
  int *sense = calloc(n_con, sizeof(int));
  if (!mem || !sense) { free(mem); free(sense); io[1] = ST_FAILED; return -1; }
  double *cur = mem;
  Pt A, B;
  Pt *pt = &A, *trial = &B;
  for (int s = 0; s < 2; s++) {
    Pt *x = s ? &B : &A;
    x->w = take(&cur, n_w); x->r = take(&cur, n_r); x->g = take(&cur, P);
    x->Jr = take(&cur, n_r * n_w); x->Jg = take(&cur, P * n_w);
    x->tq = take(&cur, P); x->nx = take(&cur, P);
  }
  double *work = take(&cur, n_work), *H = take(&cur, n_w * n_w), *grad = take(&cur, n_w),
         *dw = take(&cur, n_w), *Aqp = take(&cur, P * n_w), *bup = take(&cur, n_con),
         *blo = take(&cur, n_con), *lam = take(&cur, n_con), *tr = take(&cur, n_w);
  if (m->gap && q.du_on != 0.0) {
    /* the exact network's one-step output minus the smoothed one's joins the bias */
    double ye[3], ys[3];
    output1(m, q.x0, q.u_prev, q.speed[0], 0.0, ye, work);
    output1(m, q.x0, q.u_prev, q.speed[0], m->beta, ys, work);
    for (int j = 0; j < 3; j++) q.bias[j] = q.bias[j] + (ye[j] - ys[j]);
  }
  for (int j = 0; j < n_w; j++) pt->w[j] = clampd(w[j], m->lbw[j], m->ubw[j]);
  linearize(m, &q, pt, work);
  int status = ST_MAX_ITER, why = WHY_NONE, iters = 0;
  double why_val = 0.0;
  double radius = mind(1.0, maxd(0.1, 4.0 * fo[0]));
  int have_model = 0;
  DAQPSettings settings;
  daqp_default_settings(&settings);
  for (int it = 0; it < (rti ? 1 : max_iter); it++) {
    iters = it + 1;
    if (!have_model) {
      /* Gauss-Newton: H = 2 Jr'Jr + 1e-8 I, grad = 2 Jr'r + c */
      for (int a = 0; a < n_w; a++) {
        for (int b = 0; b < n_w; b++) {
          double s = 0.0;
          for (int k = 0; k < n_r; k++) s += pt->Jr[k * n_w + a] * pt->Jr[k * n_w + b];
          H[a * n_w + b] = 2.0 * s + (a == b ? 1e-8 : 0.0);
        }
        double s = 0.0;
        for (int k = 0; k < n_r; k++) s += pt->Jr[k * n_w + a] * pt->r[k];
        grad[a] = 2.0 * s;
      }
      grad[n_w - 1] += m->w_sl;
      have_model = 1;
    }
    /* the QP in DAQP's form: simple bounds first (box and trust region), then the NOx rows */
    for (int j = 0; j < n_w; j++) {
      tr[j] = j < n_w - 1 ? radius * m->w_scale[j] : INFINITY;
      blo[j] = maxd(m->lbw[j] - pt->w[j], -tr[j]);
      bup[j] = mind(m->ubw[j] - pt->w[j], tr[j]);
      sense[j] = blo[j] == bup[j] ? 5 : 0;
    }
    for (int i = 0; i < P; i++) {
      blo[n_w + i] = -INFINITY;
      bup[n_w + i] = -pt->g[i];
      sense[n_w + i] = 0;
    }
    memcpy(Aqp, pt->Jg, sizeof(double) * P * n_w);
    double Hq[n_w * n_w], fq[n_w];
    memcpy(Hq, H, sizeof(Hq));          /* DAQP's inputs, kept apart from ours */
    memcpy(fq, grad, sizeof(fq));
    DAQPProblem qp = {n_w, n_con, n_w, Hq, fq, Aqp, bup, blo, sense};
    DAQPResult res;
    res.x = dw;
    res.lam = lam;
    daqp_quadprog(&res, &qp, &settings);
    int fail = 0;
    if (it + 1 == inject) res.exitflag = -100;
    if (res.exitflag != EXIT_OPTIMAL) {
      fail = WHY_QP_EXIT; why_val = res.exitflag;
    } else {
      for (int j = 0; j < n_w; j++) if (!isfinite(dw[j])) fail = WHY_QP_NONFINITE;
      if (!fail) {
        double viol = -INFINITY;
        for (int i = 0; i < P; i++) {
          double s = pt->g[i];
          for (int j = 0; j < n_w; j++) s += pt->Jg[i * n_w + j] * dw[j];
          viol = s > viol ? s : viol;
        }
        if (viol > 1e-6) { fail = WHY_QP_VIOLATION; why_val = viol; }
      }
    }
    if (fail) {
      why = fail;
      status = it == 0 ? ST_FAILED : ST_QP_FAILED;
      break;
    }
    double size = 0.0;
    for (int j = 0; j < n_w - 1; j++) size = maxd(size, pm_fabs(dw[j]) / m->w_scale[j]);
    const int free_step = size < 0.5 * radius;
    if (size < m->sqp_tol && free_step) { status = ST_CONVERGED; break; }
    for (int j = 0; j < n_w; j++) trial->w[j] = clampd(pt->w[j] + dw[j], m->lbw[j], m->ubw[j]);
    linearize(m, &q, trial, work);
    double gd = 0.0, dHd = 0.0;
    for (int a = 0; a < n_w; a++) {
      gd += grad[a] * dw[a];
      for (int b = 0; b < n_w; b++) dHd += dw[a] * H[a * n_w + b] * dw[b];
    }
    const double predicted = -(gd + 0.5 * dHd);
    double actual = pt->J - trial->J, rho;
    if (!isfinite(actual)) {
      actual = -INFINITY; rho = -1.0;
    } else {
      rho = predicted > 0 ? actual / predicted : (actual > 0 ? 1.0 : -1.0);
    }
    if (rho < 0.25) radius = maxd(1e-6, 0.25 * size);
    else if (rho > 0.75 && size > 0.9 * radius) radius = mind(1.0, 2.0 * radius);
    if (rti || actual > 0) {
      Pt *t = pt; pt = trial; trial = t;
      have_model = 0;
    } else if (radius <= 1e-6) {
      status = ST_STALLED;
      break;
    }
    if (!isnan(budget) && now_s() - t_start > budget) { status = ST_BUDGET; break; }
  }
  if (rti && status != ST_FAILED) status = ST_RTI;
  memcpy(w, pt->w, sizeof(double) * n_w);
  memcpy(tq_out, pt->tq, sizeof(double) * P);
  memcpy(nx_out, pt->nx, sizeof(double) * P);
  /* a QP failure leaves the radius as it was (SqpSolver returns before storing it) */
  if (status != ST_FAILED && status != ST_QP_FAILED) fo[0] = radius;
  fo[2] = pt->J;
  fo[3] = why_val;
  io[0] = iters;
  io[1] = status;
  io[2] = why;
  free(mem);
  free(sense);
  return 0;
}
