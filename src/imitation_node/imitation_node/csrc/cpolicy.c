/* The imitation policy's step in C (imitation_node.cpolicy): FC + ReLU -> LSTM -> FC + ReLU ->
 * FC, with the normalisation folded into the first and last layers, the arithmetic of
 * policy.NumpyPolicy.step (gates i, f, o as 0.5 tanh(z/2) + 0.5, then g). One call per cycle:
 * the Python-to-numpy call overheads of the numpy form are most of its cost.
 *
 * The folding is done here too, in a fixed order, and tanh is the project's pmath.h: built with
 * engine_common.cbuild.portable_flags(), a command is the same bits on every CPU (numpy's fold
 * goes through the CPU's BLAS, its tanh through numpy's SIMD kernels). */
#include <stdlib.h>
#include <string.h>

#include "pmath.h"

typedef struct {
  int n_in, F, H, F2, n_out;
  double *W1, *b1, *WgT, *bg, *W2, *b2, *W3, *b3;  /* row-major as NumpyPolicy holds them,
                                                      Wg transposed */
  double *zh, *c, *g, *z2;                          /* zh = [z1 (F) | h (H)] */
} Pol;

static double *copy(const double *src, int n) {
  double *d = malloc(sizeof(double) * (n > 0 ? n : 1));
  if (d) memcpy(d, src, sizeof(double) * n);
  return d;
}

void cpol_free(void *h) {
  Pol *p = h;
  if (!p) return;
  double *all[] = {p->W1, p->b1, p->WgT, p->bg, p->W2, p->b2, p->W3, p->b3, p->zh, p->c, p->g,
                   p->z2};
  for (size_t i = 0; i < sizeof all / sizeof *all; i++) free(all[i]);
  free(p);
}

/* dims: [n_in, F, H, F2, n_out]; data: the artifact's arrays, concatenated: fc_in_W (F x n_in)
 * fc_in_b, lstm_Wih (4H x F), lstm_Whh (4H x H), lstm_b (gates i, f, g, o as torch stores
 * them), fc_hidden_W (F2 x H), fc_hidden_b, fc_out_W (n_out x F2), fc_out_b, x_mean, x_std,
 * y_mean, y_std */
void *cpol_new(const int *dims, const double *data) {
  Pol *p = calloc(1, sizeof(Pol));
  if (!p) return NULL;
  p->n_in = dims[0]; p->F = dims[1]; p->H = dims[2]; p->F2 = dims[3]; p->n_out = dims[4];
  const int n_in = p->n_in, F = p->F, H = p->H, F2 = p->F2, n_out = p->n_out, K = F + H;
  const double *W_in = data, *b_in = W_in + F * n_in, *Wih = b_in + F, *Whh = Wih + 4 * H * F,
               *bl = Whh + 4 * H * H, *W_h = bl + 4 * H, *b_h = W_h + F2 * H,
               *W_out = b_h + F2, *b_out = W_out + n_out * F2, *x_mean = b_out + n_out,
               *x_std = x_mean + n_in, *y_mean = x_std + n_in, *y_std = y_mean + n_out;
  p->W1 = malloc(sizeof(double) * F * n_in);
  p->b1 = malloc(sizeof(double) * F);
  p->WgT = malloc(sizeof(double) * 4 * H * K);
  p->bg = malloc(sizeof(double) * 4 * H);
  p->W2 = copy(W_h, F2 * H);
  p->b2 = copy(b_h, F2);
  p->W3 = malloc(sizeof(double) * n_out * F2);
  p->b3 = malloc(sizeof(double) * n_out);
  p->zh = calloc(K, sizeof(double));
  p->c = calloc(H, sizeof(double));
  p->g = calloc(4 * H, sizeof(double));
  p->z2 = calloc(F2, sizeof(double));
  if (!p->W1 || !p->b1 || !p->WgT || !p->bg || !p->W2 || !p->b2 || !p->W3 || !p->b3 || !p->zh ||
      !p->c || !p->g || !p->z2) {
    cpol_free(p);
    return NULL;
  }
  /* z-scoring folded into the first layer: W1 = W / std, b1 = b - W1 mean (summed in order) */
  for (int i = 0; i < F; i++) {
    double s = 0.0;
    for (int j = 0; j < n_in; j++) {
      p->W1[i * n_in + j] = W_in[i * n_in + j] / x_std[j];
      s += p->W1[i * n_in + j] * x_mean[j];
    }
    p->b1[i] = b_in[i] - s;
  }
  /* gate rows reordered i, f, o (sigmoids, their rows halved) then g; [Wih | Whh] transposed */
  for (int r = 0; r < 4 * H; r++) {
    const int src = r < 2 * H ? r : (r < 3 * H ? r + H : r - H);
    const double scale = r < 3 * H ? 0.5 : 1.0;
    for (int j = 0; j < F; j++) p->WgT[j * 4 * H + r] = Wih[src * F + j] * scale;
    for (int j = 0; j < H; j++) p->WgT[(F + j) * 4 * H + r] = Whh[src * H + j] * scale;
    p->bg[r] = bl[src] * scale;
  }
  /* the output's de-normalisation folded into the last layer */
  for (int i = 0; i < n_out; i++) {
    for (int j = 0; j < F2; j++) p->W3[i * F2 + j] = W_out[i * F2 + j] * y_std[i];
    p->b3[i] = b_out[i] * y_std[i] + y_mean[i];
  }
  return p;
}

/* h, c (H each) in or out: set = 1 writes them into the policy, 0 reads them out */
void cpol_state(void *hp, double *h, double *c, int set) {
  Pol *p = hp;
  if (set) {
    memcpy(p->zh + p->F, h, sizeof(double) * p->H);
    memcpy(p->c, c, sizeof(double) * p->H);
  } else {
    memcpy(h, p->zh + p->F, sizeof(double) * p->H);
    memcpy(c, p->c, sizeof(double) * p->H);
  }
}

void cpol_step(void *hp, const double *x, double *y) {
  Pol *p = hp;
  const int n_in = p->n_in, F = p->F, H = p->H, F2 = p->F2, n_out = p->n_out, K = F + H;
  double *z1 = p->zh, *h = p->zh + F, *g = p->g, *c = p->c, *z2 = p->z2;
  for (int i = 0; i < F; i++) {
    double s = 0.0;
    for (int j = 0; j < n_in; j++) s += p->W1[i * n_in + j] * x[j];
    s += p->b1[i];
    z1[i] = s > 0.0 || s != s ? s : 0.0;      /* np.maximum(s, 0): NaN stays */
  }
  /* the gates as a sum of columns (Wg stored transposed): each g[i] still adds its terms in j
   * order, as the row-wise dot product would, and the loop over i vectorises */
  for (int i = 0; i < 4 * H; i++) g[i] = 0.0;
  for (int j = 0; j < K; j++) {
    const double zj = p->zh[j], *w = p->WgT + (size_t)j * 4 * H;
    for (int i = 0; i < 4 * H; i++) g[i] += w[i] * zj;
  }
  for (int i = 0; i < 4 * H; i++) g[i] = pm_tanh(g[i] + p->bg[i]);
  for (int i = 0; i < 3 * H; i++) g[i] = g[i] * 0.5 + 0.5;      /* i, f, o */
  for (int i = 0; i < H; i++) {
    c[i] = c[i] * g[H + i] + g[i] * g[3 * H + i];
    h[i] = g[2 * H + i] * pm_tanh(c[i]);
  }
  for (int i = 0; i < F2; i++) {
    double s = 0.0;
    for (int j = 0; j < H; j++) s += p->W2[i * H + j] * h[j];
    s += p->b2[i];
    z2[i] = s > 0.0 || s != s ? s : 0.0;
  }
  for (int i = 0; i < n_out; i++) {
    double s = 0.0;
    for (int j = 0; j < F2; j++) s += p->W3[i * F2 + j] * z2[j];
    y[i] = s + p->b3[i];
  }
}
