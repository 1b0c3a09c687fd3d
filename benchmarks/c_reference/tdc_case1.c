/*
 * Plain C reference of the paper's case 1 with the ANTSM controller (eq. 39, boundary layer),
 * for the benchmark only: the same algorithm as tdcontrol's fused loop, written straight.
 *
 *   - reference: quintic segments through the via points of Table 1, sampled on the grid;
 *   - controller every T = 1 ms: backward-difference velocity and acceleration, TDE
 *     h_hat = tau(k-1) - M_bar ddq(k-1), ANTSM law of eq. (39), adaptive gain of eq. (10);
 *   - plant: the 2-DOF arm (errata in docs/equations.md) with viscous and Coulomb friction and the
 *     disturbance sin(pi t) at every RK4 stage, RK4 at 10 substeps, torque held;
 *   - every signal logged into arrays (q, dq, tau, h, h_hat, K_hat, s), as tdcontrol does.
 *
 * The floating-point expressions are written in the order tdcontrol evaluates them, and the
 * sines and cosines are tdcontrol's own (src/tdcontrol/_trig.py: Cody-Waite reduction and the
 * fdlibm kernels, the same constants and operations), so that the two agree bit for bit (the
 * benchmark and the tests check this); the C library's sin and cos only beyond TRIG_MAX_ARG,
 * as there. Build as a shared library: gcc -O2 -shared -fPIC tdc_case1.c -o libtdc_case1.so
 * -lm (no -ffast-math; the default x86-64 target has no FMA, so no contraction either).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NJ 2
#define N_LOG 7
/* Linkage of the entry point: tdc_case1_const.c includes this file with TDC_API static, so
 * that its flattened entry point can inline the run (an exported symbol cannot be). */
#ifndef TDC_API
#define TDC_API
#endif
enum { LOG_Q, LOG_DQ, LOG_TAU, LOG_H, LOG_H_HAT, LOG_K_HAT, LOG_S };

/* Parameters, read at run time (as the library does: a batch varies them), never folded into
 * the code as compile-time constants. */
struct params {
    double l1, l2, m1, m2, g, fv[NJ], fc[NJ], payload, payload_time; /* arm, section 4.1 */
    double k, a, rho1, rho2, beta, eta, delta, kmin, kmax, phi;       /* ANTSM, section 4.2 */
    double m_bar[NJ][NJ];                                             /* TDE */
    double d_amp[NJ], d_omega[NJ], d_phase[NJ];                       /* disturbance */
};

static inline double sgn(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }
static inline double sig(double x, double p) { return x == 0.0 ? 0.0 : pow(fabs(x), p) * sgn(x); }
static inline double sat(double x) { return x > 1.0 ? 1.0 : (x < -1.0 ? -1.0 : x); }

/* sin and cos of x for |x| <= TRIG_MAX_ARG: tdcontrol._trig.sincos, operation for operation. */
#define TRIG_MAX_ARG 1.0e5
static inline void trig_sincos(double x, double *sin_x, double *cos_x)
{
    const double two_over_pi = 6.36619772367581382433e-01, rint_c = 6755399441055744.0;
    const double p1 = 1.57079632673412561417e+00, p2 = 6.07710050630396597660e-11;
    const double p3 = 2.02226624871116645580e-21, p3t = 8.47842766036889956997e-32;
    const double s1 = -1.66666666666666324348e-01, s2 = 8.33333333332248946124e-03,
                 s3 = -1.98412698298579493134e-04, s4 = 2.75573137070700676789e-06,
                 s5 = -2.50507602534068634195e-08, s6 = 1.58969099521155010221e-10;
    const double c1 = 4.16666666666666019037e-02, c2 = -1.38888888888741095749e-03,
                 c3 = 2.48015872894767294178e-05, c4 = -2.75573143513906633035e-07,
                 c5 = 2.08757232129817482790e-09, c6 = -1.13596475577881948265e-11;
    double n = (x * two_over_pi + rint_c) - rint_c;
    double r1 = x - n * p1, w = n * p2;
    double head = r1 - w;
    double tail = (((r1 - head) - w) - n * p3) - n * p3t;
    double y0 = head + tail, y1 = (head - y0) + tail, z = y0 * y0;
    double rs = s2 + z * (s3 + z * (s4 + z * (s5 + z * s6)));
    double v = z * y0;
    double s = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * s1);
    double rc = z * (c1 + z * (c2 + z * (c3 + z * (c4 + z * (c5 + z * c6)))));
    double ay = fabs(y0);
    double qmid = (ay * 0.25 + 1073741824.0) - 1073741824.0;
    double qx = ay < 0.3 ? 0.0 : (ay > 0.78125 ? 0.28125 : qmid);
    double c = (1.0 - qx) - ((0.5 * z - qx) - (z * rc - y0 * y1));
    double m = n - 4.0 * floor(n * 0.25);
    *sin_x = m == 0.0 ? s : (m == 1.0 ? c : (m == 2.0 ? -s : -c));
    *cos_x = m == 0.0 ? c : (m == 1.0 ? -s : (m == 2.0 ? -c : s));
}

/* tdcontrol._trig.sin: the reduction above, the C library's beyond TRIG_MAX_ARG. */
static inline double trig_sin(double x)
{
    double s, c;
    if (fabs(x) > TRIG_MAX_ARG) return sin(x);
    trig_sincos(x, &s, &c);
    return s;
}

/* tdcontrol._trig.arm_trig: cos q1, cos q2, sin q2 and cos(q1 + q2) by the addition theorem. */
static inline void arm_trig(double q1, double q2, double *c1, double *c2, double *s2,
                            double *c12)
{
    double s1;
    if (fabs(q1) > TRIG_MAX_ARG || fabs(q2) > TRIG_MAX_ARG || fabs(q1 + q2) > TRIG_MAX_ARG) {
        *c1 = cos(q1); *c2 = cos(q2); *s2 = sin(q2); *c12 = cos(q1 + q2);
        return;
    }
    trig_sincos(q1, &s1, c1);
    trig_sincos(q2, s2, c2);
    *c12 = *c1 * *c2 - s1 * *s2;
}

/* tau_d = amp sin(omega t + phase) per joint; one sine when both joints share omega and phase
 * (as tdcontrol does: same argument, same value). */
static void disturbance(const struct params *P, double t, double *td)
{
    double s = trig_sin(P->d_omega[0] * t + P->d_phase[0]);
    td[0] = 0.0 + P->d_amp[0] * s;
    if (P->d_omega[1] != P->d_omega[0] || P->d_phase[1] != P->d_phase[0])
        s = trig_sin(P->d_omega[1] * t + P->d_phase[1]);
    td[1] = 0.0 + P->d_amp[1] * s;
}

/* Forward dynamics of the arm: ddq = M^-1 (tau - tau_d - C dq - G - Fr). Returns 0 if M is
 * not positive definite. */
static int accel(const struct params *P, double t, const double *q, const double *dq,
                 const double *tau, const double *td, double *out)
{
    const double L1 = P->l1, L2 = P->l2, M1 = P->m1, G = P->g;
    double m2 = P->m2;
    if (t >= P->payload_time) m2 += P->payload;
    double c1, c2, s2, c12;
    arm_trig(q[0], q[1], &c1, &c2, &s2, &c12);
    double m00 = L2 * L2 * m2 + 2.0 * L1 * L2 * m2 * c2 + L1 * L1 * (M1 + m2);
    double m01 = L2 * L2 * m2 + L1 * L2 * m2 * c2;
    double m10 = m01;
    double m11 = L2 * L2 * m2;
    double hh = L1 * L2 * m2 * s2;
    double c_1 = -hh * dq[1] * dq[1] - 2.0 * hh * dq[0] * dq[1];
    double c_2 = hh * dq[0] * dq[0];
    double g12 = L2 * m2 * G * c12;
    double b0 = c_1 + (g12 + (M1 + m2) * L1 * G * c1);
    double b1 = c_2 + g12;
    double f0 = P->fv[0] * dq[0] + P->fc[0] * sgn(dq[0]);
    double f1 = P->fv[1] * dq[1] + P->fc[1] * sgn(dq[1]);
    double r0 = tau[0] - td[0] - b0 - f0;
    double r1 = tau[1] - td[1] - b1 - f1;
    double det = m00 * m11 - m01 * m10;
    if (!(det > 0.0)) return 0;
    out[0] = (m11 * r0 - m01 * r1) / det;
    out[1] = (m00 * r1 - m10 * r0) / det;
    return 1;
}

/* Quintic through the via points (0, 3, 7, 11, 15 s; 0, 30, -30, 30, 0 deg), zero velocity
 * and acceleration at each; rows q_d, dq_d, ddq_d of ref (shape (n_samples, 3, NJ)). */
static void sample_reference(int n_samples, double dt, double *ref)
{
    static const double times[5] = {0.0, 3.0, 7.0, 11.0, 15.0};
    static const double deg[5] = {0.0, 30.0, -30.0, 30.0, 0.0};
    double pts[5];
    for (int j = 0; j < 5; j++) pts[j] = deg[j] * (M_PI / 180.0);
    for (int k = 0; k < n_samples; k++) {
        double t = k * dt;
        int idx = 0;
        while (idx < 3 && t >= times[idx + 1]) idx++;
        double span = times[idx + 1] - times[idx];
        double s = (t - times[idx]) / span;
        s = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
        double step = pts[idx + 1] - pts[idx];
        double one_s = 1.0 - s;
        double qd = pts[idx] + step * (s * s * s * (10.0 + s * (-15.0 + 6.0 * s)));
        double dqd = step / span * (30.0 * s * s * one_s * one_s);
        double ddqd = step / (span * span) * (60.0 * s * one_s * (1.0 - 2.0 * s));
        for (int i = 0; i < NJ; i++) {
            ref[(k * 3 + 0) * NJ + i] = qd;
            ref[(k * 3 + 1) * NJ + i] = dqd;
            ref[(k * 3 + 2) * NJ + i] = ddqd;
        }
    }
}

/*
 * One run of case 1 with ANTSM. ref_in: the reference (n_samples, 3, NJ), or NULL to sample it
 * here. log_out: if not NULL, receives the log (N_LOG, n_samples, NJ) and, after it, the
 * tracking error (n_samples, NJ). Returns the number of samples logged (n_samples if the run
 * did not diverge). Allocation, sampling, the loop, logging and the error are all included.
 */
TDC_API int tdc_case1_run(const struct params *P, int n_samples, int substeps, const double *ref_in,
                          double *log_out)
{
    const double dt = 1e-3;
    const double h = dt / substeps;
    size_t plane = (size_t)n_samples * NJ;
    double *logbuf = malloc(sizeof(double) * N_LOG * plane);
    double *err = malloc(sizeof(double) * plane);
    double *ref = malloc(sizeof(double) * 3 * plane);
    for (size_t i = 0; i < N_LOG * plane; i++) logbuf[i] = NAN;
    if (ref_in) memcpy(ref, ref_in, sizeof(double) * 3 * plane);
    else sample_reference(n_samples, dt, ref);

    double q[NJ], dq[NJ], q_prev[NJ], dq_prev[NJ], ddq_f[NJ], k_hat[NJ], tau_prev[NJ];
    double tau[NJ], ddq0[NJ], kq[4][NJ], kv[4][NJ], qs[NJ], dqs[NJ];
    for (int i = 0; i < NJ; i++) {
        q[i] = ref[i];
        dq[i] = 0.0;
        q_prev[i] = q[i];
        dq_prev[i] = 0.0;
        ddq_f[i] = 0.0;
        k_hat[i] = P->kmin;
        tau_prev[i] = 0.0;
    }
    const double alpha = 1.0;
    int done = n_samples;
    for (int k = 0; k < n_samples; k++) {
        double t = k * dt;
        const double *r = ref + (size_t)k * 3 * NJ;
        /* controller: velocity, TDE, law */
        double dq_est[NJ], ddq_d[NJ], h_hat[NJ], v[NJ], s_log[NJ], k_log[NJ];
        for (int i = 0; i < NJ; i++) {
            dq_est[i] = (q[i] - q_prev[i]) / dt;
            double dqp = k == 0 ? dq_est[i] : dq_prev[i];
            double raw = (dq_est[i] - dqp) / dt;
            ddq_f[i] = ddq_f[i] + alpha * (raw - ddq_f[i]);
            ddq_d[i] = ddq_f[i];
        }
        for (int i = 0; i < NJ; i++) {
            double acc = 0.0;
            for (int j = 0; j < NJ; j++) acc += P->m_bar[i][j] * ddq_d[j];
            h_hat[i] = tau_prev[i] - acc;
        }
        for (int i = 0; i < NJ; i++) {
            double e = r[i] - q[i];
            double de = r[NJ + i] - dq_est[i];
            double s = e + P->k * sig(de, P->a);
            double nn = sig(de, 2.0 - P->a) / (P->a * P->k);
            v[i] = r[2 * NJ + i] + nn + P->rho1 * s
                   + P->rho2 * sat(sig(s, P->beta) / pow(P->phi, P->beta));
            v[i] += k_hat[i] * sat(s / P->phi);
            s_log[i] = s;
            k_log[i] = k_hat[i];
            double kn = k_hat[i] + dt * P->eta * sgn(fabs(s) - P->delta);
            k_hat[i] = fmin(fmax(kn, P->kmin), P->kmax);
        }
        for (int i = 0; i < NJ; i++) {
            double acc = 0.0;
            for (int j = 0; j < NJ; j++) acc += P->m_bar[i][j] * v[j];
            tau[i] = acc + h_hat[i];
            tau_prev[i] = tau[i];
            q_prev[i] = q[i];
            dq_prev[i] = dq_est[i];
        }
        double td[NJ], td_mid[NJ];
        disturbance(P, t, td);
        int ok = accel(P, t, q, dq, tau, td, ddq0);
        for (int i = 0; i < NJ; i++) {
            logbuf[(LOG_Q * (size_t)n_samples + k) * NJ + i] = q[i];
            logbuf[(LOG_DQ * (size_t)n_samples + k) * NJ + i] = dq[i];
            logbuf[(LOG_TAU * (size_t)n_samples + k) * NJ + i] = tau[i];
            logbuf[(LOG_S * (size_t)n_samples + k) * NJ + i] = s_log[i];
            logbuf[(LOG_H_HAT * (size_t)n_samples + k) * NJ + i] = h_hat[i];
            logbuf[(LOG_K_HAT * (size_t)n_samples + k) * NJ + i] = k_log[i];
            double acc = 0.0;
            for (int j = 0; j < NJ; j++) acc += P->m_bar[i][j] * ddq0[j];
            logbuf[(LOG_H * (size_t)n_samples + k) * NJ + i] = tau[i] - acc;
        }
        if (!isfinite(tau[0]) || !isfinite(tau[1]) || !ok) { done = k + 1; break; }
        if (k == n_samples - 1) break;
        for (int sub = 0; sub < substeps; sub++) {
            double ts = t + sub * h;
            if (sub == 0) {
                for (int i = 0; i < NJ; i++) kv[0][i] = ddq0[i];
            } else {
                disturbance(P, ts, td);
                ok = accel(P, ts, q, dq, tau, td, kv[0]);
            }
            for (int i = 0; i < NJ; i++) {
                kq[0][i] = dq[i];
                qs[i] = q[i] + 0.5 * h * kq[0][i];
                dqs[i] = dq[i] + 0.5 * h * kv[0][i];
            }
            disturbance(P, ts + 0.5 * h, td_mid);
            ok &= accel(P, ts + 0.5 * h, qs, dqs, tau, td_mid, kv[1]);
            for (int i = 0; i < NJ; i++) {
                kq[1][i] = dqs[i];
                qs[i] = q[i] + 0.5 * h * kq[1][i];
                dqs[i] = dq[i] + 0.5 * h * kv[1][i];
            }
            ok &= accel(P, ts + 0.5 * h, qs, dqs, tau, td_mid, kv[2]);
            for (int i = 0; i < NJ; i++) {
                kq[2][i] = dqs[i];
                qs[i] = q[i] + h * kq[2][i];
                dqs[i] = dq[i] + h * kv[2][i];
            }
            disturbance(P, ts + h, td);
            ok &= accel(P, ts + h, qs, dqs, tau, td, kv[3]);
            for (int i = 0; i < NJ; i++) {
                kq[3][i] = dqs[i];
                q[i] += h / 6.0 * (kq[0][i] + 2.0 * kq[1][i] + 2.0 * kq[2][i] + kq[3][i]);
                dq[i] += h / 6.0 * (kv[0][i] + 2.0 * kv[1][i] + 2.0 * kv[2][i] + kv[3][i]);
            }
        }
        if (!ok || !isfinite(q[0]) || !isfinite(q[1]) || !isfinite(dq[0]) || !isfinite(dq[1])) {
            done = k + 1;
            break;
        }
    }
    for (int k = 0; k < done; k++)
        for (int i = 0; i < NJ; i++)
            err[(size_t)k * NJ + i] = ref[(size_t)k * 3 * NJ + i]
                                      - logbuf[(LOG_Q * (size_t)n_samples + k) * NJ + i];
    if (log_out) {
        memcpy(log_out, logbuf, sizeof(double) * N_LOG * plane);
        memcpy(log_out + N_LOG * plane, err, sizeof(double) * plane);
    }
    free(ref);
    free(err);
    free(logbuf);
    return done;
}
