/* The LSTM engine model's step, compiled (engine_lstm.clstm): what the state estimator runs every
 * cycle, with the exact ReLU. The arithmetic is lstm_model.h's, shared with the compiled SQP. */
#include <stdlib.h>
#include <string.h>

#include "lstm_model.h"

typedef struct {
  LstmModel m;
  double *data;
  double *tmp, *un, *xa, *xb;
} Clstm;

void clstm_free(void *h) {
  Clstm *c = h;
  if (c) { free(c->data); free(c->tmp); free(c); }
}

void *clstm_new(const int *dims, const double *data, int n_data) {
  if (lstm_model_size(dims) != n_data) return NULL;
  Clstm *c = calloc(1, sizeof(Clstm));
  if (!c) return NULL;
  c->data = malloc(sizeof(double) * (n_data > 0 ? n_data : 1));
  if (!c->data) { free(c); return NULL; }
  memcpy(c->data, data, sizeof(double) * n_data);
  if (lstm_model_load(&c->m, dims, c->data, n_data) != 0) { clstm_free(c); return NULL; }
  const int nx = c->m.n_x;
  c->tmp = malloc(sizeof(double) * (lstm_step_tmp(&c->m, 1) + 4 + 2 * nx));
  if (!c->tmp) { clstm_free(c); return NULL; }
  c->un = c->tmp + lstm_step_tmp(&c->m, 1);
  c->xa = c->un + 4;
  c->xb = c->xa + nx;
  return c;
}

/* one step: x (n_x) -> xn (n_x), y (3); u: the model's inputs in physical units (n_um) */
void clstm_step(void *h, const double *x, const double *u, double *xn, double *y) {
  Clstm *c = h;
  lstm_normalise(&c->m, u, c->m.n_um > 3 ? u[3] : 0.0, c->un);
  lstm_step(&c->m, x, c->un, xn, y, 1, 0.0, c->tmp);
}

/* the fixed point x = f(x, u) by iteration from x (in: the start, out: the last iterate), until
 * max |x_k+1 - x_k| < tol; y: the output at the last step. Returns the iterations taken, or
 * -(max_iter) when it did not converge (x then holds the last iterate). */
int clstm_fixed_point(void *h, double *x, const double *u, double tol, int max_iter, double *y) {
  Clstm *c = h;
  const int nx = c->m.n_x;
  double *a = c->xa, *b = c->xb;
  memcpy(a, x, sizeof(double) * nx);
  lstm_normalise(&c->m, u, c->m.n_um > 3 ? u[3] : 0.0, c->un);
  for (int it = 1; it <= max_iter; it++) {
    lstm_step(&c->m, a, c->un, b, y, 1, 0.0, c->tmp);
    double dmax = 0.0;
    for (int i = 0; i < nx; i++) {
      const double d = pm_fabs(b[i] - a[i]);
      if (!(d <= dmax)) dmax = d;      /* a NaN stays: never converged */
    }
    double *t = a; a = b; b = t;
    if (dmax < tol) {
      /* the output of the converged state, as NumpyLstm.steady_state returns it */
      lstm_step(&c->m, a, c->un, b, y, 1, 0.0, c->tmp);
      memcpy(x, a, sizeof(double) * nx);
      return it;
    }
  }
  memcpy(x, a, sizeof(double) * nx);
  return -max_iter;
}
