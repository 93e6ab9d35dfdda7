/* The compiled control tick: core/loop/fused.py's loop body with the five node steps and
 * the plant, in C, for the in-process run without a sink (studies, make bench).
 *
 * Every formula is the Python one with its operations in the same order (the comments
 * name the Python function mirrored), compiled without FMA contraction or fast-math, with
 * CPython's own hypot() and sum() (pyfloat.h) and its pow() and atan2() corner cases
 * below: the numbers are bitwise the Python path's (test/test_compiled_loop.py).
 *
 * Only the common path is compiled. A tick on which anything else happens (a break, a
 * rule or sensor check failing, an implausible sample, an arithmetic case where Python
 * would raise, a capacity below exceeded) is undone (the state copied at the tick's
 * start is put back) and handed to the Python loop, which computes that tick and the
 * rest of the run: the rare paths have one implementation, the Python one.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "tick_state.h"
#include "pyfloat.h"

#define PI 3.14159265358979323846      /* math.pi (M_PI is not C99) */

void plant_steps(const double *p, double *x, double *q, int n, double h, double tau1,
                 double tau2, double wdot, double r_t, double r_m, double tau_in);

/* why a tick was handed back (compiled.py FAULTS) */
enum { F_NONE, F_BREAK, F_RAISES, F_CAPACITY, F_IMPLAUSIBLE, F_MISSING, F_PYTHON };
enum { T_FBG, T_FLUORO, T_FORCE, T_TIP };
enum { RUN_PAUSED, RUN_ENDED, RUN_HANDED_BACK };
#define TICK_OK 0
#define TICK_ENDED 1
#define TICK_FAULT 2

/* the state of the tick being computed (per thread: ctypes calls run without the GIL) */
static __thread TickState *S;
#define FAIL(code) do { if (!S->fault) S->fault = (code); } while (0)

/* ---- CPython's arithmetic where C's differs: errors instead of inf/nan ---- */
static double div_(double a, double b) { if (b == 0.0) FAIL(F_RAISES); return a / b; }
static double sin_(double x) { if (isinf(x)) FAIL(F_RAISES); return sin(x); }
static double cos_(double x) { if (isinf(x)) FAIL(F_RAISES); return cos(x); }
static double sqrt_(double x) { if (x < 0.0) FAIL(F_RAISES); return sqrt(x); }
static double acos_(double x) { if (fabs(x) > 1.0) FAIL(F_RAISES); return acos(x); }
static double hypot_(double x, double y) { return py_hypot2(x, y, (int)S->python_minor); }
static double sum_(const double *v, int n) { return py_sum(v, n, (int)S->python_minor); }

/* float ** int of CPython (float_pow, Objects/floatobject.c) for exponents 2, 3, 4 */
static double pow_(double x, int e)
{
    double iw = (double)e, ix;
    int odd = e % 2, negate = 0;
    if (isnan(x)) return x;
    if (isinf(x)) return odd ? x : fabs(x);
    if (x == 0.0) return odd ? x : 0.0;
    if (x < 0.0) { x = -x; negate = odd; }
    if (x == 1.0) ix = 1.0;
    else {
        ix = pow(x, iw);
        if (isinf(ix)) FAIL(F_RAISES);          /* OverflowError */
    }
    return negate ? -ix : ix;
}

/* m_atan2 of Modules/mathmodule.c */
static double atan2_(double y, double x)
{
    if (isnan(x) || isnan(y)) return NAN;
    if (isinf(y)) {
        if (isinf(x)) return copysign(copysign(1., x) == 1. ? 0.25 * PI : 0.75 * PI, y);
        return copysign(0.5 * PI, y);
    }
    if (isinf(x) || y == 0.) return copysign(copysign(1., x) == 1. ? 0. : PI, y);
    return atan2(y, x);
}

/* Python's max(a, b) and min(a, b): the first unless the second compares greater/less */
static double pmax(double a, double b) { return b > a ? b : a; }
static double pmin(double a, double b) { return b < a ? b : a; }
static int finite2(const double *v) { return isfinite(v[0]) && isfinite(v[1]); }

/* round(x, 12) of CPython: correctly rounded decimal, read back (both as glibc's) */
static double round12(double x)
{
    char buf[512];
    if (!isfinite(x) || fabs(x) > 1e300) return x;
    snprintf(buf, sizeof buf, "%.12f", x);
    return strtod(buf, NULL);
}

/* ---- model (kinematics.py, joint.py) ---- */
typedef struct { double q1, q2; int reachable, in_range; double cos_argument, distance; } IK;

static void tip_position(const Model *m, double q1, double q2, double w, double *t)
{   /* kinematics.tip_position */
    double lw = m->l + w;
    t[0] = m->x0 + lw * m->cos_q0 + m->l * (cos_(q1) + cos_(q2));
    t[1] = m->y0 + lw * m->sin_q0 + m->l * (sin_(q1) + sin_(q2));
}

static void target_tip(const Model *m, double f_star, double t_c, double *x)
{   /* joint.target_tip (Eqs. 3-8, 3-9) */
    double dL = f_star * (div_(1.0, m->k_e) + div_(1.0, m->k_c));
    double reach = dL + t_c + m->dl0 + m->delta_max;
    x[0] = m->xe - reach * m->npx;
    x[1] = m->ye - reach * m->npy;
}

static IK inverse_kinematics(const Model *m, double x, double y, double w)
{   /* kinematics.inverse_kinematics (Eq. 3-12, errata 10) */
    IK r;
    double c0 = m->cos_q0, s0 = m->sin_q0, l = m->l;
    double dx = x - m->x0 - (l + w) * c0;
    double dy = y - m->y0 - (l + w) * s0;
    double arg = div_(dx * dx + dy * dy, 2.0 * l * l) - 1.0;
    double d = (x - m->x0) * s0 - (y - m->y0) * c0;
    double reach = hypot_(dx, dy);
    double dq, q1, q2, b1, b2, tol = 1e-7;
    int in_range;
    r.distance = pmax(0.0, reach - 2.0 * l);
    r.reachable = -1.0 <= arg && arg <= 1.0;
    dq = acos_(pmin(1.0, pmax(-1.0, arg)));
    if (d > 0.0) dq = -dq;
    q1 = atan2_(dy, dx) - 0.5 * dq;
    q2 = q1 + dq;
    b1 = q1 - m->q0;
    if (b1 > PI || b1 <= -PI) b1 = atan2_(sin_(b1), cos_(b1));
    b2 = q2 - q1;
    in_range = -tol <= b1 && b1 <= m->q_max + tol && -tol <= b2 && b2 <= m->q_max + tol;
    r.q1 = m->q0 + b1;
    r.q2 = m->q0 + b1 + b2;
    r.in_range = r.reachable && in_range;
    r.cos_argument = arg;
    return r;
}

static int in_convex(const Region *g, double x, double y)
{   /* constraints.in_convex */
    for (int i = 0; i < g->n_edges; ++i) {
        const double *e = g->edges[i];
        if (e[4] * (e[2] * (y - e[1]) - e[3] * (x - e[0])) < 0.0) return 0;
    }
    return 1;
}

/* ---- growth (rate.CoilGrowth.set_rate with its ratio) ---- */
static double ratio_at(const Growth *g, const double *table, double injected)
{   /* sin(phi) at the injected length: the constant, or GrowthRatio.__call__ */
    double index;
    if (g->n_table == 0) return g->ratio;
    if (!isfinite(injected)) { FAIL(F_RAISES); return 0.0; }
    if (injected > g->warn_above && !g->warned) { FAIL(F_PYTHON); return 0.0; }   /* logs */
    index = floor(div_(injected, g->delta_l) + g->boundary_slack);
    return table[index < 0.0 ? 0 : index > (double)(g->n_table - 1) ? g->n_table - 1
                                                                    : (int64_t)index];
}

static void set_rate(Growth *g, const double *table, double tau_in)
{   /* CoilGrowth.set_rate (Eqs. A-5, 2-35) */
    g->r_t = ratio_at(g, table, g->injected) * tau_in;
    g->r_m = g->rho_c * tau_in;
    g->tau_in = tau_in; g->has_tau_in = 1;
}

/* ---- joint controller (JointController.update, unbroken) ---- */
static void joint_update(TickState *s, double q1, double q2, double w, double t_c)
{
    const Model *m = &s->jm;
    double target[2], qs1, qs2, tau1, tau2, lw, tx, ty, rx, ry, rho, dL, ux, uy, fe, l;
    IK ik;
    target_tip(m, s->j_f_star, t_c, target);
    ik = inverse_kinematics(m, target[0], target[1], w);
    qs1 = ik.q1; qs2 = ik.q2;
    /* _q_free (Eq. 3-15, errata 1) with dynamics.gravity_torque */
    tau1 = m->k * (2.0 * qs1 - qs2 - m->q0) + 1.5 * m->mgl * cos_(qs1);
    tau2 = m->k * (qs2 - qs1) + 0.5 * m->mgl * cos_(qs2);
    /* joint.compression (errata 11) */
    l = m->l;
    lw = l + w;
    tx = m->x0 + lw * m->cos_q0 + l * (cos_(q1) + cos_(q2));
    ty = m->y0 + lw * m->sin_q0 + l * (sin_(q1) + sin_(q2));
    rx = m->xe - tx; ry = m->ye - ty;
    rho = hypot_(rx, ry);
    dL = rho - (t_c + m->dl0 + m->delta_max);
    ux = div_(rx, rho); uy = div_(ry, rho);
    fe = dL < 0.0 ? m->k_s * dL : 0.0;
    tau1 -= fe * l * (-sin_(q1) * ux + cos_(q1) * uy);
    tau2 -= fe * l * (-sin_(q2) * ux + cos_(q2) * uy);
    s->jc_tau[0] = tau1; s->jc_tau[1] = tau2;
    s->jc_target[0] = target[0]; s->jc_target[1] = target[1];
    s->jc_q_star[0] = qs1; s->jc_q_star[1] = qs2;
    s->jc_fe = fe; s->jc_u[0] = ux; s->jc_u[1] = uy;
    s->jc_ik[0] = ik.q1; s->jc_ik[1] = ik.q2; s->jc_ik[2] = ik.reachable;
    s->jc_ik[3] = ik.in_range; s->jc_ik[4] = ik.cos_argument; s->jc_ik[5] = ik.distance;
    s->j_has_command = 1;
}

/* ---- base controller (constraints.delta_w_bisection, BaseController.update) ---- */
static double centre_y(const Region *g, double x, double w)
{   /* FeasibleRegion.centre_y (Eq. 4-10) */
    double xi = x - w * g->c0x, acc = 0.0;
    for (int i = 0; i < g->n_coef; ++i) acc = acc * xi + g->coef[i];
    return acc + w * g->c0y;
}

static double delta_w_bisection(const Region *g, double x, double y, double w, double tol,
                                int64_t *iterations)
{   /* corrected Algorithm 4 (Eqs. 4-15..4-20, errata 19) */
    double c0x = g->c0x, c0y = g->c0y, alpha = 1.0, step = 0.5, e_y;
    double dy0 = centre_y(g, x, w) - y;
    int n = 0;
    *iterations = 0;
    if (fabs(dy0) < tol) return 0.0;
#define ERROR(a) (centre_y(g, x + (a) * dy0 * c0x, w) - (y + (a) * dy0 * c0y))
    e_y = ERROR(alpha);
    while (fabs(e_y) >= tol && n < 60) {
        ++n;
        alpha += step * copysign(1.0, e_y) * copysign(1.0, dy0);
        step *= 0.5;
        e_y = ERROR(alpha);
    }
#undef ERROR
    *iterations = n;
    return alpha * dy0;
}

/* ---- storage watch (storage.py) ---- */
static void fit_weights(const double *times, int n, double *c, double *d, double *tm_out)
{   /* storage.fit_weights (S6) */
    double tau[MAX_WINDOW] = {0}, sq[MAX_WINDOW] = {0}, a00 = (double)n;
    double tm = div_(sum_(times, n), (double)n), s1, s2, s3, s4, det;
    double i00, i01, i02, i10, i11, i12;
    for (int i = 0; i < n; ++i) tau[i] = times[i] - tm;
    s1 = sum_(tau, n);
    for (int i = 0; i < n; ++i) sq[i] = tau[i] * tau[i];
    s2 = sum_(sq, n);
    for (int i = 0; i < n; ++i) sq[i] = pow_(tau[i], 3);
    s3 = sum_(sq, n);
    for (int i = 0; i < n; ++i) sq[i] = pow_(tau[i], 4);
    s4 = sum_(sq, n);
    /* a = ((n, s1, s2), (s1, s2, s3), (s2, s3, s4)) */
    det = (a00 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2));
    i00 = div_(s2 * s4 - s3 * s3, det);
    i01 = div_(-(s1 * s4 - s2 * s3), det);
    i02 = div_(s1 * s3 - s2 * s2, det);
    i10 = div_(-(s1 * s4 - s3 * s2), det);
    i11 = div_(a00 * s4 - s2 * s2, det);
    i12 = div_(-(a00 * s3 - s2 * s1), det);
    for (int i = 0; i < n; ++i) {
        double x = tau[i];
        c[i] = i00 + i01 * x + i02 * x * x;
        d[i] = i10 + i11 * x + i12 * x * x;
    }
    *tm_out = tm;
}

static double dot_sum(const double *a, const double *b, int n)
{   /* sum(map(mul, a, b)) */
    double p[MAX_WINDOW] = {0};
    for (int i = 0; i < n; ++i) p[i] = a[i] * b[i];
    return sum_(p, n);
}

/* StorageMonitor._fit: (t_m, qhat, qhatdot, (C, D, X)) */
static void storage_fit(TickState *s, double *tm, double *qh, double *vh, double *sums)
{
    Storage *st = &s->storage;
    Weights *wc = &s->weights;
    int n = (int)st->smp_n, hit = -1;
    const double *times = st->smp_t;
    double diffs[MAX_WINDOW] = {0}, dt, tol, dmax, dmin, key;
    double cbuf[MAX_WINDOW] = {0}, dbuf[MAX_WINDOW] = {0};
    const double *c = cbuf, *d = dbuf;
    int regular;
    dt = div_(times[n - 1] - times[0], (double)(n - 1));
    tol = 1e-9 * pmax(dt, 1e-9);
    for (int i = 0; i + 1 < n; ++i) diffs[i] = times[i + 1] - times[i];
    dmax = diffs[0]; dmin = diffs[0];
    for (int i = 1; i + 1 < n; ++i) { dmax = pmax(dmax, diffs[i]); dmin = pmin(dmin, diffs[i]); }
    regular = fabs(dmax - dt) <= tol && fabs(dmin - dt) <= tol && !isnan(sum_(diffs, n - 1));
    key = round12(dt);
    if (regular)
        for (int i = 0; i < st->wc_n; ++i)
            if (wc->key_n[i] == n && wc->key_dt[i] == key) { hit = i; break; }
    if (hit >= 0) {
        c = wc->c[hit]; d = wc->d[hit];
        for (int i = 0; i < 3; ++i) sums[i] = wc->sums[hit][i];
        *tm = times[0] + wc->off[hit];
    } else {
        fit_weights(times, n, cbuf, dbuf, tm);
        sums[0] = dot_sum(c, c, n); sums[1] = dot_sum(d, d, n); sums[2] = dot_sum(c, d, n);
        if (regular) {
            int i = (int)st->wc_n;
            if (i >= WEIGHTS) { FAIL(F_CAPACITY); return; }
            wc->key_n[i] = n; wc->key_dt[i] = key;
            memcpy(wc->c[i], cbuf, n * sizeof(double));
            memcpy(wc->d[i], dbuf, n * sizeof(double));
            wc->off[i] = *tm - times[0];
            for (int j = 0; j < 3; ++j) wc->sums[i][j] = sums[j];
            st->wc_n = i + 1;           /* (an undone tick resets the count only) */
        }
    }
    qh[0] = dot_sum(c, st->smp_q1, n); qh[1] = dot_sum(c, st->smp_q2, n);
    vh[0] = dot_sum(d, st->smp_q1, n); vh[1] = dot_sum(d, st->smp_q2, n);
}

static double catheter_storage(const Model *m, const double *q, const double *qd,
                               const double *qs)
{   /* storage.catheter_storage (S2) */
    double k = m->k, ml2 = m->m * m->l * m->l, mgl = m->m * m->g * m->l;
    double m11 = ml2 * 4.0 / 3.0, m12 = 0.5 * ml2 * cos_(q[1] - q[0]), m22 = ml2 / 3.0;
    double kinetic = 0.5 * (m11 * pow_(qd[0], 2) + 2.0 * m12 * qd[0] * qd[1]
                            + m22 * pow_(qd[1], 2));
    double e1 = q[0] - qs[0], e2 = q[1] - qs[1];
    double springs = 0.5 * (2.0 * k * e1 * e1 - 2.0 * k * e1 * e2 + k * e2 * e2);
    double gravity = mgl * (1.5 * (sin_(q[0]) - sin_(qs[0])) + 0.5 * (sin_(q[1]) - sin_(qs[1])));
    double g_star = mgl * (1.5 * cos_(qs[0]) * e1 + 0.5 * cos_(qs[1]) * e2);
    return kinetic + springs + gravity - g_star;
}

static void storage_gradient(const Model *m, const double *q, const double *qd,
                             const double *qs, double *a, double *b)
{   /* storage.storage_gradient, for (S7) */
    double k = m->k, ml2 = m->m * m->l * m->l, mgl = m->m * m->g * m->l;
    double m11 = ml2 * 4.0 / 3.0, m22 = ml2 / 3.0;
    double m12 = 0.5 * ml2 * cos_(q[1] - q[0]), dm12 = 0.5 * ml2 * sin_(q[1] - q[0]);
    double e1 = q[0] - qs[0], e2 = q[1] - qs[1];
    double kin = dm12 * qd[0] * qd[1];
    a[0] = kin + k * (2.0 * e1 - e2) + 1.5 * mgl * (cos_(q[0]) - cos_(qs[0]));
    a[1] = -kin + k * (e2 - e1) + 0.5 * mgl * (cos_(q[1]) - cos_(qs[1]));
    b[0] = m11 * qd[0] + m12 * qd[1];
    b[1] = m12 * qd[0] + m22 * qd[1];
}

static double compression_and_gradient(const Model *m, const double *q, double t_c,
                                       double w, double *g)
{   /* storage.compression_and_gradient: DeltaL(q) and dDeltaL/dq */
    double l = m->l, lw = l + w;
    double c1 = cos_(q[0]), s1 = sin_(q[0]), c2 = cos_(q[1]), s2 = sin_(q[1]);
    double tx = m->x0 + lw * m->cos_q0 + l * (c1 + c2);
    double ty = m->y0 + lw * m->sin_q0 + l * (s1 + s2);
    double rx = m->xe - tx, ry = m->ye - ty, rho = hypot_(rx, ry);
    double ux = div_(rx, rho), uy = div_(ry, rho);
    g[0] = -l * (-s1 * ux + c1 * uy);
    g[1] = -l * (-s2 * ux + c2 * uy);
    return rho - (t_c + m->dl0 + m->delta_max);
}

#define NOISE_SIGMAS 4.5        /* storage.NOISE_SIGMAS */

/* StorageMonitor.update: 0, or 1 where Python words a storage_rise (a break) */
static int storage_update(TickState *s, double t, const double *q, const double *q_star,
                          double t_c, double w)
{
    Storage *st = &s->storage;
    const Model *m = &s->sm;
    int n;
    double tm, qh[2], vh[2], sums[3], gdl[2], dl, compressed, sq, ks, gw[2], v, p_d;
    double sig2, a[2], b[2], sd, ml2, e_two, z, limit, base, zsd, rise;
    int first;
    if (st->has_prev && q[0] == st->prev_q[0] && q[1] == st->prev_q[1] && st->has_q_ref
        && q_star[0] == st->q_ref[0] && q_star[1] == st->q_ref[1])
        return 0;                   /* the same sample held */
    if (st->has_prev && t <= st->prev_t) return 0;
    st->has_prev = 1; st->prev_t = t; st->prev_q[0] = q[0]; st->prev_q[1] = q[1];
    if (st->smp_n == st->window) {  /* deque(maxlen=window) drops the oldest */
        n = (int)st->smp_n - 1;
        memmove(st->smp_t, st->smp_t + 1, n * sizeof(double));
        memmove(st->smp_q1, st->smp_q1 + 1, n * sizeof(double));
        memmove(st->smp_q2, st->smp_q2 + 1, n * sizeof(double));
        memmove(st->smp_tc, st->smp_tc + 1, n * sizeof(double));
        memmove(st->smp_w, st->smp_w + 1, n * sizeof(double));
        st->smp_n = n;
    }
    n = (int)st->smp_n;
    st->smp_t[n] = t; st->smp_q1[n] = q[0]; st->smp_q2[n] = q[1];
    st->smp_tc[n] = t_c; st->smp_w[n] = w;
    st->smp_n = ++n;
    if (!st->has_q_ref || pmax(fabs(q_star[0] - st->q_ref[0]), fabs(q_star[1] - st->q_ref[1]))
        > st->target_tolerance) {   /* a new target: a new watch (_restart) */
        st->has_q_ref = 1; st->q_ref[0] = q_star[0]; st->q_ref[1] = q_star[1];
        st->t_start = t;
        for (int i = 0; i < st->n_kappa; ++i) st->v_min[i] = INFINITY;
        st->injected = 0.0; st->s_max = 0.0; st->has_prev_tm = 0;
    }
    if (n < st->window || div_(sum_(st->smp_t, n), (double)n) < st->t_start - st->delay)
        return 0;
    storage_fit(s, &tm, qh, vh, sums);
    if (s->fault) return 0;
    dl = compression_and_gradient(m, qh, st->smp_tc[n / 2], st->smp_w[n / 2], gdl);
    compressed = pmin(dl, 0.0);
    sq = pow_(compressed, 2);
    ks = m->k_s;
    gw[0] = ks * compressed * gdl[0]; gw[1] = ks * compressed * gdl[1];
    v = catheter_storage(m, qh, vh, st->q_ref);
    st->value = v;
    /* (S9): the worst held law over the samples back to tau_d */
    if (st->gw_n >= GRAD_W) { FAIL(F_CAPACITY); return 0; }
    st->gw_tm[st->gw_n] = tm; st->gw_g[st->gw_n][0] = gw[0]; st->gw_g[st->gw_n][1] = gw[1];
    st->gw_n++;
    {
        int drop = 0;
        while (drop < st->gw_n && st->gw_tm[drop] < tm - st->delay - 1e-12) ++drop;
        if (drop) {
            st->gw_n -= drop;
            memmove(st->gw_tm, st->gw_tm + drop, st->gw_n * sizeof(double));
            memmove(st->gw_g, st->gw_g + drop, st->gw_n * sizeof(st->gw_g[0]));
        }
    }
    p_d = vh[0] * (st->gw_g[0][0] - gw[0]) + vh[1] * (st->gw_g[0][1] - gw[1]);
    for (int i = 1; i < st->gw_n; ++i)
        p_d = pmax(p_d, vh[0] * (st->gw_g[i][0] - gw[0]) + vh[1] * (st->gw_g[i][1] - gw[1]));
    if (tm < st->t_start + st->delay) return 0;
    {
        int had = (int)st->has_prev_tm;
        double prev_tm = st->prev_tm;
        st->has_prev_tm = 1; st->prev_tm = tm;
        if (had && tm > prev_tm) st->injected += pmax(p_d, 0.0) * (tm - prev_tm);
    }
    /* (S7) at both ends of the kappa range */
    sig2 = st->noise * st->noise;
    storage_gradient(m, qh, vh, st->q_ref, a, b);
    sd = 0.0;
    for (int j = 0; j < 2; ++j) {
        double kap = st->kappas[j == 0 ? 0 : st->n_kappa - 1];
        double e1 = a[0] + kap * compressed * gdl[0];
        double e2 = a[1] + kap * compressed * gdl[1];
        double A1 = e1 + e2, B1 = b[0] + b[1], var;
        var = sig2 * (A1 * A1 * sums[0] + 2.0 * A1 * B1 * sums[2] + B1 * B1 * sums[1]
                      + e2 * e2 * sums[0] + 2.0 * e2 * b[1] * sums[2] + b[1] * b[1] * sums[1]);
        sd = pmax(sd, sqrt_(pmax(var, 0.0)));
    }
    ml2 = m->m * m->l * m->l;
    e_two = 0.5 * sig2 * (sums[1] * ml2 * (4.0 / 3.0 + 1.0 * cos_(qh[1] - qh[0]) + 2.0 / 3.0)
                          + 2.0 * m->k * sums[0]);                                  /* (S8) */
    st->s_max = pmax(st->s_max, sq);
    z = NOISE_SIGMAS;
    limit = st->rise_limit + 0.25 * st->dk * st->s_max + z * z * e_two;            /* (S10) */
    base = v - st->injected;
    first = st->v_min[0] == INFINITY;
    zsd = z * sd;
    rise = INFINITY;
    for (int i = 0; i < st->n_kappa; ++i) {
        double vk = base + st->half[i] * sq, u = vk + zsd;
        if (!first) rise = pmin(rise, vk - zsd - st->v_min[i]);
        st->v_min[i] = u < st->v_min[i] ? u : st->v_min[i];
    }
    if (first) { st->rise = -INFINITY; st->limit = limit; return 0; }
    st->rise = rise; st->limit = limit;
    return rise > limit;
}

/* ---- supervisor (Supervisor.check, sensor_checks.SensorStream) ---- */
static void stream_sample(TickState *s, int idx, double stamp, const double *values)
{   /* SensorStream.sample on the common path; anything else: Python's */
    Stream *st = &s->stream[idx];
    int nv = (int)st->n_values;
    if (!st->on) return;
    for (int i = 0; i < st->rec_n; ++i) {           /* a copy of a recent sample */
        if (st->rec_stamp[i] == stamp && st->rec_v[i][0] == values[0]
            && (nv < 2 || st->rec_v[i][1] == values[1])) { FAIL(F_IMPLAUSIBLE); return; }
    }
    /* _plausible */
    if (!(isfinite(stamp) && stamp >= 0.0)) { FAIL(F_BREAK); return; }
    for (int i = 0; i < nv; ++i)
        if (!(isfinite(values[i]) && fabs(values[i]) <= st->bound)) { FAIL(F_BREAK); return; }
    if (st->has_stamp) {
        if (!(stamp > st->stamp) || stamp - st->stamp < st->min_interval) { FAIL(F_BREAK); return; }
        for (int i = 0; i < nv; ++i)
            if (fabs(values[i] - st->values[i]) > st->max_jump) { FAIL(F_BREAK); return; }
    }
    st->has_stamp = 1; st->stamp = stamp;
    for (int i = 0; i < nv; ++i) st->values[i] = values[i];
    if (st->rec_n == RECENT) {                      /* del the oldest key */
        memmove(st->rec_stamp, st->rec_stamp + 1, (RECENT - 1) * sizeof(double));
        memmove(st->rec_v, st->rec_v + 1, (RECENT - 1) * sizeof(st->rec_v[0]));
        memmove(st->rec_count, st->rec_count + 1, (RECENT - 1) * sizeof(int64_t));
        st->rec_n = RECENT - 1;
    }
    st->rec_stamp[st->rec_n] = stamp;
    st->rec_v[st->rec_n][0] = values[0];
    st->rec_v[st->rec_n][1] = nv > 1 ? values[1] : 0.0;
    st->rec_count[st->rec_n] = 0;
    st->rec_n++;
    st->has_arrival = 1; st->arrival = stamp;
}

/* Supervisor.check on (t, bends, w, t_c, force_estimate, commands): 0 where no rule
 * fails; any failure is handed to Python (which words the reason) */
static void supervisor_check(TickState *s, double t, const double *bends, double w,
                             double t_c, double fe, const double *commands, int n_commands)
{
    const Model *m = &s->sm;
    double b1 = bends[0], b2 = bends[1], x[2], q[2], qs[2], tip[2], q1, tol;
    IK ik;
    int ok = isfinite(b1) && isfinite(b2) && isfinite(w) && isfinite(t_c) && isfinite(fe);
    for (int i = 0; i < n_commands; ++i) ok = ok && isfinite(commands[i]);
    if (!ok) { FAIL(F_BREAK); return; }
    target_tip(m, s->s_f_star, t_c, x);
    ik = inverse_kinematics(m, x[0], x[1], w);
    if (!ik.reachable && !s->s_target_was_feasible) {
        if (s->s_break_on_unreachable) { FAIL(F_BREAK); return; }
    } else if (s->s_enforce_region) {
        if (!(ik.in_range && in_convex(&s->sr, x[0], x[1]))) { FAIL(F_BREAK); return; }
        s->s_target_was_feasible = 1;
    }
    if (fabs(fe) > s->s_margin * fabs(s->s_f_max)) { FAIL(F_BREAK); return; }
    if (n_commands == 4) {
        if (!(!(fabs(commands[0]) > s->s_max_torque) && !(fabs(commands[1]) > s->s_max_torque)
              && !(fabs(commands[2]) > s->s_max_speed)
              && 0.0 <= commands[3] && commands[3] <= s->s_max_injection)) {
            FAIL(F_BREAK); return;
        }
    } else if (n_commands != 0) { FAIL(F_MISSING); return; }
    tol = s->s_bend_tolerance;
    if (b1 < -tol || b1 > m->q_max + tol || b2 < -tol || b2 > m->q_max + tol) {
        FAIL(F_BREAK); return;
    }
    q1 = m->q0 + b1;
    tip_position(m, q1, q1 + b2, w, tip);
    if (!in_convex(&s->sr, tip[0], tip[1])) { FAIL(F_BREAK); return; }
    if (s->storage.on && ik.in_range && n_commands == 4) {
        q[0] = q1; q[1] = q1 + b2; qs[0] = ik.q1; qs[1] = ik.q2;
        if (storage_update(s, t, q, qs, t_c, w)) FAIL(F_BREAK);
    }
}

/* ---- plant (physics.Plant, steps.PlantStep) ---- */
static int64_t latest_published(const Sensor *c, int64_t tick)
{   /* SensorSchedule.latest_published; -1: None */
    int64_t s = tick - c->latency;
    if (s < 0) return -1;
    s -= s % c->period;
    if (c->gap0 <= s && s < c->gap1) {
        s = c->gap0 - 1;
        if (s < 0) return -1;
        s -= s % c->period;
    }
    return s;
}

static void publish(TickState *s, const double *noise, int64_t n_noise)
{   /* PlantStep.publish: sense() and, at a control tick, the truth */
    int64_t k = s->tick;
    for (int idx = 0; idx < 2; ++idx) {
        Sensor *c = &s->sensor[idx];
        if (k % c->period == 0 && !(c->gap0 <= k && k < c->gap1)) {    /* takes(k) */
            double v[2];
            int nv = idx == T_FBG ? 2 : 1;
            if (c->pend_n >= PENDING) { FAIL(F_CAPACITY); return; }
            if (idx == T_FBG) { v[0] = s->x[0] - s->pm.q0; v[1] = s->x[1] - s->x[0]; }
            else { v[0] = s->w; v[1] = 0.0; }
            if (c->noisy) {
                for (int i = 0; i < nv; ++i) {
                    if (s->noise_used >= n_noise) { FAIL(F_CAPACITY); return; }
                    v[i] = v[i] + noise[s->noise_used++];
                }
            }
            {
                int64_t slot = (c->pend_head + c->pend_n) % PENDING;
                c->pend_tick[slot] = k; c->pend_v[slot][0] = v[0]; c->pend_v[slot][1] = v[1];
                c->pend_n++;
            }
        }
        if (c->pend_n && c->pend_tick[c->pend_head] + c->latency <= k) {
            int64_t i = s->pub_n, h = c->pend_head;
            if (i >= PUBLISHED) { FAIL(F_CAPACITY); return; }
            s->pub_kpub[i] = k; s->pub_topic[i] = idx; s->pub_stamp[i] = c->pend_tick[h];
            s->pub_v[i][0] = c->pend_v[h][0]; s->pub_v[i][1] = c->pend_v[h][1];
            s->pub_n = i + 1;
            c->pend_head = (h + 1) % PENDING; c->pend_n--;
        }
    }
    if (k % s->P == 0) {            /* dynamics.contact: F_e and the tip */
        const Model *m = &s->pm;
        double tip[2], rx, ry, rho, delta, fe;
        int64_t i = s->pub_n;
        if (i + 2 > PUBLISHED) { FAIL(F_CAPACITY); return; }
        tip_position(m, s->x[0], s->x[1], s->w, tip);
        rx = m->xe - tip[0]; ry = m->ye - tip[1];
        rho = hypot_(rx, ry);
        delta = rho - m->delta_max - s->x[2] - 0.5 * s->pg.t_c;
        fe = delta <= 0.0 ? m->k_e * delta : 0.0;
        s->pub_kpub[i] = k; s->pub_topic[i] = T_FORCE; s->pub_stamp[i] = k;
        s->pub_v[i][0] = fe; s->pub_v[i][1] = div_(rx, rho); s->pub_v[i][2] = div_(ry, rho);
        s->pub_kpub[i + 1] = k; s->pub_topic[i + 1] = T_TIP; s->pub_stamp[i + 1] = k;
        s->pub_v[i + 1][0] = tip[0]; s->pub_v[i + 1][1] = tip[1];
        s->pub_n = i + 2;
    }
}

static int64_t next_event(const TickState *s)
{   /* Plant.next_event */
    int64_t k = s->tick, n = s->P - k % s->P;
    for (int idx = 0; idx < 2; ++idx) {
        const Sensor *c = &s->sensor[idx];
        int64_t m = c->period - k % c->period;
        if (m < n) n = m;
        if (c->pend_n) {
            int64_t due = c->pend_tick[c->pend_head] + c->latency - k;
            if (due > 0 && due < n) n = due;
        }
    }
    return n;
}

static void plant_advance(TickState *s, int64_t n)
{   /* Plant.advance with CoilGrowth.set_rate; then PlantStep.advance's finite check */
    Growth *g = &s->pg;
    double q[4];
    set_rate(g, s->ratio_table[0], s->injection);
    if (s->fault) return;
    q[0] = s->w; q[1] = g->t_c; q[2] = g->m_c; q[3] = g->injected;
    plant_steps(s->kp, s->x, q, (int)n, s->h, s->tau[0], s->tau[1], s->wdot, g->r_t, g->r_m,
                s->injection);
    s->w = q[0]; g->t_c = q[1]; g->m_c = q[2]; g->injected = q[3];
    s->tick += n;
    if (!isfinite(sum_(s->x, 6) + s->w)) FAIL(F_RAISES);    /* FloatingPointError */
}

/* ---- one control tick: fused.run_nodes's loop body ---- */
typedef struct {            /* what a node reads at tick k (fused.py's input dicts) */
    int sensed;             /* both sensor streams published by k */
    double bends[2], w;     /* fbg_samples[kf], fluoro_samples[ko][0] */
    int prev, prev_sensed;  /* k > 0 (outputs of k - P exist); sensors at k - P */
    int has_t_c, has_injection, has_target, has_torque, has_wdot, has_force;
    double t_c, injection, target[2], torque[2], wdot, force;   /* of k - P */
} Inputs;

typedef struct {            /* this tick's outputs (fused.py ``outputs``) */
    double growth[4], injection, tau[2], wdot, delta_w;
    int has_joint, has_delta_w;     /* TIP_TARGET, JOINT_TARGETS, FORCE_ESTIMATE; DELTA_W */
} Outputs;

static void take_published(TickState *s)
{   /* what the plant published since the last control tick */
    for (int64_t i = 0; i < s->pub_n && !s->fault; ++i) {
        int64_t topic = s->pub_topic[i];
        double *v = s->pub_v[i];
        if (topic == T_FBG || topic == T_FLUORO) {
            int64_t slot = s->ring_n[topic] % RING;
            s->ring_stamp[topic][slot] = s->pub_stamp[i];
            s->ring_v[topic][slot][0] = v[0]; s->ring_v[topic][slot][1] = v[1];
            s->ring_n[topic]++;
            if (topic == T_FBG) { s->has_bends = 1; s->bends[0] = v[0]; s->bends[1] = v[1]; }
            /* the supervisor checks every sample on arrival (a break: Python's) */
            stream_sample(s, (int)topic, (double)s->pub_stamp[i] * s->h, v);
        } else if (topic == T_FORCE) {
            s->f_e = v[0];
        } else if (topic == T_TIP) {
            s->tip[0] = v[0]; s->tip[1] = v[1];
        }
    }
    s->pub_n = 0;
}

static const double *ring_sample(const TickState *s, int topic, int64_t stamp)
{   /* fbg_samples[stamp] / fluoro_samples[stamp]: the newest samples are kept */
    for (int64_t i = 0; i < RING && i < s->ring_n[topic]; ++i)
        if (s->ring_stamp[topic][i] == stamp) return s->ring_v[topic][i];
    return NULL;
}

static Inputs inputs_at(TickState *s, int64_t k)
{   /* Schedule.sensors_at(k), the stamps the nodes read, and the outputs of k - P */
    Inputs in;
    int64_t kf = latest_published(&s->sensor[T_FBG], k);
    int64_t ko = latest_published(&s->sensor[T_FLUORO], k);
    memset(&in, 0, sizeof in);
    in.sensed = k >= 0 && kf >= 0 && ko >= 0;
    if (in.sensed) {
        const double *b = ring_sample(s, T_FBG, kf), *w = ring_sample(s, T_FLUORO, ko);
        if (b == NULL || w == NULL) { FAIL(F_MISSING); return in; }
        in.bends[0] = b[0]; in.bends[1] = b[1]; in.w = w[0];
    }
    in.prev = k > 0;
    in.prev_sensed = in.prev && s->prev_sensed;
    if (!in.prev) return in;
    in.has_t_c = s->has_growth; in.t_c = s->out_growth[0];
    in.has_injection = s->has_injection; in.injection = s->out_injection;
    in.has_torque = s->has_torque; in.torque[0] = s->out_torque[0];
    in.torque[1] = s->out_torque[1];
    in.has_wdot = s->has_wdot; in.wdot = s->out_wdot;
    in.has_target = in.prev_sensed && s->has_tip_target;
    in.target[0] = s->out_tip_target[0]; in.target[1] = s->out_tip_target[1];
    in.has_force = in.prev_sensed && s->has_force;
    if (in.has_force)           /* fused._force_magnitude: -|F_e,est| of the wrench */
        in.force = -hypot_(-s->out_force[0] * s->out_force[1],
                           -s->out_force[0] * s->out_force[2]);
    return in;
}

static void growth_step(TickState *s, int64_t k, const Inputs *in, Outputs *out)
{   /* GrowthStep.step: integrate [last, k) with the rate commanded then (Eq. 2-34) */
    Growth *g = &s->eg;
    if (s->has_last_tick && k > s->last_tick) {
        double tau_in = in->has_injection ? in->injection : 0.0, dt;
        if (tau_in == 0.0) tau_in = 0.0;            /* (inputs.get(INJECTION) or 0.0) */
        set_rate(g, s->ratio_table[1], tau_in);
        dt = (double)(k - s->last_tick) * s->h;
        g->t_c += g->r_t * dt;
        g->m_c += g->r_m * dt;
        g->injected += g->tau_in * dt;
    }
    s->has_last_tick = 1; s->last_tick = k;
    out->growth[0] = g->t_c; out->growth[1] = g->m_c;
    out->growth[2] = g->r_t; out->growth[3] = g->r_m;
}

static void joint_step(TickState *s, int64_t k, const Inputs *in, Outputs *out)
{   /* JointStep.step (Eq. 3-18, corrected); without sensors the torque is held */
    double t_c = in->has_t_c ? in->t_c : s->j_t_c0, q1;
    int level;
    out->tau[0] = s->j_last_tau[0]; out->tau[1] = s->j_last_tau[1];
    if (!in->sensed) return;
    if (!(fabs(in->bends[0]) <= PI && fabs(in->bends[1]) <= PI && finite2(in->bends))
        || !(isfinite(in->w) && fabs(in->w) <= 1.0)) {
        FAIL(F_IMPLAUSIBLE); return;                /* Plausible refuses: Python's */
    }
    s->j_has_bends = 1; s->j_bends[0] = in->bends[0]; s->j_bends[1] = in->bends[1];
    s->j_has_w = 1; s->j_w = in->w;
    q1 = s->jm.q0 + in->bends[0];
    joint_update(s, q1, q1 + in->bends[1], in->w, t_c);
    if (finite2(s->jc_tau)) {
        s->j_last_tau[0] = s->jc_tau[0]; s->j_last_tau[1] = s->jc_tau[1];
        level = 0;
    } else level = 2;
    if (!s->jc_ik[2]) level = 2;                    /* target unreachable */
    out->tau[0] = s->j_last_tau[0]; out->tau[1] = s->j_last_tau[1];
    out->has_joint = 1;
    if ((k / s->P) % s->j_diag_every == 0 || level != s->j_last_level) s->j_last_level = level;
}

static void base_step(TickState *s, int64_t k, const Inputs *in, Outputs *out)
{   /* BaseStep.step (Eq. 4-22, corrected); without sensors the base stands still */
    double wdot = 0.0, delta_w = NAN;
    int64_t iterations = 0;
    int has_target = in->has_target;
    out->wdot = 0.0; out->delta_w = NAN; out->has_delta_w = 0;
    if (!in->sensed) return;
    if (!(isfinite(in->w) && fabs(in->w) <= 1.0)) { FAIL(F_IMPLAUSIBLE); return; }
    s->b_has_w = 1; s->b_w = in->w;
    if (has_target && !finite2(in->target)) has_target = 0;     /* no target */
    if (has_target) {                               /* BaseController.update */
        int active = s->b_enabled && (double)k * s->h >= s->b_start_time - 1e-12;
        delta_w = delta_w_bisection(&s->br, in->target[0], in->target[1], in->w,
                                    s->b_tolerance, &iterations);
        wdot = active ? -s->b_beta * tanh(div_(4.0 * delta_w, s->b_epsilon)) : 0.0;
    }
    out->wdot = isfinite(wdot) ? wdot : s->b_last_wdot;
    if (isfinite(wdot)) s->b_last_wdot = out->wdot;
    if (isfinite(delta_w)) { out->has_delta_w = 1; out->delta_w = delta_w; }
    s->b_has_command = 1; s->bc_wdot = wdot; s->bc_delta_w = delta_w;
    s->bc_iterations = iterations;
}

static void supervisor_step(TickState *s, int64_t k, const Inputs *in)
{   /* SupervisorStep.step: the rules on the sensors of k and the outputs of k - P */
    double t = (double)k * s->h, commands[4];
    double t_c = in->has_t_c ? in->t_c : s->s_t_c0, force = 0.0;
    int n = 0;
    if (!in->sensed) return;
    if (in->prev) {                                 /* SupervisorStep.inputs_at */
        if (in->has_torque) { commands[0] = in->torque[0]; commands[1] = in->torque[1]; n = 2; }
        commands[n++] = in->has_wdot ? in->wdot : 0.0;
        commands[n++] = in->has_injection ? in->injection : 0.0;
        force = in->has_force ? in->force : 0.0;
    }
    s->li_has = 1; s->li_t = t; s->li_bends[0] = in->bends[0]; s->li_bends[1] = in->bends[1];
    s->li_w = in->w; s->li_t_c = t_c; s->li_force = force; s->li_n_commands = n;
    for (int i = 0; i < n; ++i) s->li_commands[i] = commands[i];
    for (int idx = 0; idx < 2; ++idx) {             /* Supervisor.stale(t, t) */
        const Stream *st = &s->stream[idx];
        if (st->on && st->has_arrival && t - st->arrival > st->timeout + 1e-9) {
            FAIL(F_BREAK); return;
        }
    }
    supervisor_check(s, t, in->bends, in->w, t_c, force, commands, n);
}

static void trace_row(TickState *s, int64_t k, const Outputs *out, double *row)
{   /* fused.py's trace of tick k: 16 columns (compiled.py TRACE_COLUMNS) */
    int flags = 0;                  /* which pairs are fused.NAN2 */
    row[0] = (double)k * s->h;
    row[1] = s->f_e;
    row[2] = out->has_joint ? s->jc_fe : 0.0;
    row[3] = s->w;
    row[4] = out->wdot;
    row[5] = out->has_delta_w ? out->delta_w : NAN;
    row[6] = s->tip[0]; row[7] = s->tip[1];
    if (out->has_joint) {
        row[8] = s->jc_target[0]; row[9] = s->jc_target[1];
        row[12] = s->jc_q_star[0] - s->jm.q0; row[13] = s->jc_q_star[1] - s->jc_q_star[0];
    } else {
        row[8] = row[9] = row[12] = row[13] = NAN;
        flags |= 2 | 8;
    }
    if (s->has_bends) { row[10] = s->bends[0]; row[11] = s->bends[1]; }
    else { row[10] = row[11] = NAN; flags |= 4; }
    row[14] = s->pg.t_c;
    row[15] = (double)flags;
}

static void keep_outputs(TickState *s, const Inputs *in, const Outputs *out, const double *row)
{   /* published, prev_sensed = outputs, sensed */
    memcpy(s->out_growth, out->growth, sizeof out->growth);
    s->has_growth = s->has_injection = s->has_torque = s->has_wdot = 1;
    s->out_injection = out->injection;
    s->out_torque[0] = out->tau[0]; s->out_torque[1] = out->tau[1];
    s->has_tip_target = s->has_joint_targets = s->has_force = out->has_joint;
    if (out->has_joint) {
        s->out_tip_target[0] = s->jc_target[0]; s->out_tip_target[1] = s->jc_target[1];
        s->out_joint_targets[0] = row[12]; s->out_joint_targets[1] = row[13];
        s->out_force[0] = s->jc_fe; s->out_force[1] = s->jc_u[0]; s->out_force[2] = s->jc_u[1];
    }
    s->out_wdot = out->wdot;
    s->has_delta_w = out->has_delta_w; s->out_delta_w = out->delta_w;
    s->prev_sensed = in->sensed;
}

static int tick(TickState *s, const double *noise, int64_t n_noise, double *trace,
                int64_t trace_cap)
{
    int64_t k;
    Inputs in;
    Outputs out;
    double *row;
    take_published(s);
    if (s->fault) return TICK_FAULT;
    k = s->tick;
    in = inputs_at(s, k);
    if (s->fault) return TICK_FAULT;
    memset(&out, 0, sizeof out);
    /* the node steps in fused.py's order, on the inputs of k */
    out.injection = (s->op_start <= k && k < s->op_stop) ? s->op_rate : 0.0;  /* operator */
    growth_step(s, k, &in, &out);
    joint_step(s, k, &in, &out);
    if (!s->fault) base_step(s, k, &in, &out);
    if (!s->fault) supervisor_step(s, k, &in);
    if (s->fault) return TICK_FAULT;
    if (s->trace_n >= trace_cap) { FAIL(F_CAPACITY); return TICK_FAULT; }
    row = trace + s->trace_n * TRACE_COLS;
    trace_row(s, k, &out, row);
    s->trace_n++;
    keep_outputs(s, &in, &out, row);
    s->last_k = k;
    /* the plant applies tick k's commands and integrates to the next control tick */
    s->tau[0] = out.tau[0]; s->tau[1] = out.tau[1];
    s->wdot = out.wdot; s->injection = out.injection;
    if (s->tick >= s->end_tick) { s->ended = 1; return TICK_ENDED; }
    do {
        plant_advance(s, next_event(s));
        if (!s->fault) publish(s, noise, n_noise);
        if (s->fault) return TICK_FAULT;
    } while (s->tick % s->P != 0);
    return TICK_OK;
}

/* Run control ticks until the run ends (RUN_ENDED), a tick k with k % progress_every == 0
 * is done (RUN_PAUSED: s->last_k), or a tick is handed back to Python (RUN_HANDED_BACK:
 * s is as at that tick's start, s->fault says why). ``snapshot``: room for the state at
 * the start of each tick (the caller's, so that runs in several threads stay apart). */
int run_ticks(TickState *s, TickState *snapshot, const double *noise, int64_t n_noise,
              double *trace, int64_t trace_cap)
{
    S = s;
    for (;;) {
        int code;
        memcpy(snapshot, s, offsetof(TickState, weights));
        s->fault = F_NONE;
        code = tick(s, noise, n_noise, trace, trace_cap);
        if (code == TICK_FAULT) {
            int64_t why = s->fault;
            memcpy(s, snapshot, offsetof(TickState, weights));
            s->fault = why;
            return RUN_HANDED_BACK;
        }
        if (code == TICK_ENDED) return RUN_ENDED;
        if (s->progress_every && s->last_k % s->progress_every == 0) return RUN_PAUSED;
    }
}

int64_t tick_state_size(void) { return (int64_t)sizeof(TickState); }

/* for test/test_compiled_loop.py: the kernel's round(x, 12) */
double tick_round12(double x) { return round12(x); }
