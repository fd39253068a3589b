/* The two-level LSTM engine model's step in C: one definition for the state estimator
 * (engine_lstm.clstm, value only) and the NMPC's compiled SQP (nmpc_node csrc/csqp.c, the value
 * and its tangent directions together).
 *
 * Order of operations, fixed: each product W x is summed over the inner index in order, the
 * bias added after; no fused multiply-add (built with engine_common.cbuild.portable_flags());
 * exp and tanh from the project's pmath.h. The same inputs give the same bits on every CPU.
 *
 * Layout of a model (pack_model in engine_lstm/clstm.py writes it):
 *   dims: [n_um, speed_input, relu_output, cellA(n_in n_fc H n_fc2 n_out), cellB(...)]
 *   data: u_mean[n_um] u_std[n_um] y_mean[3] y_std[3], cellA, cellB
 *   a cell: W_in b_in Wih Whh b_g W_h b_h W_out b_out, row-major as the artifact stores them
 */
#ifndef ENGINE_MPC_LSTM_MODEL_H
#define ENGINE_MPC_LSTM_MODEL_H

#include <string.h>

#include "pmath.h"

#define LSTM_MODEL_DIMS 13

typedef struct {
  int n_in, n_fc, H, n_fc2, n_out;
  const double *W_in, *b_in, *Wih, *Whh, *b_g, *W_h, *b_h, *W_out, *b_out;
} Cell;

typedef struct {
  int n_um;                 /* model inputs: 3 commands (+ speed) */
  int speed_input, relu_output;
  Cell a, b;
  int n_x;                  /* 4 H */
  double u_mean[4], u_std[4], y_mean[3], y_std[3];
} LstmModel;

static const double *lstm_take(const double **p, int n) { const double *r = *p; *p += n; return r; }

static int lstm_cell_size(const int *d) {
  return d[1] * d[0] + d[1] + 4 * d[2] * d[1] + 4 * d[2] * d[2] + 4 * d[2] + d[3] * d[2] + d[3]
         + d[4] * d[3] + d[4];
}

static void lstm_cell_take(Cell *c, const int *d, const double **p) {
  c->n_in = d[0]; c->n_fc = d[1]; c->H = d[2]; c->n_fc2 = d[3]; c->n_out = d[4];
  c->W_in = lstm_take(p, c->n_fc * c->n_in); c->b_in = lstm_take(p, c->n_fc);
  c->Wih = lstm_take(p, 4 * c->H * c->n_fc); c->Whh = lstm_take(p, 4 * c->H * c->H);
  c->b_g = lstm_take(p, 4 * c->H);
  c->W_h = lstm_take(p, c->n_fc2 * c->H); c->b_h = lstm_take(p, c->n_fc2);
  c->W_out = lstm_take(p, c->n_out * c->n_fc2); c->b_out = lstm_take(p, c->n_out);
}

/* the doubles a model of these dims holds, or -1 for dims the kernels do not take */
static int lstm_model_size(const int *dims) {
  const int n_um = dims[0];
  const int *da = dims + 3, *db = dims + 8;
  if (n_um < 3 || n_um > 4 || da[4] + db[4] != 3 || da[0] != n_um || db[0] != n_um + da[4] ||
      da[2] != db[2] || da[2] < 1 || da[1] < 1 || da[3] < 1 || db[1] < 1 || db[3] < 1 ||
      da[4] < 1 || db[4] < 1)
    return -1;
  return 2 * n_um + 6 + lstm_cell_size(da) + lstm_cell_size(db);
}

/* point m into data (which must outlive it); 0, or -1 for a size that does not match */
static int lstm_model_load(LstmModel *m, const int *dims, const double *data, int n_data) {
  const int need = lstm_model_size(dims);
  if (need < 0 || need != n_data) return -1;
  m->n_um = dims[0]; m->speed_input = dims[1]; m->relu_output = dims[2];
  const double *p = data;
  for (int j = 0; j < m->n_um; j++) m->u_mean[j] = *p++;
  for (int j = 0; j < m->n_um; j++) m->u_std[j] = *p++;
  for (int j = 0; j < 3; j++) m->y_mean[j] = *p++;
  for (int j = 0; j < 3; j++) m->y_std[j] = *p++;
  lstm_cell_take(&m->a, dims + 3, &p);
  lstm_cell_take(&m->b, dims + 8, &p);
  m->n_x = 4 * m->a.H;
  return 0;
}

/* y (n x nc) = W (n x k) x (k x nc); column 0 += b after the sum.
 *
 * nc a multiple of 4 (the value and 3 tangents per control move, padded: the NMPC's solver
 * pads its columns so) runs on vectors of 4 columns at a time: one 256-bit vector where the
 * build's ISA has AVX, else two 128-bit ones (SSE2). Either way each lane sums over j in
 * order, one product and one sum at a time, as the scalar loop below does: the vectors change
 * no rounding, and every build and every padding gives the same bits (the NMPC's loops at one
 * and two moves, tests/integration/test_numerics_emulation.py, on the default build and on the
 * x86-64 baseline's). Two rows at a time keep independent sums in flight. */
#ifdef __AVX__
typedef double lstm_v4 __attribute__((vector_size(32)));

/* inlined where it is called, so the paper's 4 columns get a copy with the stride fixed */
static inline __attribute__((always_inline))
void lstm_lin4(double *y, const double *W, const double *x, int n, int k, int nc) {
  int i = 0;
  for (; i + 4 <= n; i += 4) {
    const double *W0 = W + i * k, *W1 = W0 + k, *W2 = W1 + k, *W3 = W2 + k;
    lstm_v4 a0 = {0, 0, 0, 0}, a1 = a0, a2 = a0, a3 = a0;
    for (int j = 0; j < k; j++) {
      lstm_v4 xj;
      memcpy(&xj, x + nc * j, sizeof xj);
      a0 += W0[j] * xj; a1 += W1[j] * xj; a2 += W2[j] * xj; a3 += W3[j] * xj;
    }
    memcpy(y + nc * i, &a0, sizeof a0); memcpy(y + nc * (i + 1), &a1, sizeof a1);
    memcpy(y + nc * (i + 2), &a2, sizeof a2); memcpy(y + nc * (i + 3), &a3, sizeof a3);
  }
  for (; i < n; i++) {
    const double *Wi = W + i * k;
    lstm_v4 a = {0, 0, 0, 0};
    for (int j = 0; j < k; j++) {
      lstm_v4 xj;
      memcpy(&xj, x + nc * j, sizeof xj);
      a += Wi[j] * xj;
    }
    memcpy(y + nc * i, &a, sizeof a);
  }
}
#else
typedef double lstm_v2 __attribute__((vector_size(16)));

/* inlined where it is called, so the paper's 4 columns get a copy with the stride fixed */
static inline __attribute__((always_inline))
void lstm_lin4(double *y, const double *W, const double *x, int n, int k, int nc) {
  int i = 0;
  for (; i + 2 <= n; i += 2) {
    const double *W0 = W + i * k, *W1 = W0 + k;
    lstm_v2 a0 = {0, 0}, a1 = a0, c0 = a0, c1 = a0;
    for (int j = 0; j < k; j++) {
      lstm_v2 lo, hi;
      memcpy(&lo, x + nc * j, sizeof lo);
      memcpy(&hi, x + nc * j + 2, sizeof hi);
      a0 += W0[j] * lo; c0 += W0[j] * hi;
      a1 += W1[j] * lo; c1 += W1[j] * hi;
    }
    memcpy(y + nc * i, &a0, sizeof a0); memcpy(y + nc * i + 2, &c0, sizeof c0);
    memcpy(y + nc * (i + 1), &a1, sizeof a1); memcpy(y + nc * (i + 1) + 2, &c1, sizeof c1);
  }
  for (; i < n; i++) {
    const double *Wi = W + i * k;
    lstm_v2 a = {0, 0}, c = a;
    for (int j = 0; j < k; j++) {
      lstm_v2 lo, hi;
      memcpy(&lo, x + nc * j, sizeof lo);
      memcpy(&hi, x + nc * j + 2, sizeof hi);
      a += Wi[j] * lo; c += Wi[j] * hi;
    }
    memcpy(y + nc * i, &a, sizeof a); memcpy(y + nc * i + 2, &c, sizeof c);
  }
}
#endif

static void lstm_lin(double *y, const double *W, const double *b, const double *x, int n, int k,
                     int nc) {
  if (nc == 4) {
    lstm_lin4(y, W, x, n, k, 4);
    if (b) for (int i = 0; i < n; i++) y[4 * i] += b[i];
    return;
  }
  if (nc % 4 == 0) {
    for (int c = 0; c < nc; c += 4) lstm_lin4(y + c, W, x + c, n, k, nc);
    if (b) for (int i = 0; i < n; i++) y[nc * i] += b[i];
    return;
  }
  for (int i = 0; i < n; i++) {
    double *yi = y + i * nc;
    for (int c = 0; c < nc; c++) yi[c] = 0.0;
    const double *Wi = W + i * k;
    for (int j = 0; j < k; j++) {
      const double w = Wi[j];
      const double *xj = x + j * nc;
      for (int c = 0; c < nc; c++) yi[c] += w * xj[c];
    }
    if (b) yi[0] += b[i];
  }
}

/* relu or its softplus copy, in place, with tangents: max(z,0) + log1p(exp(-beta|z|))/beta */
static void lstm_relu(double *x, int n, int nc, double beta) {
  for (int i = 0; i < n; i++) {
    double *xi = x + i * nc;
    const double z = xi[0];
    double v, d;
    if (beta > 0) {
      /* the derivative sigmoid(beta z) from the same exponential: e / (1 + e) or 1 / (1 + e) */
      const double e = pm_exp(-beta * pm_fabs(z));
      v = (z > 0.0 || z != z ? z : 0.0) + pm_log1p(e) / beta;
      d = (z >= 0 ? 1.0 : e) / (1.0 + e);
    } else {
      v = z > 0.0 || z != z ? z : 0.0;     /* np.maximum(z, 0): a NaN stays NaN */
      d = z > 0 ? 1.0 : 0.0;
    }
    xi[0] = v;
    for (int c = 1; c < nc; c++) xi[c] *= d;
  }
}

/* the doubles of scratch one cell needs */
static int lstm_cell_tmp(const LstmModel *m, int nc) {
  const int fc = m->a.n_fc > m->b.n_fc ? m->a.n_fc : m->b.n_fc;
  const int fc2 = m->a.n_fc2 > m->b.n_fc2 ? m->a.n_fc2 : m->b.n_fc2;
  return (fc + 8 * m->a.H + fc2) * nc;
}

/* the doubles of scratch one step needs */
static int lstm_step_tmp(const LstmModel *m, int nc) {
  return (m->b.n_in + m->a.n_out + m->b.n_out) * nc + lstm_cell_tmp(m, nc);
}

/* one cell with tangents: v (n_in x nc), h, c (H x nc) -> h2, c2 (H x nc), out (n_out x nc) */
static void lstm_cell(const Cell *w, const double *v, const double *h, const double *cs,
                      double *h2, double *c2, double *out, int nc, double beta, int relu_output,
                      double *tmp) {
  const int H = w->H;
  double *z = tmp, *g = z + w->n_fc * nc, *g2 = g + 4 * H * nc, *z2 = g2 + 4 * H * nc;
  lstm_lin(z, w->W_in, w->b_in, v, w->n_fc, w->n_in, nc);
  lstm_relu(z, w->n_fc, nc, beta);
  lstm_lin(g, w->Wih, NULL, z, 4 * H, w->n_fc, nc);
  lstm_lin(g2, w->Whh, NULL, h, 4 * H, H, nc);
  for (int i = 0; i < 4 * H; i++) {
    double *gi = g + i * nc;
    const double *g2i = g2 + i * nc;
    gi[0] = gi[0] + g2i[0] + w->b_g[i];
    for (int c = 1; c < nc; c++) gi[c] += g2i[c];
  }
  for (int j = 0; j < H; j++) {
    const double *gi = g + j * nc, *gf = g + (H + j) * nc, *gg = g + (2 * H + j) * nc,
                 *go = g + (3 * H + j) * nc, *cj = cs + j * nc;
    const double i0 = pm_sigmoid(gi[0]), f0 = pm_sigmoid(gf[0]), t0 = pm_tanh(gg[0]),
                 o0 = pm_sigmoid(go[0]);
    const double cn = f0 * cj[0] + i0 * t0;
    const double tc = pm_tanh(cn);
    double *c2j = c2 + j * nc, *h2j = h2 + j * nc;
    c2j[0] = cn;
    h2j[0] = o0 * tc;
    if (nc > 1) {
      const double di = i0 * (1 - i0), df = f0 * (1 - f0), dt = 1 - t0 * t0, dox = o0 * (1 - o0);
      const double dtc = 1 - tc * tc;
      for (int c = 1; c < nc; c++) {
        const double dc = df * gf[c] * cj[0] + f0 * cj[c] + di * gi[c] * t0 + i0 * dt * gg[c];
        c2j[c] = dc;
        h2j[c] = dox * go[c] * tc + o0 * dtc * dc;
      }
    }
  }
  lstm_lin(z2, w->W_h, w->b_h, h2, w->n_fc2, H, nc);
  lstm_relu(z2, w->n_fc2, nc, beta);
  lstm_lin(out, w->W_out, w->b_out, z2, w->n_out, w->n_fc2, nc);
  if (relu_output) lstm_relu(out, w->n_out, nc, beta);
}

/* one model step: x (n_x x nc) -> xn (n_x x nc), y (3 x nc) physical; un (n_um x nc) normalised
 * inputs; beta: 0 the exact ReLU, > 0 its softplus copy (the OCP's) */
static void lstm_step(const LstmModel *m, const double *x, const double *un, double *xn,
                      double *y, int nc, double beta, double *tmp) {
  const int H = m->a.H;
  const int na = m->a.n_out, nb = m->b.n_out;
  double *vb = tmp, *ya = vb + m->b.n_in * nc, *yb = ya + na * nc, *t2 = yb + nb * nc;
  lstm_cell(&m->a, un, x, x + 2 * H * nc, xn, xn + 2 * H * nc, ya, nc, beta, m->relu_output, t2);
  memcpy(vb, un, sizeof(double) * m->n_um * nc);
  memcpy(vb + m->n_um * nc, ya, sizeof(double) * na * nc);
  lstm_cell(&m->b, vb, x + H * nc, x + 3 * H * nc, xn + H * nc, xn + 3 * H * nc, yb, nc, beta,
            m->relu_output, t2);
  for (int i = 0; i < 3; i++) {
    const double *yi = i < na ? ya + i * nc : yb + (i - na) * nc;
    y[i * nc] = yi[0] * m->y_std[i] + m->y_mean[i];
    for (int c = 1; c < nc; c++) y[i * nc + c] = yi[c] * m->y_std[i];
  }
}

/* the normalised input of a command u (3) at a speed: un[j] = (u_j - mean_j) / std_j */
static void lstm_normalise(const LstmModel *m, const double *u, double speed, double *un) {
  for (int j = 0; j < m->n_um; j++) un[j] = ((j < 3 ? u[j] : speed) - m->u_mean[j]) / m->u_std[j];
}

#endif
