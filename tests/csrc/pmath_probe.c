/* The project's portable math (engine_common csrc/pmath.h) over arrays, for tests/unit/test_pmath.py:
 * fn picks the function (the order of FUNCTIONS there). */
#include "pmath.h"

void pm_vec(int fn, const double *x, const double *y, double *out, int n) {
  for (int i = 0; i < n; i++) {
    switch (fn) {
      case 0: out[i] = pm_exp(x[i]); break;
      case 1: out[i] = pm_expm1(x[i]); break;
      case 2: out[i] = pm_log(x[i]); break;
      case 3: out[i] = pm_log1p(x[i]); break;
      case 4: out[i] = pm_pow(x[i], y[i]); break;
      case 5: out[i] = pm_tanh(x[i]); break;
      case 6: out[i] = pm_sin(x[i]); break;
      case 7: out[i] = pm_cos(x[i]); break;
      case 8: out[i] = pm_sigmoid(x[i]); break;
      default: out[i] = 0.0;
    }
  }
}
