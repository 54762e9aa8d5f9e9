/* twip_sincos.h: twip_sin and twip_cos, the one sine and cosine of the generated double C.
 *
 * Why: the scalar RK4 step (twip_cas.c) and the lane kernel (twip_lanes.c, a `#pragma omp simd`
 * loop) must compute the same numbers bit for bit, so that a trajectory's result does not depend
 * on the batch, lane or thread it runs in.  libm's sin/cos and glibc's vector libmvec differ in
 * the last bits, so both paths call these functions instead: static inline, branch-free
 * (quadrant choice by selects, no table, no errno), so that GCC inlines them into the lane loop
 * and vectorises them at any width with the same IEEE operations as the scalar code.  Compile
 * without floating-point contraction (-ffp-contract=off; GCC's default under -std=c99) and
 * without -ffast-math: an FMA or a reassociation in one build and not the other breaks the
 * identity.
 *
 * How (hand-written; the method and the polynomials are fdlibm's, Sun Microsystems 1993, as kept
 * in FreeBSD msun: e_rem_pio2.c, k_sin.c, k_cos.c):
 *  1. n = nearest integer to x * 2/pi (adding and subtracting 1.5 * 2^52 rounds to the nearest),
 *     and the quadrant n mod 4, both as doubles (integer lanes would not vectorise on SSE2).
 *  2. Cody-Waite reduction r = x - n * pi/2 with pi/2 split into 33-bit parts P1, P2, P3 and a
 *     tail P3T (n * P1, n * P2, n * P3 exact for |n| < 2^20); the sum is carried as a
 *     double-double (hi, lo) with TwoSum, so r is good to about 2^-106 relative for
 *     |x| < 2^20 * pi/2 (about 1.6e6 rad).
 *  3. fdlibm's minimax polynomials on [-pi/4, pi/4] with the tail lo: sin error < 2^-58 and cos
 *     error < 2^-58.3 relative to the result (the polynomials alone, fdlibm's bound); the final
 *     rounding adds at most half an ulp.
 *  4. sin(x) and cos(x) are +-sin(r) or +-cos(r) by the quadrant, chosen by selects.
 * Error bound: below 1 ulp for |x| <= 2^20 * pi/2 (about 1.6e6 rad), checked against 50-digit
 * arithmetic (mpmath) by the project's test suite (the plant sees |theta_p| < pi/2 and stage values
 * slightly beyond; the test covers [-8, 8] densely, 1e5 rad randomly, and the doubles nearest to
 * multiples of pi/2).  Beyond 2^20 * pi/2 the reduction loses accuracy (the result stays within
 * [-1, 1]); infinities and NaN give NaN, as libm.
 */
#ifndef TWIP_SINCOS_H
#define TWIP_SINCOS_H

#include <math.h>                                          /* fabs */

/* The maths library's sin and cos instead: with -DTWIP_SINCOS_LIBM (to compare with the former
 * path), and on 32-bit ARM without a double-precision FPU (a Cortex-M4F: doubles in software),
 * where inlining this into every call site costs more than the library (the double export's RK4
 * step: 35163 instructions and 9888 bytes against 27881 and 4944 with newlib's, QEMU icount);
 * the vectorised lanes, for which this header exists, do not run there. */
#if defined(TWIP_SINCOS_LIBM) || (defined(__arm__) && !(defined(__ARM_FP) && (__ARM_FP & 8)))
#include <math.h>
#define twip_sin sin
#define twip_cos cos
#else

/* Always inlined (GCC, clang): twip_sin(a) and twip_cos(a) of one argument then share the
 * reduction and the polynomials (common subexpressions), which keeps the scalar step as fast as
 * with libm's sincos. */
#if defined(__GNUC__)
#define TWIP_SINCOS_INLINE static inline __attribute__((__always_inline__))
#else
#define TWIP_SINCOS_INLINE static inline
#endif

/* r = x - n pi/2 as hi + lo, and n's remainder modulo 4 in -2 .. 2 (as a double). */
TWIP_SINCOS_INLINE void twip_sincos_reduce(double x, double *hi, double *lo, double *quadrant) {
    const double two_over_pi = 6.36619772367581382433e-01;
    const double shifter = 6755399441055744.0;             /* 1.5 * 2^52 */
    const double p1 = 1.57079632673412561417e+00;           /* first 33 bits of pi/2 */
    const double p2 = 6.07710050630396597660e-11;           /* second 33 bits */
    const double p3 = 2.02226624871116645580e-21;           /* third 33 bits */
    const double p3t = 8.47842766036889956997e-32;          /* pi/2 - (p1 + p2 + p3) */
    double n = (x * two_over_pi + shifter) - shifter, q, a, b, s, bb, e, h, hb;
    q = n - 4.0 * ((0.25 * n + shifter) - shifter);        /* -2 .. 2, exact */
    *quadrant = q;
    a = x - n * p1;                                        /* exact */
    b = -(n * p2);                                         /* exact */
    s = a + b;                                             /* TwoSum(a, b) = s + e */
    bb = s - a;
    e = (a - (s - bb)) + (b - bb);
    e = e - n * p3 - n * p3t;
    h = s + e;                                             /* TwoSum(s, e) = h + lo */
    hb = h - s;
    *lo = (s - (h - hb)) + (e - hb);
    *hi = h;
}

/* sin(r) and cos(r) for r = hi + lo, |r| <= pi/4 (fdlibm's __kernel_sin, __kernel_cos). */
TWIP_SINCOS_INLINE double twip_sincos_ksin(double x, double y) {
    const double s1 = -1.66666666666666324348e-01, s2 = 8.33333333332248946124e-03,
                 s3 = -1.98412698298579493134e-04, s4 = 2.75573137070700676789e-06,
                 s5 = -2.50507602534068634195e-08, s6 = 1.58969099521155010221e-10;
    double z = x * x, w = z * z, r = s2 + z * (s3 + z * s4) + z * w * (s5 + z * s6), v = z * x;
    return x - ((z * (0.5 * y - v * r) - y) - v * s1);
}

TWIP_SINCOS_INLINE double twip_sincos_kcos(double x, double y) {
    const double c1 = 4.16666666666666019037e-02, c2 = -1.38888888888741095749e-03,
                 c3 = 2.48015872894767294178e-05, c4 = -2.75573143513906633035e-07,
                 c5 = 2.08757232129817482790e-09, c6 = -1.13596475577881948265e-11;
    double z = x * x, w = z * z, r = z * (c1 + z * (c2 + z * c3)) + w * w * (c4 + z * (c5 + z * c6));
    double hz = 0.5 * z, v = 1.0 - hz;
    return v + (((1.0 - v) - hz) + (z * r - x * y));
}

#if defined(TWIP_SINCOS_SCALAR)
/* The scalar code's shortcut (the generated scalar C defines TWIP_SINCOS_SCALAR; the lane kernels
 * do not: a branch would stop the vectoriser).  Where the nearest multiple of pi/2 is n = 0
 * (|x| <= pi/4 about: the plant's pitch), the reduction above leaves hi = x + 0.0 (x itself, +0
 * for -0), lo = +0 and the quadrant +0 exactly, and the selects pick sin r and cos r: so sin and
 * cos are the kernels of (x + 0.0, 0.0), the same operations on the same values as the branch-free
 * path, bit for bit (checked by the project's tests over the reduction's edges). */
TWIP_SINCOS_INLINE int twip_sincos_n_is_zero(double x) {
    const double two_over_pi = 6.36619772367581382433e-01;
    const double shifter = 6755399441055744.0;             /* 1.5 * 2^52, as twip_sincos_reduce */
    return (x * two_over_pi + shifter) - shifter == 0.0;
}
#endif

/* sin(x), error below 1 ulp for |x| <= 2^20 pi/2. */
TWIP_SINCOS_INLINE double twip_sin(double x) {
    double hi, lo, q, s, c, m;
#if defined(TWIP_SINCOS_SCALAR)
    if (twip_sincos_n_is_zero(x)) return twip_sincos_ksin(x + 0.0, 0.0);
#endif
    twip_sincos_reduce(x, &hi, &lo, &q);
    s = twip_sincos_ksin(hi, lo);
    c = twip_sincos_kcos(hi, lo);
    /* the quadrant 0, 1, 2 (q = +-2), 3 (q = -1): sin r, cos r, -sin r, -cos r */
    m = (fabs(q) == 1.0) ? c : s;
    return ((q < 0.0) | (q == 2.0)) ? -m : m;
}

/* cos(x), error below 1 ulp for |x| <= 2^20 pi/2. */
TWIP_SINCOS_INLINE double twip_cos(double x) {
    double hi, lo, q, s, c, m;
#if defined(TWIP_SINCOS_SCALAR)
    if (twip_sincos_n_is_zero(x)) return twip_sincos_kcos(x + 0.0, 0.0);
#endif
    twip_sincos_reduce(x, &hi, &lo, &q);
    s = twip_sincos_ksin(hi, lo);
    c = twip_sincos_kcos(hi, lo);
    /* the quadrant 0, 1, 2 (q = +-2), 3 (q = -1): cos r, -sin r, -cos r, sin r */
    m = (fabs(q) == 1.0) ? s : c;
    return ((q == 1.0) | (fabs(q) == 2.0)) ? -m : m;
}

#endif /* TWIP_SINCOS_LIBM */
#endif /* TWIP_SINCOS_H */
