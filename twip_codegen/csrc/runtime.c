/* runtime.c: batched entry points over the generated double API (generated/c/twip.h), for the
 * Python package.  Arrays are row-major and contiguous; "stride" flags are 0 (one value shared
 * by every trajectory) or 1 (one value per trajectory). */
#include <math.h>
#include <string.h>
#include "twip.h"

/* twip_params is TWIP_N_PARAMETER doubles in the order of the manifest. */
typedef char twip_params_is_a_vector[(sizeof(twip_params) == TWIP_N_PARAMETER * sizeof(double)) ? 1 : -1];

static void params_from(const double *p, twip_params *out) { memcpy(out, p, sizeof *out); }

int twip_rt_n_parameter(void) { return TWIP_N_PARAMETER; }

void twip_rt_dynamics(int n, const double *p, const double *x, const double *u, const double *d,
                      double *xdot) {
    int i;
    twip_params prm;
    for (i = 0; i < n; ++i) {
        params_from(p + TWIP_N_PARAMETER * i, &prm);
        twip_dynamics(&prm, x + 6 * i, u + 2 * i, d + 3 * i, xdot + 6 * i);
    }
}

void twip_rt_jacobian(int n, const double *p, const double *x, const double *u, const double *d,
                      double *dfdx, double *dfdu) {
    int i;
    twip_params prm;
    for (i = 0; i < n; ++i) {
        params_from(p + TWIP_N_PARAMETER * i, &prm);
        twip_dynamics_jacobian(&prm, x + 6 * i, u + 2 * i, d + 3 * i,
                               (double (*)[6])(dfdx + 36 * i), (double (*)[2])(dfdu + 12 * i));
    }
}

void twip_rt_rk4_step(int n, const double *p, const double *x, const double *u, const double *d,
                      double dt, double *x_next) {
    int i;
    twip_params prm;
    for (i = 0; i < n; ++i) {
        params_from(p + TWIP_N_PARAMETER * i, &prm);
        twip_rk4_step(&prm, x + 6 * i, u + 2 * i, d + 3 * i, dt, x_next + 6 * i);
    }
}

void twip_rt_linear(int paper, const double *p, double omega, double *A, double *B, double *E) {
    twip_params prm;
    params_from(p, &prm);
    if (paper) {
        twip_linear_paper(&prm, omega, (double (*)[6])A, (double (*)[2])B, (double (*)[3])E);
    } else {
        twip_linear_physics(&prm, (double (*)[6])A, (double (*)[2])B, (double (*)[3])E);
    }
}

int twip_rt_smc_gains(const double *C, const double *A, const double *B, double *K, double *M) {
    twip_smc c;
    int status = twip_smc_init(&c, C, A, B, 1.0, 1.0, INFINITY);
    if (status == TWIP_OK) {
        memcpy(K, c.K, sizeof c.K);
        memcpy(M, c.M, sizeof c.M);
    }
    return status;
}

static void load_controller(twip_smc *c, const double *C, const double *K, const double *M,
                            double rho, double delta, double u_max) {
    memcpy(c->C, C, sizeof c->C);
    memcpy(c->K, K, sizeof c->K);
    memcpy(c->M, M, sizeof c->M);
    c->rho = rho; c->delta = delta; c->u_max = u_max;
}

int twip_rt_smc_control(int n, const double *x, const double *C, const double *K, const double *M,
                        double rho, double delta, double u_max, double *u, double *sigma) {
    int i, worst = TWIP_OK;
    twip_smc c;
    load_controller(&c, C, K, M, rho, delta, u_max);
    for (i = 0; i < n; ++i) {
        int s = twip_smc_control(&c, x + 6 * i, u + 2 * i, sigma + 2 * i);
        if (s != TWIP_OK) worst = s;
    }
    return worst;
}

/* Closed loop for n_traj trajectories of n_steps control periods of dt seconds each.  The
 * controller runs at the start of every period on x + noise; the plant takes `substeps` RK4 steps
 * of dt/substeps with u and the period's disturbance held.  A trajectory whose |theta_p| reaches
 * pi/2 has fallen: fell_step gets the period index, and its remaining samples are NaN.
 * Outputs: x_out (n_traj, n_steps+1, 6); u_out, sigma_out (n_traj, n_steps+1, 2), the last entry
 * being the control the final state would get; status_out ORs the controller's statuses. */
void twip_rt_simulate(int n_traj, int n_steps, int substeps, double dt, int linear_plant,
                      const double *p, int p_stride,
                      const double *A, const double *B, const double *E, int lin_stride,
                      const double *C, const double *K, const double *M, const double *rho,
                      const double *delta, const double *u_max, int ctrl_stride,
                      const double *x0, const double *dist, int dist_stride, const double *noise,
                      double *x_out, double *u_out, double *sigma_out, int *status_out,
                      int *fell_step) {
    const double half_pi = 1.57079632679489661923;
    const double h = dt / substeps;
    int i, k, j, s;
    for (i = 0; i < n_traj; ++i) {
        twip_params prm;
        twip_smc c;
        const double *Ai = A ? A + 36 * i * lin_stride : NULL;
        const double *Bi = B ? B + 12 * i * lin_stride : NULL;
        const double *Ei = E ? E + 18 * i * lin_stride : NULL;
        const double *di = dist + (size_t)3 * n_steps * i * dist_stride;
        double *xi = x_out + (size_t)6 * (n_steps + 1) * i;
        double *ui = u_out + (size_t)2 * (n_steps + 1) * i;
        double *si = sigma_out + (size_t)2 * (n_steps + 1) * i;
        int ci = i * ctrl_stride;
        params_from(p + TWIP_N_PARAMETER * i * p_stride, &prm);
        load_controller(&c, C + 12 * ci, K + 12 * ci, M + 4 * ci, rho[ci], delta[ci], u_max[ci]);
        memcpy(xi, x0 + 6 * i, 6 * sizeof(double));
        status_out[i] = TWIP_OK;
        fell_step[i] = -1;
        for (k = 0; k <= n_steps; ++k) {
            double meas[6], x[6], next[6];
            memcpy(x, xi + 6 * k, sizeof x);
            for (j = 0; j < 6; ++j) {
                meas[j] = x[j] + (noise ? noise[((size_t)i * n_steps + (k < n_steps ? k : n_steps - 1)) * 6 + j] : 0.0);
            }
            status_out[i] |= twip_smc_control(&c, meas, ui + 2 * k, si + 2 * k);
            if (k == n_steps) break;
            for (s = 0; s < substeps; ++s) {
                if (linear_plant) {
                    twip_rk4_linear_step(Ai, Bi, Ei, x, ui + 2 * k, di + 3 * k, h, next);
                } else {
                    twip_rk4_step(&prm, x, ui + 2 * k, di + 3 * k, h, next);
                }
                memcpy(x, next, sizeof x);
            }
            memcpy(xi + 6 * (k + 1), x, sizeof x);
            if (!(fabs(x[2]) < half_pi)) {  /* also catches NaN */
                fell_step[i] = k + 1;
                for (j = 6 * (k + 2); j < 6 * (n_steps + 1); ++j) xi[j] = NAN;
                for (j = 2 * (k + 1); j < 2 * (n_steps + 1); ++j) { ui[j] = NAN; si[j] = NAN; }
                break;
            }
        }
    }
}
