/*
 * The yardstick of the single-run benchmark: the C reference of case 1 (tdc_case1.c) with the
 * paper's constants compiled in. The parameters are a static const struct and the entry point
 * is flattened (every call inlined), so gcc folds the parameters into the arithmetic (l2^2 m2,
 * (m1 + m2) l1 g, pow(phi, beta), the branch on the payload time, the substep count...). This
 * is the fastest plain C program of the algorithm; a library that takes its parameters at run
 * time cannot fold them, so the ratio to this program bounds what is left to gain.
 *
 * Same operations in the same order as tdc_case1.c (no -ffast-math), so the numbers are the
 * same bit for bit (the benchmark checks it). Build: gcc -O2 -shared -fPIC tdc_case1_const.c
 * -o libtdc_case1_const.so -lm, from this directory (it includes tdc_case1.c).
 */
#define TDC_API static
#include "tdc_case1.c"

/* Section 4 of the paper: the arm of section 4.1, the ANTSM gains of section 4.2, M_bar = 0.05 I,
 * the disturbance sin(pi t) on both joints. */
static const struct params PAPER = {
    .l1 = 1.0, .l2 = 0.8, .m1 = 1.0, .m2 = 1.0, .g = 9.8,
    .fv = {5.0, 5.0}, .fc = {5.0, 5.0}, .payload = 0.0, .payload_time = 0.0,
    .k = 1.0, .a = 1.2, .rho1 = 2.0, .rho2 = 2.0, .beta = 0.5, .eta = 20.0, .delta = 0.002,
    .kmin = 2.0, .kmax = 10.0, .phi = 0.05,
    .m_bar = {{0.05, 0.0}, {0.0, 0.05}},
    .d_amp = {1.0, 1.0}, .d_omega = {M_PI, M_PI}, .d_phase = {0.0, 0.0},
};

/* Case 1 with ANTSM at 10 RK4 substeps; arguments and result as tdc_case1_run. */
__attribute__((flatten)) int tdc_case1_const_run(int n_samples, const double *ref_in,
                                                 double *log_out)
{
    return tdc_case1_run(&PAPER, n_samples, 10, ref_in, log_out);
}
