/* nlgshimmy inline math kernels for the emitted right-hand side (codegen/emit.py).
 *
 * Why: a call into libm clobbers every xmm register, so while ~90 temporaries of f are live
 * each call forces spills (coulomb9's f made 4 sin, 4 cos, 2 atan and 1 pow calls per
 * evaluation). These kernels are plain inline arithmetic on the fast path; outside each
 * kernel's range a cold, out-of-line call to libm keeps the result right.
 *
 * Algorithms and coefficients are FreeBSD msun's (derived from Sun's fdlibm: "Developed at
 * SunPro ... Permission to use, copy, modify, and distribute this software is freely granted,
 * provided that this notice is preserved."): k_sin.c, k_cos.c, e_rem_pio2.c (medium case),
 * s_atan.c, e_log.c, e_exp.c. Measured accuracy against glibc's libm (tests/test_kernels.py,
 * docs/codegen.md):
 *   nlg_sin, nlg_cos  |x| <= NLG_TRIG_MAX (64): <= 1 ulp; else libm
 *   nlg_atan          every finite x: <= 1 ulp (NaN: libm)
 *   nlg_pow           x normal and > 0, y finite, |y log x| <= NLG_POW_MAX_EXP (16):
 *                     relative error <= (|y log x| + 2) 2^-52 (exp of y * log x); else libm
 * Requires IEEE double arithmetic in round-to-nearest and no -ffast-math (the reduction's
 * rounding tricks rely on it).
 */
#ifndef NLG_KERNELS_H
#define NLG_KERNELS_H
#include <math.h>
#include <stdint.h>
#include <string.h>

/* points per call of the lane right-hand side (codegen/emit.py), from the target's vector unit:
 * 8 with AVX-512 or AVX2, else 1 (SSE2's 2 lanes measured slower than the scalar f); the run
 * driver includes this header for the same number.
 *
 * nlg_int: the integer type of the lane loop's values (quadrants, exponent bits, flags). gcc
 * sizes its vectors by the narrowest type in a loop, and the loop has NLG_LANES iterations:
 * with AVX-512 every such value must be 64-bit (AVX-512DQ converts doubles to 64-bit integers),
 * else 16 int32 fill a 64-byte vector, the loop is too short for it, and gcc falls back to
 * 32-byte vectors (coulomb9: 38 ns a point against 25.5 ns in 64-byte vectors, the same bits);
 * with AVX2, 8 lanes of int32 fill its 32-byte vectors (4 lanes fell back to 16-byte vectors:
 * 78-89 ns against 40 ns), and it has no 64-bit conversions. docs/codegen.md. */
#ifndef NLG_LANES
#if defined(__AVX512F__) || defined(__AVX2__)
#define NLG_LANES 8
#else
#define NLG_LANES 1
#endif
#endif
#if defined(__AVX512F__) && defined(__AVX512DQ__)
typedef int64_t nlg_int;
#else
typedef int32_t nlg_int;
#endif

#define NLG_TRIG_MAX 64.0
#define NLG_POW_MAX_EXP 16.0

#if defined(__GNUC__)
#define NLG_COLD __attribute__((noinline, cold))
#define NLG_INLINE static inline __attribute__((always_inline))
#define NLG_UNLIKELY(c) __builtin_expect(!!(c), 0)
#else
#define NLG_COLD
#define NLG_INLINE static inline
#define NLG_UNLIKELY(c) (c)
#endif

/* the fallbacks: out of line, so the fast path holds its registers */
NLG_COLD static double nlg_libm_sin(double x) { return sin(x); }
NLG_COLD static double nlg_libm_cos(double x) { return cos(x); }
NLG_COLD static double nlg_libm_atan(double x) { return atan(x); }
NLG_COLD static double nlg_libm_pow(double x, double y) { return pow(x, y); }

/* sin and cos on [-pi/4, pi/4], x + y the argument (y: the reduction's tail) */
NLG_INLINE double nlg_ksin(double x, double y) {
  const double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
               S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
               S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
  double z = x * x, w = z * z;
  double r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
  double v = z * x;
  return x - ((z * (0.5 * y - v * r) - y) - v * S1);
}

NLG_INLINE double nlg_kcos(double x, double y) {
  const double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
               C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
               C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
  double z = x * x, w = z * z;
  double r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
  double hz = 0.5 * z;
  w = 1.0 - hz;
  return w + (((1.0 - w) - hz) + (z * r - x * y));
}

/* x = n pi/2 + (*y + *yt) for |x| <= NLG_TRIG_MAX (two Cody-Waite rounds, ~118 bits of pi/2) */
NLG_INLINE nlg_int nlg_rem_pio2(double x, double *y, double *yt) {
  const double invpio2 = 6.36619772367581382433e-01, pio2_1 = 1.57079632673412561417e+00,
               pio2_1t = 6.07710050650619224932e-11, pio2_2 = 6.07710050630396597660e-11,
               pio2_2t = 2.02226624879595063154e-21, toint = 6755399441055744.0; /* 1.5 2^52 */
  double fn = (x * invpio2 + toint) - toint;
  double r = x - fn * pio2_1, w = fn * pio2_1t, t;
  t = r; w = fn * pio2_2; r = t - w; w = fn * pio2_2t - ((t - r) - w);
  *y = r - w;
  *yt = (r - *y) - w;
  return (nlg_int)fn;
}

NLG_INLINE double nlg_sin(double x) {
  double a = fabs(x), y, yt;
  if (a <= 0.7853981633974483) return nlg_ksin(x, 0.0);
  if (NLG_UNLIKELY(!(a <= NLG_TRIG_MAX))) return nlg_libm_sin(x);  /* also NaN */
  switch (nlg_rem_pio2(x, &y, &yt) & 3) {
    case 0: return nlg_ksin(y, yt);
    case 1: return nlg_kcos(y, yt);
    case 2: return -nlg_ksin(y, yt);
    default: return -nlg_kcos(y, yt);
  }
}

NLG_INLINE double nlg_cos(double x) {
  double a = fabs(x), y, yt;
  if (a <= 0.7853981633974483) return nlg_kcos(x, 0.0);
  if (NLG_UNLIKELY(!(a <= NLG_TRIG_MAX))) return nlg_libm_cos(x);
  switch (nlg_rem_pio2(x, &y, &yt) & 3) {
    case 0: return nlg_kcos(y, yt);
    case 1: return -nlg_ksin(y, yt);
    case 2: return -nlg_kcos(y, yt);
    default: return nlg_ksin(y, yt);
  }
}

/* s1 + s2 of FreeBSD s_atan.c: atan(a) = a - a (s1 + s2) on the reduced argument a */
NLG_INLINE double nlg_atan_s(double a) {
  const double aT0 = 3.33333333333329318027e-01, aT1 = -1.99999999998764832476e-01,
               aT2 = 1.42857142725034663711e-01, aT3 = -1.11111104054623557880e-01,
               aT4 = 9.09088713343650656196e-02, aT5 = -7.69187620504482999495e-02,
               aT6 = 6.66107313738753120669e-02, aT7 = -5.83357013379057348645e-02,
               aT8 = 4.97687799461593236017e-02, aT9 = -3.65315727442169155270e-02,
               aT10 = 1.62858201153657823623e-02;
  double z = a * a, w = z * z;
  double s1 = z * (aT0 + w * (aT2 + w * (aT4 + w * (aT6 + w * (aT8 + w * aT10)))));
  double s2 = w * (aT1 + w * (aT3 + w * (aT5 + w * (aT7 + w * aT9))));
  return s1 + s2;
}

/* atan of the reduction points 0.5, 1, 1.5, inf as hi + lo */
static const double nlg_atanhi[4] = {4.63647609000806093515e-01, 7.85398163397448278999e-01,
                                     9.82793723247329054082e-01, 1.57079632679489655800e+00};
static const double nlg_atanlo[4] = {2.26987774529616870924e-17, 3.06161699786838301793e-17,
                                     1.39033110312309984516e-17, 6.12323399573676603587e-17};

NLG_INLINE double nlg_atan(double x) {
  double a = fabs(x), z;
  int id;
  if (NLG_UNLIKELY(!(a < 7.378697629483821e19))) return nlg_libm_atan(x);  /* 2^66, inf, NaN */
  if (a < 0.4375) {
    if (a < 7.450580596923828e-09) return x;  /* 2^-27 */
    id = -1;
  } else if (a < 1.1875) {
    if (a < 0.6875) { id = 0; a = (2.0 * a - 1.0) / (2.0 + a); }
    else { id = 1; a = (a - 1.0) / (a + 1.0); }
  } else if (a < 2.4375) { id = 2; a = (a - 1.5) / (1.0 + 1.5 * a); }
  else { id = 3; a = -1.0 / a; }
  if (id < 0) a = x;
  double sa = nlg_atan_s(a);
  if (id < 0) return a - a * sa;
  z = nlg_atanhi[id] - ((a * sa - nlg_atanlo[id]) - a);
  return x < 0 ? -z : z;
}

/* log of a positive normal finite x (FreeBSD e_log.c), as hi + lo is not kept: one double */
NLG_INLINE double nlg_klog(double x) {
  const double ln2_hi = 6.93147180369123816490e-01, ln2_lo = 1.90821492927058770002e-10,
               Lg1 = 6.666666666666735130e-01, Lg2 = 3.999999999940941908e-01,
               Lg3 = 2.857142874366239149e-01, Lg4 = 2.222219843214978396e-01,
               Lg5 = 1.818357216161805012e-01, Lg6 = 1.531383769920937332e-01,
               Lg7 = 1.479819860511658591e-01;
  uint64_t u;
  memcpy(&u, &x, sizeof u);
  nlg_int hx = (nlg_int)(u >> 32);  /* x > 0: the sign bit is clear, the same in 32 or 64 bits */
  nlg_int k = (hx >> 20) - 1023;
  hx &= 0x000fffff;
  nlg_int i = (hx + 0x95f64) & 0x100000;
  u = ((uint64_t)(hx | (i ^ 0x3ff00000)) << 32) | (u & 0xffffffffu);  /* x or x/2 (< 2^31) */
  memcpy(&x, &u, sizeof x);
  k += i >> 20;
  double f = x - 1.0, dk = (double)k;
  double s = f / (2.0 + f), z = s * s, w = z * z;
  double t1 = w * (Lg2 + w * (Lg4 + w * Lg6)), t2 = z * (Lg1 + w * (Lg3 + w * (Lg5 + w * Lg7)));
  double R = t2 + t1, hfsq = 0.5 * f * f;
  return dk * ln2_hi - ((hfsq - (s * (hfsq + R) + dk * ln2_lo)) - f);
}

/* exp of |x| <= 708 (FreeBSD e_exp.c; scaling by 2^k through the exponent bits) */
NLG_INLINE double nlg_kexp(double x) {
  const double invln2 = 1.44269504088896338700e+00, ln2HI = 6.93147180369123816490e-01,
               ln2LO = 1.90821492927058770002e-10, P1 = 1.66666666666666019037e-01,
               P2 = -2.77777777770155933842e-03, P3 = 6.61375632143793436117e-05,
               P4 = -1.65339022054652515390e-06, P5 = 4.13813679705723846039e-08,
               toint = 6755399441055744.0;
  double kd = (x * invln2 + toint) - toint;
  double hi = x - kd * ln2HI, lo = kd * ln2LO;
  double r = hi - lo, t = r * r;
  double c = r - t * (P1 + t * (P2 + t * (P3 + t * (P4 + t * P5))));
  double y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi);
  uint64_t u = (uint64_t)(int64_t)((nlg_int)kd + 1023) << 52;  /* |kd| <= 1022: 32 bits */
  double scale;
  memcpy(&scale, &u, sizeof scale);
  return y * scale;
}

NLG_INLINE double nlg_pow(double x, double y) {
  if (NLG_UNLIKELY(!(x >= 2.2250738585072014e-308 && x <= 1.7976931348623157e308)
                   || !(fabs(y) <= 1e300)))
    return nlg_libm_pow(x, y);  /* x <= 0, subnormal, inf or NaN; y inf or NaN */
  double z = y * nlg_klog(x);
  if (NLG_UNLIKELY(!(fabs(z) <= NLG_POW_MAX_EXP))) return nlg_libm_pow(x, y);
  return nlg_kexp(z);
}

/* fmax and fmin as selects (C's results, NaN ignored; of +0 and -0 either), so that the lane
 * right-hand side, where a libm call would stop the vectorizer, gives the same bits */
NLG_INLINE double nlg_fmax(double a, double b) { return (a > b || b != b) ? a : b; }
NLG_INLINE double nlg_fmin(double a, double b) { return (a < b || b != b) ? a : b; }

/* ---- lane kernels: the same results, without branches, for the SIMD-lane right-hand side ----
 *
 * nlg_*_l(x, &bad) returns bit for bit what nlg_*(x) returns wherever that kernel's fast path
 * applies (every operation is the scalar kernel's, in its order; the branches become selects
 * over values computed for every lane), and sets *bad where the scalar kernel would call libm:
 * the caller recomputes such a lane with the scalar right-hand side. Integer work is nlg_int
 * (above). tests/test_kernels.py checks both claims.
 */
/* the flags a lane kernel sets in *bad: the scalar kernel would call libm (the 0 or 1 of !in);
 * an argument left the range of a small-angle kernel (nlg_sin_sl, nlg_cos_sl) */
#define NLG_BAD_LIBM 1
#define NLG_BAD_RANGE 2

/* sin and cos of the reduced argument of x (both, for every lane) and its quadrant n */
NLG_INLINE nlg_int nlg_trig_l(double x, nlg_int *bad, double *s, double *c) {
  double a = fabs(x), y, yt;
  nlg_int small = a <= 0.7853981633974483, in = a <= NLG_TRIG_MAX;
  *bad |= !in;
  nlg_int n = nlg_rem_pio2(in ? x : 0.0, &y, &yt);
  y = small ? x : y; yt = small ? 0.0 : yt;
  *s = nlg_ksin(y, yt); *c = nlg_kcos(y, yt);
  return small ? 0 : n;
}

NLG_INLINE double nlg_sin_l(double x, nlg_int *bad) {
  double s, c;
  nlg_int n = nlg_trig_l(x, bad, &s, &c);
  double r = (n & 1) ? c : s;
  return (n & 2) ? -r : r;
}

NLG_INLINE double nlg_cos_l(double x, nlg_int *bad) {
  double s, c;
  nlg_int n = nlg_trig_l(x, bad, &s, &c);
  double r = (n & 1) ? s : c;
  return ((n + 1) & 2) ? -r : r;
}

/* sin and cos of an argument expected within [-pi/4, pi/4] (emit.py: an angle of the structure,
 * a state or a state plus a parameter term): the small kernel alone, which is what nlg_sin_l and
 * nlg_cos_l (and the scalar kernels) compute there, without the reduction and the other kernel;
 * NLG_BAD_RANGE outside it (NaN too), where the caller evaluates the lanes again with the full
 * kernels */
NLG_INLINE double nlg_sin_sl(double x, nlg_int *bad) {
  *bad |= !(fabs(x) <= 0.7853981633974483) ? NLG_BAD_RANGE : 0;
  return nlg_ksin(x, 0.0);
}

NLG_INLINE double nlg_cos_sl(double x, nlg_int *bad) {
  *bad |= !(fabs(x) <= 0.7853981633974483) ? NLG_BAD_RANGE : 0;
  return nlg_kcos(x, 0.0);
}

NLG_INLINE double nlg_atan_l(double x, nlg_int *bad) {
  double a = fabs(x), z;
  nlg_int in = a < 7.378697629483821e19;
  *bad |= !in;
  a = in ? a : 1.0;
  nlg_int b0 = a < 0.4375, b1 = a < 0.6875, b2 = a < 1.1875, b3 = a < 2.4375;
  /* id: -1 below 0.4375, 0 below 0.6875, 1 below 1.1875, 2 below 2.4375, else 3 */
  double num = b1 ? 2.0 * a - 1.0 : b2 ? a - 1.0 : b3 ? a - 1.5 : -1.0;
  double den = b1 ? 2.0 + a : b2 ? a + 1.0 : b3 ? 1.0 + 1.5 * a : a;
  /* the table entries by selects (no gather in the lane loop) */
  double hi = b1 ? nlg_atanhi[0] : b2 ? nlg_atanhi[1] : b3 ? nlg_atanhi[2] : nlg_atanhi[3];
  double lo = b1 ? nlg_atanlo[0] : b2 ? nlg_atanlo[1] : b3 ? nlg_atanlo[2] : nlg_atanlo[3];
  a = b0 ? x : num / den;
  double sa = nlg_atan_s(a);
  double small = a - a * sa;
  z = hi - ((a * sa - lo) - a);
  z = x < 0 ? -z : z;
  return fabs(x) < 7.450580596923828e-09 ? x : b0 ? small : z;
}

NLG_INLINE double nlg_pow_l(double x, double y, nlg_int *bad) {
  nlg_int ok = x >= 2.2250738585072014e-308 && x <= 1.7976931348623157e308 && fabs(y) <= 1e300;
  double z = (ok ? y : 0.0) * nlg_klog(ok ? x : 1.0);
  ok = ok && fabs(z) <= NLG_POW_MAX_EXP;
  *bad |= !ok;
  return nlg_kexp(ok ? z : 0.0);
}

#endif
