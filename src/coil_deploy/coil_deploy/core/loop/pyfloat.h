/* pyfloat.h -- CPython's float results, bit for bit, for compiled kernels.
 *
 *   py_hypot2(x, y, minor)  == math.hypot(x, y)        on CPython 3.<minor>
 *   py_sum(v, n, minor)     == sum(list_of_n_floats)   on CPython 3.<minor>
 *                              (start=0, every item a Python float; n == 0 gives
 *                              0.0 where sum([]) gives the int 0, which compares equal)
 *
 * Transcribed from the CPython sources:
 *   3.11: Modules/mathmodule.c and Python/bltinmodule.c of 3.11.11+
 *   3.12: the same files of 3.12.5
 *   3.13: the same files of 3.13.0 (vector_norm, dl_* and builtin_sum_impl are
 *         textually identical to 3.12.5)
 * and checked bit for bit (test/test_pyfloat.py) against real 3.10.13, 3.11.7, 3.12.1
 * and 3.13.0 interpreters (x86-64, glibc, GCC 12 builds).
 *
 * minor <= 11 selects the 3.11 algorithms (3.10's are the same), minor >= 12 the
 * 3.12/3.13 ones.  Versions before 3.10 (other hypot code) and after 3.13 are not
 * covered.
 *
 * Build requirement: no FMA contraction and no fast-math, e.g.
 *   cc -O2 -fPIC -shared -ffp-contract=off -fno-fast-math -std=c99 ... -lm
 * CPython itself is compiled for baseline x86-64 (no FMA instructions), so each of
 * its a*b+c expressions rounds twice; -ffp-contract=off makes ours do the same.  The
 * one fused multiply-add CPython does use (3.12+ dl_mul) is an explicit call to C99
 * fma(), and so is ours: glibc's fma() is correctly rounded.
 *
 * CPython 3.12+ has a build macro UNRELIABLE_FMA that swaps that fma() for Dekker's
 * splitting (its configure never sets it; it is for platforms whose libm fma() is
 * broken).  Define PYFLOAT_UNRELIABLE_FMA before including this header to reproduce
 * such a build.  That variant is transcribed but not verified against an interpreter.
 *
 * Only static functions; no Python.h.
 */
#ifndef COIL_DEPLOY_PYFLOAT_H
#define COIL_DEPLOY_PYFLOAT_H

#include <float.h>
#include <math.h>

/* ---- CPython 3.12/3.13 Modules/mathmodule.c: DoubleLength helpers ---------------- */

typedef struct { double hi; double lo; } pyfloat_dl;

/* dl_fast_sum() (3.12, 3.13): Algorithm 1.1 of Ogita-Rump-Oishi, needs |a| >= |b|. */
static pyfloat_dl
pyfloat_dl_fast_sum(double a, double b)
{
    pyfloat_dl r;
    double x = a + b;
    double y = (a - x) + b;
    r.hi = x;
    r.lo = y;
    return r;
}

#ifndef PYFLOAT_UNRELIABLE_FMA

/* dl_mul() (3.12, 3.13), default build (UNRELIABLE_FMA undefined): Algorithm 3.5,
   the error-free product through fma(). */
static pyfloat_dl
pyfloat_dl_mul(double x, double y)
{
    pyfloat_dl r;
    double z = x * y;
    double zz = fma(x, y, -z);
    r.hi = z;
    r.lo = zz;
    return r;
}

#else

/* dl_split() (3.12, 3.13, UNRELIABLE_FMA builds): Dekker (5.5) and (5.6). */
static pyfloat_dl
pyfloat_dl_split(double x)
{
    pyfloat_dl r;
    double t = x * 134217729.0;  /* Veltkamp constant = 2.0 ** 27 + 1 */
    double hi = t - (t - x);
    double lo = x - hi;
    r.hi = hi;
    r.lo = lo;
    return r;
}

/* dl_mul() (3.12, 3.13, UNRELIABLE_FMA builds): Dekker (5.12) and mul12(). */
static pyfloat_dl
pyfloat_dl_mul(double x, double y)
{
    pyfloat_dl r;
    pyfloat_dl xx = pyfloat_dl_split(x);
    pyfloat_dl yy = pyfloat_dl_split(y);
    double p = xx.hi * yy.hi;
    double q = xx.hi * yy.lo + xx.lo * yy.hi;
    double z = p + q;
    double zz = p - z + q + xx.lo * yy.lo;
    r.hi = z;
    r.lo = zz;
    return r;
}

#endif

/* ---- math.hypot --------------------------------------------------------------- */

/* The cases vector_norm() of every version answers before computing (the same code in
   3.11, 3.12 and 3.13): 1 with *out set, or 0. */
static int
pyfloat_norm_trivial(int n, double max, int found_nan, double *out)
{
    if (isinf(max)) {
        *out = max;                     /* inf wins over nan */
        return 1;
    }
    if (found_nan) {
        *out = NAN;
        return 1;
    }
    if (max == 0.0 || n <= 1) {
        *out = max;
        return 1;
    }
    return 0;
}

/* vector_norm() of CPython 3.11 (Modules/mathmodule.c, 3.11.11+; 3.10 has the same):
   Veltkamp-Dekker split squares, Neumaier-style sums in three accumulators, one
   differential correction of the square root; for max_e < -1023 it divides by max
   instead of scaling.  vec[] holds fabs() values, max their largest non-NaN one. */
static double
pyfloat_vector_norm_311(int n, double *vec, double max, int found_nan)
{
    const double T27 = 134217729.0;     /* ldexp(1.0, 27) + 1.0) */
    double x, scale, oldcsum, csum = 1.0, frac1 = 0.0, frac2 = 0.0, frac3 = 0.0;
    double t, hi, lo, h;
    int max_e;
    int i;

    if (pyfloat_norm_trivial(n, max, found_nan, &x)) {
        return x;
    }
    frexp(max, &max_e);
    if (max_e >= -1023) {
        scale = ldexp(1.0, -max_e);
        for (i = 0; i < n; i++) {
            x = vec[i];
            x *= scale;

            t = x * T27;
            hi = t - (t - x);
            lo = x - hi;

            x = hi * hi;
            oldcsum = csum;
            csum += x;
            frac1 += (oldcsum - csum) + x;

            x = 2.0 * hi * lo;
            oldcsum = csum;
            csum += x;
            frac2 += (oldcsum - csum) + x;

            frac3 += lo * lo;
        }
        h = sqrt(csum - 1.0 + (frac1 + frac2 + frac3));

        x = h;
        t = x * T27;
        hi = t - (t - x);
        lo = x - hi;

        x = -hi * hi;
        oldcsum = csum;
        csum += x;
        frac1 += (oldcsum - csum) + x;

        x = -2.0 * hi * lo;
        oldcsum = csum;
        csum += x;
        frac2 += (oldcsum - csum) + x;

        x = -lo * lo;
        oldcsum = csum;
        csum += x;
        frac3 += (oldcsum - csum) + x;

        x = csum - 1.0 + (frac1 + frac2 + frac3);
        return (h + x / (2.0 * h)) / scale;
    }
    /* When max_e < -1023, ldexp(1.0, -max_e) overflows.
       So instead of multiplying by a scale, we just divide by *max*. */
    for (i = 0; i < n; i++) {
        x = vec[i];
        x /= max;
        x = x * x;
        oldcsum = csum;
        csum += x;
        frac1 += (oldcsum - csum) + x;
    }
    return max * sqrt(csum - 1.0 + frac1);
}

/* vector_norm() of CPython 3.12 and 3.13 (Modules/mathmodule.c, 3.12.5 and 3.13.0):
   lossless squares by dl_mul(), dl_fast_sum() into csum, two lossy accumulators, one
   differential correction; subnormal inputs are first scaled up by 1/DBL_MIN. */
static double
pyfloat_vector_norm_312(int n, double *vec, double max, int found_nan)
{
    double x, h, scale, csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    pyfloat_dl pr, sm;
    int max_e;
    int i;

    if (pyfloat_norm_trivial(n, max, found_nan, &x)) {
        return x;
    }
    frexp(max, &max_e);
    if (max_e < -1023) {
        /* When max_e < -1023, ldexp(1.0, -max_e) would overflow. */
        for (i = 0; i < n; i++) {
            vec[i] /= DBL_MIN;          /* convert subnormals to normals */
        }
        return DBL_MIN * pyfloat_vector_norm_312(n, vec, max / DBL_MIN, found_nan);
    }
    scale = ldexp(1.0, -max_e);
    for (i = 0; i < n; i++) {
        x = vec[i];
        x *= scale;                     /* lossless scaling */
        pr = pyfloat_dl_mul(x, x);      /* lossless squaring */
        sm = pyfloat_dl_fast_sum(csum, pr.hi);  /* lossless addition */
        csum = sm.hi;
        frac1 += pr.lo;                 /* lossy addition */
        frac2 += sm.lo;                 /* lossy addition */
    }
    h = sqrt(csum - 1.0 + (frac1 + frac2));
    pr = pyfloat_dl_mul(-h, h);
    sm = pyfloat_dl_fast_sum(csum, pr.hi);
    csum = sm.hi;
    frac1 += pr.lo;
    frac2 += sm.lo;
    x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);                 /* differential correction */
    return h / scale;
}

/* math_hypot() (Modules/mathmodule.c) with two arguments, CPython 3.11 / 3.12 / 3.13:
   coordinates are fabs()'d, found_nan is set by any NaN, max is the largest non-NaN
   coordinate (starting from 0.0), then vector_norm(2, ...).  So hypot(inf, nan) and
   hypot(nan, -inf) are inf, hypot(nan, finite) is nan. */
static double
py_hypot2(double x, double y, int minor)
{
    double vec[2];
    double max = 0.0;
    int found_nan;

    vec[0] = fabs(x);
    vec[1] = fabs(y);
    found_nan = isnan(vec[0]) || isnan(vec[1]);
    if (vec[0] > max) {
        max = vec[0];
    }
    if (vec[1] > max) {
        max = vec[1];
    }
    if (minor >= 12) {
        return pyfloat_vector_norm_312(2, vec, max, found_nan);
    }
    return pyfloat_vector_norm_311(2, vec, max, found_nan);
}

/* ---- builtin sum --------------------------------------------------------------- */

/* builtin_sum_impl() (Python/bltinmodule.c) for start=0 and float items.
   Common to all versions: the int fast path starts at int 0 and meets the first
   float, which goes through PyNumber_Add(0, item), i.e. 0.0 + v[0] (so a lone -0.0
   sums to 0.0); the float fast path then takes the rest.
   CPython 3.11: plain left-to-right f_result += item.
   CPython 3.12 and 3.13: Neumaier compensated summation into c (which starts at 0.0),
   and c is added at the end only when it is nonzero and finite ("avoid losing the
   sign on a negative result, and don't let adding the compensation convert an
   infinite or overflowed sum to a NaN"). */
static double
py_sum(const double *v, int n, int minor)
{
    double f_result, c = 0.0;
    int i;

    if (n <= 0) {
        return 0.0;
    }
    f_result = 0.0 + v[0];              /* PyNumber_Add(int 0, float) */
    if (minor < 12) {
        for (i = 1; i < n; i++) {
            f_result += v[i];
        }
        return f_result;
    }
    for (i = 1; i < n; i++) {
        /* Improved Kahan-Babuska algorithm by Arnold Neumaier */
        double x = v[i];
        double t = f_result + x;
        if (fabs(f_result) >= fabs(x)) {
            c += (f_result - t) + x;
        } else {
            c += (x - t) + f_result;
        }
        f_result = t;
    }
    if (c != 0.0 && isfinite(c)) {      /* `if (c && Py_IS_FINITE(c))` */
        f_result += c;
    }
    return f_result;
}

#endif /* COIL_DEPLOY_PYFLOAT_H */
