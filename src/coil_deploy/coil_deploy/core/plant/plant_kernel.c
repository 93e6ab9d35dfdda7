/* Optional compiled kernel of dynamics.py: the same formulas in the same order.
 *
 * Compiled without FMA contraction or fast-math so that every operation rounds as in
 * CPython (which calls the same libm sin/cos/sqrt): results are bitwise equal to the
 * pure-Python path (test_kernel.py checks it). See dynamics.py for the derivation.
 */
#include <math.h>

/* p: q0 x0 y0 l m k d g k_c d_c dl0 k_e delta_max xe ye */
static void derivative(const double *p, const double *x, double tau1, double tau2,
                       double t_c, double m_c, double w, double *out)
{
    double q0 = p[0], x0 = p[1], y0 = p[2], l = p[3], m = p[4], k = p[5], d = p[6];
    double g = p[7], k_c = p[8], d_c = p[9], dl0 = p[10], k_e = p[11], delta_max = p[12];
    double xe = p[13], ye = p[14];
    double q1 = x[0], q2 = x[1], qc = x[2], q1d = x[3], q2d = x[4], qcd = x[5];
    double c1 = cos(q1), s1 = sin(q1), c2 = cos(q2), s2 = sin(q2);
    double lw = l + w;
    double tx = x0 + lw * cos(q0) + l * (c1 + c2);
    double ty = y0 + lw * sin(q0) + l * (s1 + s2);
    double rx = xe - tx, ry = ye - ty;
    double rho = sqrt(rx * rx + ry * ry);
    double ux = rx / rho, uy = ry / rho;
    double vx = -uy, vy = ux;
    double a1 = l * (-s1 * ux + c1 * uy);
    double a2 = l * (-s2 * ux + c2 * uy);
    double b1 = l * (-s1 * vx + c1 * vy);
    double b2 = l * (-s2 * vx + c2 * vy);
    double s = 1.0 - qc / rho;
    double ml2 = m * l * l;
    double c21 = cos(q2 - q1);
    double sn21 = sin(q2 - q1);
    double ss = s * s;
    double M11 = ml2 * (4.0 / 3.0) + m_c * (a1 * a1 + ss * b1 * b1);
    double M12 = 0.5 * ml2 * c21 + m_c * (a1 * a2 + ss * b1 * b2);
    double M22 = ml2 / 3.0 + m_c * (a2 * a2 + ss * b2 * b2);
    double M13 = m_c * a1;
    double M23 = m_c * a2;
    double M33 = m_c;
    double q1d2 = q1d * q1d, q2d2 = q2d * q2d;
    double atx = -l * (c1 * q1d2 + c2 * q2d2);
    double aty = -l * (s1 * q1d2 + s2 * q2d2);
    double ut = a1 * q1d + a2 * q2d;
    double vt = b1 * q1d + b2 * q2d;
    double ua = ux * atx + uy * aty;
    double va = vx * atx + vy * aty;
    double acu = ua - qc * vt * vt / (rho * rho);
    double acv = s * va - 2.0 * vt * (qcd + qc * ut / rho) / rho;
    double h1 = -0.5 * ml2 * sn21 * q2d2 + m_c * (a1 * acu + s * b1 * acv);
    double h2 = 0.5 * ml2 * sn21 * q1d2 + m_c * (a2 * acu + s * b2 * acv);
    double h3 = m_c * acu;
    double mgl = m * g * l;
    double dl = qc - 0.5 * t_c - dl0;
    double delta = rho - delta_max - qc - 0.5 * t_c;
    double fe = delta <= 0.0 ? k_e * delta : 0.0;
    double r1 = tau1 - h1 - k * (2.0 * q1 - q2 - q0) - d * (2.0 * q1d - q2d)
                - 1.5 * mgl * c1 + fe * a1;
    double r2 = tau2 - h2 - k * (q2 - q1) - d * (q2d - q1d) - 0.5 * mgl * c2 + fe * a2;
    double r3 = -h3 - k_c * dl - d_c * qcd + fe;
    double A11 = M22 * M33 - M23 * M23;
    double A12 = M13 * M23 - M12 * M33;
    double A13 = M12 * M23 - M13 * M22;
    double A22 = M11 * M33 - M13 * M13;
    double A23 = M12 * M13 - M11 * M23;
    double A33 = M11 * M22 - M12 * M12;
    double inv_det = 1.0 / (M11 * A11 + M12 * A12 + M13 * A13);
    out[0] = q1d; out[1] = q2d; out[2] = qcd;
    out[3] = (A11 * r1 + A12 * r2 + A13 * r3) * inv_det;
    out[4] = (A12 * r1 + A22 * r2 + A23 * r3) * inv_det;
    out[5] = (A13 * r1 + A23 * r2 + A33 * r3) * inv_det;
}

/* n ticks of Plant.step: RK4, then w += wdot h, t_c += r_t h, m_c += r_m h,
 * injected += tau_in h. q holds (w, t_c, m_c, injected) and is updated in place. */
void plant_steps(const double *p, double *x, double *q, int n, double h, double tau1,
                 double tau2, double wdot, double r_t, double r_m, double tau_in)
{
    double k1[6], k2[6], k3[6], k4[6], xs[6];
    double hh = 0.5 * h, h6 = h / 6.0;
    for (int step = 0; step < n; ++step) {
        double w = q[0], t_c = q[1], m_c = q[2];
        int i;
        derivative(p, x, tau1, tau2, t_c, m_c, w, k1);
        for (i = 0; i < 6; ++i) xs[i] = x[i] + hh * k1[i];
        derivative(p, xs, tau1, tau2, t_c, m_c, w, k2);
        for (i = 0; i < 6; ++i) xs[i] = x[i] + hh * k2[i];
        derivative(p, xs, tau1, tau2, t_c, m_c, w, k3);
        for (i = 0; i < 6; ++i) xs[i] = x[i] + h * k3[i];
        derivative(p, xs, tau1, tau2, t_c, m_c, w, k4);
        for (i = 0; i < 6; ++i)
            x[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        q[0] = w + wdot * h;
        q[1] = t_c + r_t * h;
        q[2] = m_c + r_m * h;
        q[3] = q[3] + tau_in * h;
    }
}

/* plant_steps with one in/out array (fewer ctypes arguments to convert per call):
 * io = (x[6], w, t_c, m_c, injected, h, tau1, tau2, wdot, r_t, r_m, tau_in); x and
 * (w, t_c, m_c, injected) are updated in place. */
void plant_steps_io(const double *p, double *io, int n)
{
    plant_steps(p, io, io + 6, n, io[10], io[11], io[12], io[13], io[14], io[15], io[16]);
}
