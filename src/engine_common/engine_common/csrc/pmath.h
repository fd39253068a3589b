/* The project's portable math: exp, expm1, log, log1p, pow, tanh, sigmoid, sin, cos in binary64.
 *
 * Why: the C library's versions differ between machines (glibc picks FMA, FMA4 or SSE2 variants
 * at run time, and its algorithms change between releases), so a lockstep run computed with them
 * is bit-exact only on the machine that recorded it. These are written with the basic IEEE 754
 * operations alone (+ - * /, comparisons, bit moves; no fma, no libm call), in a fixed order, and
 * built without contraction or fast-math (engine_common.cbuild.PORTABLE_FLAGS): the same inputs
 * give the same bits on every x86-64 CPU, whatever ISA the code is built for. docs/design.md,
 * "Numerics", lists what uses them; tests/unit/test_pmath.py measures their error (against
 * 80-digit references: at most a few ulp, see there) and their independence of the build.
 *
 * The algorithms are the textbook table-driven ones (Tang's exp and log): argument reduction by
 * a table of N = 128 entries, a short Taylor polynomial on the small remainder, double-double
 * arithmetic (Dekker's exact product and Knuth's exact sum) where a result needs more than 53
 * bits. Every constant comes from engine_common/pmath_gen.py (pmath_tables.h).
 *
 * Domain notes: pm_sin and pm_cos reduce by pi/2 in three parts, exact for |x| < 2^20 * pi/2;
 * beyond that they return NaN (the project needs crank angles only). Everything else covers the
 * whole binary64 range with C99 Annex F special values.
 */
#ifndef ENGINE_MPC_PMATH_H
#define ENGINE_MPC_PMATH_H

#include <stdint.h>
#include <string.h>

#include "pmath_tables.h"

#define PM_INLINE static inline __attribute__((unused))

PM_INLINE uint64_t pm_bits(double x) { uint64_t u; memcpy(&u, &x, sizeof u); return u; }
PM_INLINE double pm_double(uint64_t u) { double x; memcpy(&x, &u, sizeof x); return x; }
PM_INLINE double pm_fabs(double x) { return pm_double(pm_bits(x) & 0x7fffffffffffffffULL); }
PM_INLINE double pm_copysign(double x, double s) {
  return pm_double((pm_bits(x) & 0x7fffffffffffffffULL) | (pm_bits(s) & 0x8000000000000000ULL));
}
/* 2^e for -1022 <= e <= 1023 */
PM_INLINE double pm_pow2i(int e) { return pm_double((uint64_t)(e + 1023) << 52); }

/* a + b = s + t exactly (Knuth's TwoSum: any order of magnitude) */
PM_INLINE double pm_two_sum(double a, double b, double *t) {
  const double s = a + b, bb = s - a;
  *t = (a - (s - bb)) + (b - bb);
  return s;
}

/* a = hi + lo with hi holding the top 26 bits (Veltkamp's split; |a| < 2^995) */
PM_INLINE void pm_split(double a, double *hi, double *lo) {
  const double c = 134217729.0 * a;   /* 2^27 + 1 */
  *hi = c - (c - a);
  *lo = a - *hi;
}

/* a * b = p + e exactly (Dekker's product, no fma) */
PM_INLINE double pm_two_prod(double a, double b, double *e) {
  double ah, al, bh, bl;
  const double p = a * b;
  pm_split(a, &ah, &al);
  pm_split(b, &bh, &bl);
  *e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
  return p;
}

/* ---- exp ---------------------------------------------------------------------------------- */

/* exp(x + xt) for |xt| small against 2^-10, x finite in [-745.2, 709.79]: the table reduction
 * x = (128 k' + j) ln2/128 + r, |r| <= ln2/256, then 2^k' * 2^(j/128) * (1 + p(r)) */
PM_INLINE double pm_exp_core(double x, double xt) {
  const double shift = 0x1.8p52;
  double kd = x * PM_INV_LN2_N + shift;   /* round to nearest integer */
  kd -= shift;
  const int k = (int)kd;
  double r = x - kd * PM_LN2_HI_N;          /* exact (Sterbenz): k * HI has 35 bits */
  r = r - kd * PM_LN2_LO_N;
  r = r + xt;
  const int j = k & (PM_EXP_N - 1);
  const int e = k >> 7;                     /* floor(k / 128) */
  const double r2 = r * r;
  double q = PM_EXP_C[3];
  q = PM_EXP_C[2] + r * q;
  q = PM_EXP_C[1] + r * q;
  q = PM_EXP_C[0] + r * q;
  const double p = r + r2 * q;              /* e^r - 1 */
  const double th = PM_EXP_T[2 * j], tl = PM_EXP_T[2 * j + 1];
  const double y = th + (tl + th * p);      /* 2^(j/128) e^r in [0.99, 2) */
  if (e > 1023) return (y * 2.0) * pm_pow2i(e - 1);
  if (e < -1021) return (y * pm_pow2i(e + 1000)) * 0x1p-1000;   /* one rounding: subnormal */
  return y * pm_pow2i(e);
}

PM_INLINE double pm_exp(double x) {
  if (!(x == x)) return x + x;              /* NaN */
  if (x > 709.782712893383973096) return x * 0x1p1023;   /* +inf: overflow */
  if (x < -745.2) return 0.0;               /* -inf too */
  return pm_exp_core(x, 0.0);
}

/* exp(x) - 1, accurate for small |x| */
PM_INLINE double pm_expm1(double x) {
  if (!(x == x)) return x + x;
  if (x > 709.782712893383973096) return x * 0x1p1023;
  /* e^x > 2^1009: e^x - 1 rounds to e^x, and the table path's 2^e would overflow near the top */
  if (x > 700.0) return pm_exp_core(x, 0.0);
  if (x < -38.0) return -1.0;               /* e^x < 2^-54: -1 + e^x rounds to -1 */
  const double ax = pm_fabs(x);
  if (ax < 0x1p-54) return x;
  if (ax < 0.125) {
    /* the Taylor series to x^12: no cancellation, error < 0.6 ulp */
    double q = PM_EXPM1_C[9];
    for (int i = 8; i >= 0; i--) q = PM_EXPM1_C[i] + x * q;
    const double x2 = x * x;
    return x + (0.5 * x2 + x * x2 * q);
  }
  const double shift = 0x1.8p52;
  double kd = x * PM_INV_LN2_N + shift;
  kd -= shift;
  const int k = (int)kd;
  double r = x - kd * PM_LN2_HI_N;
  r = r - kd * PM_LN2_LO_N;
  const double r2 = r * r;
  double q = PM_EXP_C[3];
  q = PM_EXP_C[2] + r * q;
  q = PM_EXP_C[1] + r * q;
  q = PM_EXP_C[0] + r * q;
  const double p = r + r2 * q;
  const int j = k & (PM_EXP_N - 1), e = k >> 7;
  const double s = pm_pow2i(e);             /* normal: |x| < 710 */
  const double th = PM_EXP_T[2 * j] * s, tail = (PM_EXP_T[2 * j + 1] + PM_EXP_T[2 * j] * p) * s;
  double t;
  const double h = pm_two_sum(th, -1.0, &t);   /* 2^(k/128) - 1, exactly as h + t */
  return h + (t + tail);
}

/* ---- log ---------------------------------------------------------------------------------- */

/* the table path of the log, x positive, finite and normal: log x = h + rh + lo with h exact
 * (k ln2_hi + the table's hi, both multiples of 2^-42), |rh| < 2^-8 + 2^-26, |lo| < 2^-40;
 * the absolute error of the three is below 2^-68 */
PM_INLINE double pm_log_table(double x, double *rh_out, double *lo_out) {
  const uint64_t ix = pm_bits(x);
  const uint64_t tmp = ix - PM_LOG_OFF_BITS;
  const int i = (int)((tmp >> 45) & (PM_LOG_N - 1));
  const int k = (int)((int64_t)tmp >> 52);
  const double z = pm_double(ix - (tmp & 0xfff0000000000000ULL));   /* [0.6875, 1.375) */
  const double invc = PM_LOG_T3[3 * i], lch = PM_LOG_T3[3 * i + 1], lcl = PM_LOG_T3[3 * i + 2];
  /* z * invc exactly (invc has 26 bits: Dekker's product needs z split alone), minus 1
   * exactly: r = rh + rl */
  double zh, zl;
  pm_split(z, &zh, &zl);
  const double ph = z * invc;
  const double rl = (zh * invc - ph) + zl * invc;
  const double rh = ph - 1.0;
  /* log1p(rh) - rh, Estrin's scheme: shorter chains than Horner's, the same terms */
  const double r2 = rh * rh, r4 = r2 * r2;
  const double q01 = PM_LOG_T[0] + rh * PM_LOG_T[1], q23 = PM_LOG_T[2] + rh * PM_LOG_T[3];
  const double q45 = PM_LOG_T[4] + rh * PM_LOG_T[5];
  const double q = (q01 + r2 * q23) + r4 * (q45 + r2 * PM_LOG_T[6]);
  const double poly = -0.5 * r2 + rh * r2 * q;
  const double kd = (double)k;
  *rh_out = rh;
  *lo_out = kd * PM_LN2_LO + lcl + (rl - rl * rh) + poly;
  return kd * PM_LN2_HI + lch;
}

/* log(x) = hi + lo (|lo| < ulp(hi)), x positive, finite and normal; relative error < 2^-64 */
PM_INLINE double pm_log_dd(double x, double *lo) {
  double r = x - 1.0;
  if (pm_fabs(r) < 0x1p-5) {
    /* near 1: log1p(r) = r - r^2/2 + r^3 Q(r), r exact (Sterbenz), r^2 exact by Dekker */
    double r2l;
    const double r2 = pm_two_prod(r, r, &r2l);
    double q = PM_LOG_1[11];
    for (int i = 10; i >= 0; i--) q = PM_LOG_1[i] + r * q;
    const double tail = r * r2 * q;
    double t;
    const double h = pm_two_sum(r, -0.5 * r2, &t);
    const double l = t + (-0.5 * r2l + tail);
    const double hi = h + l;
    *lo = l - (hi - h);
    return hi;
  }
  double rh, lo_t;
  const double h0 = pm_log_table(x, &rh, &lo_t);
  double t;
  const double s = pm_two_sum(h0, rh, &t);
  const double l = t + lo_t;
  const double hi = s + l;
  *lo = l - (hi - s);
  return hi;
}

PM_INLINE double pm_log(double x) {
  if (!(x == x)) return x + x;
  if (x < 0.0) return (x - x) / 0.0;          /* NaN */
  if (x == 0.0) return -1.0 / 0.0;            /* -inf */
  if (x == 1.0 / 0.0) return x;
  if (x < 0x1p-1022) {                        /* subnormal: scale into the normal range */
    double lo;
    const double hi = pm_log_dd(x * 0x1p52, &lo);
    double t;
    const double s = pm_two_sum(hi, -52.0 * PM_LN2_HI, &t);
    return s + (t + (lo - 52.0 * PM_LN2_LO));
  }
  if (pm_fabs(x - 1.0) < 0x1p-5) {
    double lo;
    const double hi = pm_log_dd(x, &lo);
    return hi + lo;
  }
  /* h + (rh + lo): h exact, rh + lo rounds at 2^-3 of the result's ulp (|log x| > 2^-5) */
  double rh, lo;
  const double h = pm_log_table(x, &rh, &lo);
  return h + (rh + lo);
}

/* log(1 + x), accurate for small |x| */
PM_INLINE double pm_log1p(double x) {
  if (!(x == x)) return x + x;
  if (x < -1.0) return (x - x) / 0.0;
  if (x == -1.0) return -1.0 / 0.0;
  if (x == 1.0 / 0.0) return x;
  const double ax = pm_fabs(x);
  if (ax < 0x1p-54) return x;
  if (ax < 0x1p-5) {                          /* the near-1 branch of the log, r = x exactly */
    double r2l;
    const double r2 = pm_two_prod(x, x, &r2l);
    double q = PM_LOG_1[11];
    for (int i = 10; i >= 0; i--) q = PM_LOG_1[i] + x * q;
    double t;
    const double h = pm_two_sum(x, -0.5 * r2, &t);
    return h + (t + (-0.5 * r2l + x * r2 * q));
  }
  if (x > 0x1p53) return pm_log(x);
  /* 1 + x = u + d exactly; log(1 + x) = log(u) + log1p(d / u), d / u tiny */
  double d;
  const double u = pm_two_sum(1.0, x, &d);
  if (pm_fabs(u - 1.0) < 0x1p-5) {
    double lo;
    const double hi = pm_log_dd(u, &lo);
    return hi + (lo + d / u);
  }
  double rh, lo;
  const double h = pm_log_table(u, &rh, &lo);
  return h + (rh + (lo + d / u));
}

/* ---- pow ---------------------------------------------------------------------------------- */

/* 1 if y is an odd integer, 2 if an even one, 0 if not an integer (y finite) */
PM_INLINE int pm_int_kind(double y) {
  const double ay = pm_fabs(y);
  if (ay >= 0x1p53) return 2;                 /* every such double is even */
  if (ay >= 0x1p52) return (pm_bits(ay) & 1) ? 1 : 2;   /* integers, ulp 1: the last bit */
  if (ay < 1.0) return y == 0.0 ? 2 : 0;
  const double shift = 0x1p52;
  const double t = (ay + shift) - shift;      /* nearest integer (ay < 2^52) */
  if (t != ay) return 0;
  const double h = 0.5 * ay;
  return ((h + shift) - shift) == h ? 2 : 1;
}

PM_INLINE double pm_pow(double x, double y) {
  const double inf = 1.0 / 0.0;
  if (y == 0.0 || x == 1.0) return 1.0;
  if (!(x == x) || !(y == y)) return x + y;
  const double ay = pm_fabs(y);
  double sign = 1.0;
  if (x < 0.0 || (x == 0.0 && pm_bits(x) >> 63)) {
    if (ay == inf) {
      if (x == -1.0) return 1.0;
    } else {
      const int kind = pm_int_kind(y);
      if (kind == 0) {
        if (x != 0.0 && x != -inf) return (x - x) / 0.0;   /* negative ** non-integer: NaN */
      } else if (kind == 1) {
        sign = -1.0;
      }
    }
    x = -x;
  }
  if (x == 0.0) return y < 0.0 ? sign * inf : sign * 0.0;
  if (x == inf) return y < 0.0 ? sign * 0.0 : sign * inf;
  if (ay == inf) {
    if (x == 1.0) return 1.0;
    return (x < 1.0) == (y < 0.0) ? inf : 0.0;
  }
  /* x * 2^52 for a subnormal x; log(x) as hi + lo */
  double lh, ll;
  if (x < 0x1p-1022) {
    double l2;
    const double h = pm_log_dd(x * 0x1p52, &l2);
    double t;
    lh = pm_two_sum(h, -52.0 * PM_LN2_HI, &t);
    ll = t + (l2 - 52.0 * PM_LN2_LO);
  } else {
    lh = pm_log_dd(x, &ll);
  }
  /* y log(x) = zh + zl: decide overflow and underflow on its size first (no split overflow) */
  const double z = y * lh;
  if (z > 710.0) return sign * inf;
  if (z < -746.0) return sign * 0.0;
  double zl;
  const double zh = pm_two_prod(y, lh, &zl);
  zl = zl + y * ll;
  if (zh > 709.782712893383973096 || zh < -745.2) {
    /* the edges: let the sum decide */
    const double s = zh + zl;
    if (s > 709.782712893383973096) return sign * inf;
    if (s < -745.2) return sign * 0.0;
  }
  return sign * pm_exp_core(zh, zl);
}

/* ---- tanh and the logistic function ------------------------------------------------------- */

PM_INLINE double pm_tanh(double x) {
  if (!(x == x)) return x + x;
  const double a = pm_fabs(x);
  if (a > 22.0) return pm_copysign(1.0, x);   /* 1 - tanh < 2^-63 */
  if (a < 0x1p-28) return x;                  /* tanh x = x (1 - x^2/3): x^2/3 < 2^-57 */
  if (a < 0.0625) {                           /* the Taylor series to x^17 */
    const double x2 = x * x;
    double q = PM_TANH_C[7];
    for (int i = 6; i >= 0; i--) q = PM_TANH_C[i] + x2 * q;
    return x + x * x2 * q;
  }
  if (a < 0.55) {
    const double t = pm_expm1(-2.0 * a);      /* in (-1, 0) */
    return pm_copysign(-t / (t + 2.0), x);
  }
  /* 1 - 2 / (e^2a + 1): the rounding of e^2a + 1 reaches the result only through 2 / (...) */
  const double t = pm_expm1(2.0 * a);
  return pm_copysign(1.0 - 2.0 / (t + 2.0), x);
}

/* 1 / (1 + e^-z) */
PM_INLINE double pm_sigmoid(double z) { return 1.0 / (1.0 + pm_exp(-z)); }

/* ---- sin and cos (|x| < 2^20 pi/2) -------------------------------------------------------- */

PM_INLINE double pm_sin_kernel(double r) {    /* |r| <= pi/4 */
  const double r2 = r * r;
  double q = PM_SIN_C[8];
  for (int i = 7; i >= 0; i--) q = PM_SIN_C[i] + r2 * q;
  return r + r * r2 * q;
}

PM_INLINE double pm_cos_kernel(double r) {
  const double r2 = r * r;
  double q = PM_COS_C[8];
  for (int i = 7; i >= 0; i--) q = PM_COS_C[i] + r2 * q;
  const double h = 0.5 * r2, w = 1.0 - h;
  /* 1 - r^2/2 rounded, its error carried: ((1 - w) - h) is exact */
  return w + (((1.0 - w) - h) + r2 * r2 * q);
}

/* x = k pi/2 + r, |r| <= pi/4 (a little more at the rounding edges): returns k mod 4 */
PM_INLINE int pm_reduce_pio2(double x, double *r) {
  const double shift = 0x1.8p52;
  double kd = x * PM_2_OVER_PI + shift;
  kd -= shift;
  *r = ((x - kd * PM_PIO2_1) - kd * PM_PIO2_2) - kd * PM_PIO2_3;
  return (int)((int64_t)kd & 3);
}

PM_INLINE double pm_sin(double x) {
  if (!(pm_fabs(x) < 0x1.921fb54442d18p20)) return (x - x) / 0.0;   /* NaN, inf, too large */
  if (pm_fabs(x) < 0x1p-27) return x;
  double r;
  switch (pm_reduce_pio2(x, &r)) {
    case 0: return pm_sin_kernel(r);
    case 1: return pm_cos_kernel(r);
    case 2: return -pm_sin_kernel(r);
    default: return -pm_cos_kernel(r);
  }
}

PM_INLINE double pm_cos(double x) {
  if (!(pm_fabs(x) < 0x1.921fb54442d18p20)) return (x - x) / 0.0;
  if (pm_fabs(x) < 0x1p-27) return 1.0;
  double r;
  switch (pm_reduce_pio2(x, &r)) {
    case 0: return pm_cos_kernel(r);
    case 1: return -pm_sin_kernel(r);
    case 2: return -pm_cos_kernel(r);
    default: return pm_sin_kernel(r);
  }
}

#endif
