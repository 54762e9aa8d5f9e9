/* runtime.c: batched entry points over the generated double API (generated/c/twip.h), for the
 * Python package.  Arrays are row-major and contiguous; "stride" flags are 0 (one value shared
 * by every trajectory) or 1 (one value per trajectory).  The structs passed in are mirrored by
 * ctypes.Structure classes in twip_codegen/native.py; twip_rt_layout() lets a test compare them. */
#include <math.h>
#include <pthread.h>
#include <stddef.h>
#include <string.h>
#include "twip.h"
#include "twip_balance.h"
#include "twip_sincos.h"
#if defined(__SSE__) && (defined(__x86_64__) || defined(__i386__))
#include <xmmintrin.h>
#endif

/* Flush subnormal numbers to zero during the batch loop: a state decaying towards zero passes
 * through subnormals, where x86 arithmetic is up to 100x slower, so a long run would cost more
 * per simulated second than a short one.  A subnormal is below 2.2e-308: flushing changes a
 * result by less than that in absolute value.  The caller's floating-point mode is restored
 * afterwards (numpy and Python keep IEEE gradual underflow).  x86 (SSE: MXCSR FTZ and DAZ bits)
 * and AArch64 (FPCR.FZ); elsewhere a no-op. */
typedef struct { unsigned long saved; } fp_mode;

static fp_mode flush_subnormals(void) {
    fp_mode m = {0};
#if defined(__SSE__) && (defined(__x86_64__) || defined(__i386__))
    m.saved = _mm_getcsr();
    _mm_setcsr((unsigned int)m.saved | 0x8040u);        /* FTZ (bit 15) | DAZ (bit 6) */
#elif defined(__aarch64__)
    unsigned long fpcr;
    __asm__ __volatile__("mrs %0, fpcr" : "=r"(fpcr));
    m.saved = fpcr;
    fpcr |= 1ul << 24;                                   /* FZ */
    __asm__ __volatile__("msr fpcr, %0" : : "r"(fpcr));
#endif
    return m;
}

static void restore_fp_mode(fp_mode m) {
#if defined(__SSE__) && (defined(__x86_64__) || defined(__i386__))
    _mm_setcsr((unsigned int)m.saved);
#elif defined(__aarch64__)
    __asm__ __volatile__("msr fpcr, %0" : : "r"(m.saved));
#else
    (void)m;
#endif
}


/* twip_params is TWIP_N_PARAMETER doubles in the order of the manifest. */
typedef char twip_params_is_a_vector[(sizeof(twip_params) == TWIP_N_PARAMETER * sizeof(double)) ? 1 : -1];

/* twip_reference is 8 doubles: x_ref[6], then u_ff[2] (one row of the reference array). */
typedef char twip_reference_is_a_vector[(sizeof(twip_reference) == 8 * sizeof(double)) ? 1 : -1];

static void params_from(const double *p, twip_params *out) { memcpy(out, p, sizeof *out); }

/* The plant a simulation integrates (mirrored by native.PLANT_KINDS). */
enum twip_rt_plant {
    TWIP_RT_PLANT_PHYSICS = 0,         /* the physics model, twip_rk4_step_vector */
    TWIP_RT_PLANT_LINEAR = 1,          /* x_dot = A x + B u + E d, twip_rk4_linear_step */
    TWIP_RT_PLANT_PHYSICS_3D = 2       /* the physics-3d model, twip_rk4_step_3d_vector */
};

/* Everything a batched closed-loop simulation takes (mirrored by native.Simulation). */
typedef struct {
    int n_traj;                        /* trajectories */
    int n_steps;                       /* control periods per trajectory */
    int substeps;                      /* RK4 steps of dt/substeps per period */
    int plant;                         /* enum twip_rt_plant */
    int n_threads;                     /* threads to run the trajectories on (< 1: one) */
    int lanes;                         /* 1: the physics plant TWIP_RT_LANES trajectories at a time
                                          (twip_rk4_step_lanes, vectorised); 0: one at a time */
    double dt;                         /* control period [s] */
    const double *p;                   /* (n_traj or 1, TWIP_N_PARAMETER) robot parameters */
    int p_stride;
    const double *A, *B, *E;           /* (n_traj or 1, 36 / 12 / 18), linear plant only */
    int lin_stride;
    const twip_controller *controller; /* n_traj or 1 */
    int controller_stride;
    const double *x0;                  /* (n_traj, 6) */
    const double *disturbance;         /* (n_traj or 1, n_steps, 3) [N] */
    int disturbance_stride;
    const double *input_offset;        /* (n_traj or 1, n_steps, 2) [V] added after the saturation; NULL: none */
    int input_offset_stride;
    const double *reference;           /* (n_traj or 1, n_steps + 1, 8) x_ref[6], u_ff[2] per sample; NULL: zero */
    int reference_stride;
    const double *noise;               /* (n_traj, n_steps, 6) added to the measured state; NULL: none */
    double *x_out;                     /* (n_traj, n_steps + 1, 6) */
    double *u_out;                     /* (n_traj, n_steps + 1, 2) the controller's voltages */
    double *sigma_out;                 /* (n_traj, n_steps + 1, 2) */
    int *status_out;                   /* (n_traj) OR of the controller's statuses */
    int *fell_step;                    /* (n_traj) period index of a fall, -1 if none */
    int record;                        /* the one-at-a-time path stores every record-th sample (< 2:
                                          every one): x_out, u_out, sigma_out hold n_steps / record + 1
                                          rows; the lane and the sensor paths store every sample */
} twip_rt_simulation;

int twip_rt_n_parameter(void) { return TWIP_N_PARAMETER; }

/* Sizes and offsets of the structs shared with Python, in a fixed order: for which = 0 the
 * simulation struct (size, then the offset of each field in declaration order), 1 the controller
 * (size, kind, u_max, dt, law, then sizeof(law)), 2 the controller state (size, z, started).
 * Returns the number of values written (at most n). */
int twip_rt_layout(int which, long *out, int n) {
    long v[32];
    int k = 0, i;
#define PUT(x) (v[k++] = (long)(x))
    if (which == 0) {
        PUT(sizeof(twip_rt_simulation));
        PUT(offsetof(twip_rt_simulation, n_traj)); PUT(offsetof(twip_rt_simulation, n_steps));
        PUT(offsetof(twip_rt_simulation, substeps)); PUT(offsetof(twip_rt_simulation, plant));
        PUT(offsetof(twip_rt_simulation, n_threads)); PUT(offsetof(twip_rt_simulation, lanes));
        PUT(offsetof(twip_rt_simulation, dt)); PUT(offsetof(twip_rt_simulation, p));
        PUT(offsetof(twip_rt_simulation, p_stride)); PUT(offsetof(twip_rt_simulation, A));
        PUT(offsetof(twip_rt_simulation, B)); PUT(offsetof(twip_rt_simulation, E));
        PUT(offsetof(twip_rt_simulation, lin_stride)); PUT(offsetof(twip_rt_simulation, controller));
        PUT(offsetof(twip_rt_simulation, controller_stride)); PUT(offsetof(twip_rt_simulation, x0));
        PUT(offsetof(twip_rt_simulation, disturbance)); PUT(offsetof(twip_rt_simulation, disturbance_stride));
        PUT(offsetof(twip_rt_simulation, input_offset)); PUT(offsetof(twip_rt_simulation, input_offset_stride));
        PUT(offsetof(twip_rt_simulation, reference)); PUT(offsetof(twip_rt_simulation, reference_stride));
        PUT(offsetof(twip_rt_simulation, noise)); PUT(offsetof(twip_rt_simulation, x_out));
        PUT(offsetof(twip_rt_simulation, u_out)); PUT(offsetof(twip_rt_simulation, sigma_out));
        PUT(offsetof(twip_rt_simulation, status_out)); PUT(offsetof(twip_rt_simulation, fell_step));
        PUT(offsetof(twip_rt_simulation, record));
    } else if (which == 1) {
        twip_controller c;
        PUT(sizeof(twip_controller));
        PUT(offsetof(twip_controller, kind)); PUT(offsetof(twip_controller, u_max));
        PUT(offsetof(twip_controller, dt)); PUT(offsetof(twip_controller, law));
        PUT(sizeof c.law);
    } else if (which == 2) {
        PUT(sizeof(twip_controller_state));
        PUT(offsetof(twip_controller_state, z)); PUT(offsetof(twip_controller_state, started));
    }
#undef PUT
    for (i = 0; i < k && i < n; ++i) out[i] = v[i];
    return k < n ? k : n;
}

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

void twip_rt_dynamics_3d(int n, const double *p, const double *x, const double *u, const double *d,
                         double *xdot) {
    int i;
    twip_params prm;
    for (i = 0; i < n; ++i) {
        params_from(p + TWIP_N_PARAMETER * i, &prm);
        twip_dynamics_3d(&prm, x + 6 * i, u + 2 * i, d + 3 * i, xdot + 6 * i);
    }
}

void twip_rt_jacobian_3d(int n, const double *p, const double *x, const double *u, const double *d,
                         double *dfdx, double *dfdu, double *dfdd) {
    int i;
    twip_params prm;
    for (i = 0; i < n; ++i) {
        params_from(p + TWIP_N_PARAMETER * i, &prm);
        twip_dynamics_jacobian_3d(&prm, x + 6 * i, u + 2 * i, d + 3 * i, (double (*)[6])(dfdx + 36 * i),
                                  (double (*)[2])(dfdu + 12 * i), (double (*)[3])(dfdd + 18 * i));
    }
}

/* Energy [J] of n states x (n, 6), parameters p (n, TWIP_N_PARAMETER): model 0 physics,
 * 2 physics-3d (enum twip_rt_plant). */
void twip_rt_energy(int model, int n, const double *p, const double *x, double *energy) {
    int i;
    twip_params prm;
    for (i = 0; i < n; ++i) {
        params_from(p + TWIP_N_PARAMETER * i, &prm);
        energy[i] = model == TWIP_RT_PLANT_PHYSICS_3D ? twip_energy_3d(&prm, x + 6 * i)
                                                      : twip_energy(&prm, x + 6 * i);
    }
}

void twip_rt_rk4_step(int n, const double *p, const double *x, const double *u, const double *d,
                      double dt, double *x_next) {
    int i;
    for (i = 0; i < n; ++i) {
        twip_rk4_step_vector(p + TWIP_N_PARAMETER * i, x + 6 * i, u + 2 * i, d + 3 * i, dt, x_next + 6 * i);
    }
}

/* twip_sin and twip_cos (twip_sincos.h, the generated double C's sine and cosine) of n values,
 * for tests/test_sincos.py. */
void twip_rt_sincos(int n, const double *x, double *s, double *c) {
    int i;
    for (i = 0; i < n; ++i) {
        s[i] = twip_sin(x[i]);
        c[i] = twip_cos(x[i]);
    }
}

int twip_rt_n_prepared(void) { return TWIP_N_PREPARED; }

/* The robot's derived constants (twip_prepare_vector) as TWIP_N_PREPARED doubles. */
void twip_rt_prepare(const double *p, double *q) {
    twip_prepared prepared;
    twip_prepare_vector(p, &prepared);
    memcpy(q, prepared.c, sizeof prepared.c);
}

static void prepared_from(const double *q, twip_prepared *out) { memcpy(out->c, q, sizeof out->c); }

/* One state, for the calls from Python (Plant.rhs, Plant.jacobian): everything in one block of
 * doubles, so that ctypes converts one argument.  Layout (twip_rt_block_layout, mirrored by
 * native.PlantBlock): the robot's prepared constants (twip_rt_prepare), x (6), u (2), d (3),
 * x_dot (6), df/dx (6x6 row-major), df/du (6x2). */
enum {
    BLOCK_P = 0,
    BLOCK_X = BLOCK_P + TWIP_N_PREPARED,
    BLOCK_U = BLOCK_X + 6,
    BLOCK_D = BLOCK_U + 2,
    BLOCK_XDOT = BLOCK_D + 3,
    BLOCK_DFDX = BLOCK_XDOT + 6,
    BLOCK_DFDU = BLOCK_DFDX + 36,
    BLOCK_SIZE = BLOCK_DFDU + 12
};

int twip_rt_block_layout(long *out, int n) {
    long v[8] = {BLOCK_P, BLOCK_X, BLOCK_U, BLOCK_D, BLOCK_XDOT, BLOCK_DFDX, BLOCK_DFDU, BLOCK_SIZE};
    int i;
    for (i = 0; i < 8 && i < n; ++i) out[i] = v[i];
    return i;
}

void twip_rt_block_dynamics(double *b) {
    twip_prepared q;
    prepared_from(b + BLOCK_P, &q);
    twip_dynamics_prepared(&q, b + BLOCK_X, b + BLOCK_U, b + BLOCK_D, b + BLOCK_XDOT);
}

void twip_rt_block_jacobian(double *b) {
    twip_prepared q;
    prepared_from(b + BLOCK_P, &q);
    twip_dynamics_jacobian_prepared(&q, b + BLOCK_X, b + BLOCK_U, b + BLOCK_D,
                                    (double (*)[6])(b + BLOCK_DFDX), (double (*)[2])(b + BLOCK_DFDU));
}

/* One control call: io = x (6), then u (2) and sigma (2) written; returns the status. */
int twip_rt_control_one(const twip_controller *c, twip_controller_state *s, double *io) {
    return twip_control(c, s, io, io + 6, io + 8);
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

/* twip_rt_linear for n robots, p (n, n_parameter): A (n, 6, 6), B (n, 6, 2), E (n, 6, 3) or NULL
 * (not wanted); one call for the robust design's thousands of robots (smc_design.py). */
void twip_rt_linear_batch(int n, int paper, const double *p, double omega, double *A, double *B, double *E) {
    double scratch[18];
    int i;
    for (i = 0; i < n; ++i) {
        twip_rt_linear(paper, p + (size_t)TWIP_N_PARAMETER * i, omega, A + (size_t)36 * i, B + (size_t)12 * i,
                       E ? E + (size_t)18 * i : scratch);
    }
}

int twip_rt_smc_gains(const double *C, const double *A, const double *B, double *K, double *M) {
    twip_controller c;
    int status = twip_smc_init(&c, C, A, B, 1.0, 1.0, INFINITY);
    if (status == TWIP_OK) {
        memcpy(K, c.law.smc.K, sizeof c.law.smc.K);
        memcpy(M, c.law.smc.M, sizeof c.law.smc.M);
    }
    return status;
}

/* One control call for each of n states x (n, 6), with controller c[i * c_stride] and state
 * s[i] (advanced in place); u, sigma (n, 2); status (n). */
void twip_rt_control(int n, const twip_controller *c, int c_stride, twip_controller_state *s,
                     const double *x, double *u, double *sigma, int *status) {
    int i;
    for (i = 0; i < n; ++i) {
        status[i] = twip_control(c + i * c_stride, s + i, x + 6 * i, u + 2 * i, sigma + 2 * i);
    }
}

/* twip_rt_control with a reference row (x_ref[6], u_ff[2]) per state, ref (n, 8); NULL: zero. */
void twip_rt_control_ref(int n, const twip_controller *c, int c_stride, twip_controller_state *s,
                         const double *x, const double *ref, double *u, double *sigma, int *status) {
    int i;
    for (i = 0; i < n; ++i) {
        status[i] = twip_control_ref(c + i * c_stride, s + i, x + 6 * i,
                                     ref ? (const twip_reference *)(ref + 8 * i) : NULL,
                                     u + 2 * i, sigma + 2 * i);
    }
}

/* One control period of the plant: `substeps` RK4 steps of h with the voltages `applied` and the
 * disturbance `d` held, on the plant kind of `sim` (linear: A, B, E; physics-3d: p; physics: the
 * prepared constants q).  x becomes the state at the period's end. */
static void plant_period(const twip_rt_simulation *sim, const double *A, const double *B, const double *E,
                         const double *p, const twip_prepared *q, double x[6], const double applied[2],
                         const double *d, double h) {
    double next[6];
    int s;
    for (s = 0; s < sim->substeps; ++s) {
        switch (sim->plant) {
        case TWIP_RT_PLANT_LINEAR:
            twip_rk4_linear_step(A, B, E, x, applied, d, h, next);
            break;
        case TWIP_RT_PLANT_PHYSICS_3D:
            twip_rk4_step_3d_vector(p, x, applied, d, h, next);
            break;
        default:
            twip_rk4_step_prepared(q, x, applied, d, h, next);
        }
        memcpy(x, next, sizeof next);
    }
}

/* Closed loop for n_traj trajectories of n_steps control periods of dt seconds each.  Each
 * trajectory has its own controller state, reset at its start.  The controller runs at the start
 * of every period on x + noise, with the sample's reference (x_ref, u_ff; none if NULL); the
 * plant takes `substeps` RK4 steps of dt/substeps with the controller's u plus the period's input offset, and the period's disturbance, held.  A
 * trajectory whose |theta_p| reaches pi/2 has fallen: fell_step gets the period index, and its
 * remaining samples are NaN.  The last u and sigma are the control the final state would get.
 * Samples k = 0, record, 2 record, ... are stored (row k / record); every period is computed
 * and checked for a fall the same way whatever the stride, so the rows equal the full record's.
 * simulate_trajectory runs trajectory i; it reads only its own rows and writes only its own
 * outputs, so trajectories may run in any order on any thread with the same result. */
static void simulate_trajectory(const twip_rt_simulation *sim, int i) {
    const double half_pi = 1.57079632679489661923;
    const int n_steps = sim->n_steps, record = sim->record > 1 ? sim->record : 1;
    const size_t rows = (size_t)(n_steps / record) + 1;
    const double h = sim->dt / sim->substeps;
    int k, j;
    {
        twip_controller_state state;
        const twip_controller *c = sim->controller + i * sim->controller_stride;
        const double *p = sim->p + TWIP_N_PARAMETER * i * sim->p_stride;
        const double *Ai = sim->A ? sim->A + 36 * i * sim->lin_stride : NULL;
        const double *Bi = sim->B ? sim->B + 12 * i * sim->lin_stride : NULL;
        const double *Ei = sim->E ? sim->E + 18 * i * sim->lin_stride : NULL;
        const double *di = sim->disturbance + (size_t)3 * n_steps * i * sim->disturbance_stride;
        const double *oi = sim->input_offset
            ? sim->input_offset + (size_t)2 * n_steps * i * sim->input_offset_stride : NULL;
        const double *ri = sim->reference
            ? sim->reference + (size_t)8 * (n_steps + 1) * i * sim->reference_stride : NULL;
        const double *ni = sim->noise ? sim->noise + (size_t)6 * n_steps * i : NULL;
        double *xi = sim->x_out + 6 * rows * i;
        double *ui = sim->u_out + 2 * rows * i;
        double *si = sim->sigma_out + 2 * rows * i;
        double x[6], u[2], sigma[2];
        int status = TWIP_OK, phase = 0;  /* phase = k % record; the sample's row is `row` */
        size_t row = 0;
        twip_prepared q;                /* the robot's derived constants, once per trajectory */
        twip_prepare_vector(p, &q);
        twip_reset(&state);
        memcpy(x, sim->x0 + 6 * i, sizeof x);
        memcpy(xi, x, sizeof x);
        sim->fell_step[i] = -1;
        for (k = 0; ; ++k) {
            double meas[6], applied[2];
            if (ni) {
                const double *nk = ni + 6 * (k < n_steps ? k : n_steps - 1);
                for (j = 0; j < 6; ++j) meas[j] = x[j] + nk[j];
            } else {
                for (j = 0; j < 6; ++j) meas[j] = x[j] + 0.0;   /* as with noise 0: -0.0 becomes 0.0 */
            }
            status |= twip_control_ref(c, &state, meas, ri ? (const twip_reference *)(ri + 8 * k) : NULL,
                                       u, sigma);
            if (phase == 0) {
                memcpy(ui + 2 * row, u, sizeof u);
                memcpy(si + 2 * row, sigma, sizeof sigma);
            }
            if (k == n_steps) break;
            applied[0] = u[0] + (oi ? oi[2 * k] : 0.0);
            applied[1] = u[1] + (oi ? oi[2 * k + 1] : 0.0);
            plant_period(sim, Ai, Bi, Ei, p, &q, x, applied, di + 3 * k, h);
            if (++phase == record) {      /* sample k + 1 is stored */
                phase = 0;
                memcpy(xi + 6 * ++row, x, sizeof x);
            }
            if (!(fabs(x[2]) < half_pi)) {  /* also catches NaN */
                /* NaN: x after sample k + 1, u and sigma from it on (the rows stored of them) */
                const size_t first_u = phase == 0 ? row : row + 1;
                size_t m;
                sim->fell_step[i] = k + 1;
                for (m = 6 * (row + 1); m < 6 * rows; ++m) xi[m] = NAN;
                for (m = 2 * first_u; m < 2 * rows; ++m) { ui[m] = NAN; si[m] = NAN; }
                break;
            }
        }
        sim->status_out[i] = status;
    }
}

/* The lane path: TWIP_RT_LANES trajectories advance together through twip_rk4_step_lanes
 * (generated/c/twip_lanes.c, structure of arrays, compiled with -O3 -fopenmp-simd -ffp-contract=off
 * so that the lanes run in SIMD registers).  The controller stays scalar per lane.  The kernel
 * calls the same branch-free twip_sin and twip_cos (twip_sincos.h) as the scalar step and makes
 * the same IEEE operations, so each lane's step equals twip_rk4_step_prepared bit for bit, at any
 * vector width (tests/c/check_lanes.c, tests/test_simulate.py).  The kernel always gets all
 * TWIP_RT_LANES lanes (unused ones hold a copy of lane 0, fallen ones an upright state), so that
 * the unused lanes stay finite; a trajectory's numbers depend neither on its place in the batch,
 * the batch's size, the threads, nor on taking this path or the scalar one. */
#define TWIP_RT_LANES 8

typedef void (*lanes_kernel)(int, int, const double *, const double *, const double *, const double *,
                             double, double *);
#if defined(TWIP_RT_LANE_VARIANTS)
/* The same kernel compiled for AVX2 and AVX-512 (native.py renames it on the command line). */
void twip_rk4_step_lanes_avx2(int, int, const double *, const double *, const double *, const double *,
                              double, double *);
void twip_rk4_step_lanes_avx512(int, int, const double *, const double *, const double *, const double *,
                                double, double *);
#endif

static lanes_kernel pick_lanes_kernel(void) {
#if defined(TWIP_RT_LANE_VARIANTS) && defined(__GNUC__) && defined(__x86_64__)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return twip_rk4_step_lanes_avx512;
    if (__builtin_cpu_supports("avx2")) return twip_rk4_step_lanes_avx2;
#endif
    return twip_rk4_step_lanes;
}

int twip_rt_lanes_kernel(void) {       /* which kernel runs: 0 baseline, 2 AVX2, 3 AVX-512 */
    lanes_kernel k = pick_lanes_kernel();
#if defined(TWIP_RT_LANE_VARIANTS)
    if (k == twip_rk4_step_lanes_avx512) return 3;
    if (k == twip_rk4_step_lanes_avx2) return 2;
#endif
    return k == twip_rk4_step_lanes ? 0 : -1;
}

static void simulate_lanes(const twip_rt_simulation *sim, int i0, int nl, lanes_kernel kernel) {
    enum { L = TWIP_RT_LANES };
    const double half_pi = 1.57079632679489661923;
    const int n_steps = sim->n_steps;
    const double h = sim->dt / sim->substeps;
    double q[TWIP_N_PREPARED][L], x[6][L], next[6][L], u[2][L], d[3][L];
    twip_controller_state state[L];
    /* each lane's rows, found once */
    const twip_controller *cl[L];
    const double *dl[L], *ol[L], *nsl[L], *rl[L];
    double *xl[L], *ul[L], *sl[L];
    int alive[L], n_alive = nl, l, j, k, s;
    for (l = 0; l < L; ++l) {
        const int i = i0 + (l < nl ? l : 0);        /* unused lanes: a copy of lane 0 */
        twip_prepared prepared;
        twip_prepare_vector(sim->p + TWIP_N_PARAMETER * i * sim->p_stride, &prepared);
        for (j = 0; j < TWIP_N_PREPARED; ++j) q[j][l] = prepared.c[j];
        for (j = 0; j < 6; ++j) x[j][l] = sim->x0[6 * i + j];
        for (j = 0; j < 2; ++j) u[j][l] = 0.0;
        for (j = 0; j < 3; ++j) d[j][l] = 0.0;
        alive[l] = l < nl;
        twip_reset(&state[l]);
        cl[l] = sim->controller + i * sim->controller_stride;
        dl[l] = sim->disturbance + (size_t)3 * n_steps * i * sim->disturbance_stride;
        ol[l] = sim->input_offset ? sim->input_offset + (size_t)2 * n_steps * i * sim->input_offset_stride : NULL;
        nsl[l] = sim->noise ? sim->noise + (size_t)6 * n_steps * i : NULL;
        rl[l] = sim->reference ? sim->reference + (size_t)8 * (n_steps + 1) * i * sim->reference_stride : NULL;
        xl[l] = sim->x_out + (size_t)6 * (n_steps + 1) * i;
        ul[l] = sim->u_out + (size_t)2 * (n_steps + 1) * i;
        sl[l] = sim->sigma_out + (size_t)2 * (n_steps + 1) * i;
        if (l < nl) {
            memcpy(xl[l], sim->x0 + 6 * i, 6 * sizeof(double));
            sim->status_out[i] = TWIP_OK;
            sim->fell_step[i] = -1;
        }
    }
    for (k = 0; k <= n_steps && n_alive > 0; ++k) {
        for (l = 0; l < nl; ++l) {
            double meas[6];
            if (!alive[l]) continue;
            for (j = 0; j < 6; ++j) {
                meas[j] = x[j][l] + (nsl[l] ? nsl[l][(k < n_steps ? k : n_steps - 1) * 6 + j] : 0.0);
            }
            sim->status_out[i0 + l] |= twip_control_ref(cl[l], &state[l], meas,
                                                        rl[l] ? (const twip_reference *)(rl[l] + 8 * k) : NULL,
                                                        ul[l] + 2 * k, sl[l] + 2 * k);
            if (k == n_steps) continue;
            u[0][l] = ul[l][2 * k] + (ol[l] ? ol[l][2 * k] : 0.0);
            u[1][l] = ul[l][2 * k + 1] + (ol[l] ? ol[l][2 * k + 1] : 0.0);
            for (j = 0; j < 3; ++j) d[j][l] = dl[l][3 * k + j];
        }
        if (k == n_steps) break;
        for (s = 0; s < sim->substeps; ++s) {
            kernel(L, L, &q[0][0], &x[0][0], &u[0][0], &d[0][0], h, &next[0][0]);
            memcpy(x, next, sizeof x);
        }
        for (l = 0; l < L; ++l) {
            double *xi = xl[l];
            if (!alive[l]) {              /* spare or fallen: upright, no input, stays finite */
                for (j = 0; j < 6; ++j) x[j][l] = 0.0;
                u[0][l] = u[1][l] = 0.0;
                d[0][l] = d[1][l] = d[2][l] = 0.0;
                continue;
            }
            for (j = 0; j < 6; ++j) xi[6 * (k + 1) + j] = x[j][l];
            if (!(fabs(x[2][l]) < half_pi)) {  /* also catches NaN */
                sim->fell_step[i0 + l] = k + 1;
                for (j = 6 * (k + 2); j < 6 * (n_steps + 1); ++j) xi[j] = NAN;
                for (j = 2 * (k + 1); j < 2 * (n_steps + 1); ++j) { ul[l][j] = NAN; sl[l][j] = NAN; }
                alive[l] = 0;
                --n_alive;
            }
        }
    }
}

/* Worker threads take trajectories from a shared counter (a fallen trajectory ends early, so a
 * fixed split would leave a thread idle).  The subnormal flush is per thread (MXCSR and FPCR are
 * thread state): each worker sets it and restores it itself. */
typedef struct {
    const twip_rt_simulation *sim;
    int next;                          /* the next trajectory to take (atomic) */
    lanes_kernel kernel;               /* NULL: the scalar path */
} work_queue;

static void *simulate_worker(void *arg) {
    work_queue *q = arg;
    fp_mode mode = flush_subnormals();
    int i;
    if (q->kernel) {
        while ((i = __atomic_fetch_add(&q->next, TWIP_RT_LANES, __ATOMIC_RELAXED)) < q->sim->n_traj) {
            const int left = q->sim->n_traj - i;
            simulate_lanes(q->sim, i, left < TWIP_RT_LANES ? left : TWIP_RT_LANES, q->kernel);
        }
    } else {
        while ((i = __atomic_fetch_add(&q->next, 1, __ATOMIC_RELAXED)) < q->sim->n_traj) {
            simulate_trajectory(q->sim, i);
        }
    }
    restore_fp_mode(mode);
    return NULL;
}

/* Runs the batch on min(n_threads, n_traj) threads (n_threads < 1: one; with lanes, one per
 * TWIP_RT_LANES trajectories at most); the calling thread is one of them.  Returns the number of threads used (fewer if a thread could not be started: the
 * others then take its trajectories, with the same results). */
int twip_rt_simulate(const twip_rt_simulation *sim) {
    enum { MAX_THREADS = 256 };
    pthread_t threads[MAX_THREADS];
    work_queue q = {sim, 0, NULL};
    int n = sim->n_threads < 1 ? 1 : sim->n_threads, started = 0, t, units = sim->n_traj;
    if (sim->lanes && sim->plant == TWIP_RT_PLANT_PHYSICS) {   /* the lane kernel is the physics model's */
        q.kernel = pick_lanes_kernel();
        units = (sim->n_traj + TWIP_RT_LANES - 1) / TWIP_RT_LANES;
    }
    if (n > units) n = units;
    if (n > MAX_THREADS) n = MAX_THREADS;
    for (t = 1; t < n; ++t) {
        if (pthread_create(&threads[started], NULL, simulate_worker, &q) != 0) break;
        ++started;
    }
    simulate_worker(&q);
    for (t = 0; t < started; ++t) pthread_join(threads[t], NULL);
    return started + 1;
}


/* ---- Sensor-level closed loop (twip_codegen/sensors.py) ------------------------------------
 * The controller sees no state: each period the true state is turned into raw readings (the
 * sensor model below), twip_balancer_step (generated/c/twip_balance.c) estimates the state, runs
 * the law and gives whole per cent PWM of the battery, and the plant gets the PWM's volts
 * `delay` periods later (zero before).  Scalar path only (no lanes). */

/* One robot's sensors as they are (mirrored by sensors.SensorModelStruct). */
typedef struct {
    double gyro_scale;        /* [count/(rad/s)] */
    double encoder_scale;     /* [count/rad] of the motor relative to the body */
    double gyro_min, gyro_max;  /* [count] the reading is clamped to this range */
    double battery_mv;        /* [mV] */
    double wheel_radius;      /* [m] the true robot's, for the wheel angles */
    double track_width;       /* [m] */
    int delay;                /* [periods] computation delay, 0..TWIP_RT_MAX_DELAY */
    int has_accel;
} twip_rt_sensor_model;

/* The sensor-level part of a batch (mirrored by sensors.SensorSimStruct). */
typedef struct {
    const twip_rt_sensor_model *model;  /* n_traj or 1 */
    int model_stride;
    const twip_balance_config *config;  /* n_traj or 1 */
    int config_stride;
    const double *gyro_bias;   /* (n_traj, n_steps + 1) [count] offset + drift + white noise per sample */
    const double *accel_noise; /* (n_traj, n_steps + 1) [rad], NULL: none */
    const double *commands;    /* (n_traj or 1, n_steps + 1, 2) speed [m/s], turn rate [rad/s]; NULL: zero */
    int commands_stride;
    double *x_hat_out;         /* (n_traj, n_steps + 1, 6) the estimate */
    int *pwm_out;              /* (n_traj, n_steps + 1, 2) [%] */
} twip_rt_sensor_sim;

#define TWIP_RT_MAX_DELAY 16

/* The readings of state x at sample k (floor for the encoders' whole counts, nearest for the
 * gyro's ADC, clamped to its range). */
void twip_rt_read_sensors(const twip_rt_sensor_model *m, const double x[6], double bias, double accel_noise,
                          twip_sensors *out) {
    const double half = 0.5 * m->track_width;
    const double th_l = (x[0] - half * x[4]) / m->wheel_radius, th_r = (x[0] + half * x[4]) / m->wheel_radius;
    double g = floor(m->gyro_scale * x[3] + bias + 0.5);
    if (g < m->gyro_min) g = m->gyro_min;
    if (g > m->gyro_max) g = m->gyro_max;
    out->gyro = g;
    out->encoder[0] = floor(m->encoder_scale * (th_l - x[2]));
    out->encoder[1] = floor(m->encoder_scale * (th_r - x[2]));
    out->battery = m->battery_mv;
    out->accel_pitch = m->has_accel ? x[2] + accel_noise : 0.0;
}

static void simulate_trajectory_sensors(const twip_rt_simulation *sim, const twip_rt_sensor_sim *ss, int i) {
    const double half_pi = 1.57079632679489661923;
    const int n_steps = sim->n_steps;
    const double h = sim->dt / sim->substeps;
    const twip_rt_sensor_model *m = ss->model + i * ss->model_stride;
    const double *p = sim->p + TWIP_N_PARAMETER * i * sim->p_stride;
    const double *Ai = sim->A ? sim->A + 36 * i * sim->lin_stride : NULL;
    const double *Bi = sim->B ? sim->B + 12 * i * sim->lin_stride : NULL;
    const double *Ei = sim->E ? sim->E + 18 * i * sim->lin_stride : NULL;
    const double *di = sim->disturbance + (size_t)3 * n_steps * i * sim->disturbance_stride;
    const double *oi = sim->input_offset
        ? sim->input_offset + (size_t)2 * n_steps * i * sim->input_offset_stride : NULL;
    const double *bias = ss->gyro_bias + (size_t)(n_steps + 1) * i;
    const double *an = ss->accel_noise ? ss->accel_noise + (size_t)(n_steps + 1) * i : NULL;
    const double *ci = ss->commands ? ss->commands + (size_t)2 * (n_steps + 1) * i * ss->commands_stride : NULL;
    double *xi = sim->x_out + (size_t)6 * (n_steps + 1) * i;
    double *ui = sim->u_out + (size_t)2 * (n_steps + 1) * i;
    double *si = sim->sigma_out + (size_t)2 * (n_steps + 1) * i;
    double *xh = ss->x_hat_out + (size_t)6 * (n_steps + 1) * i;
    int *pw = ss->pwm_out + (size_t)2 * (n_steps + 1) * i;
    double queue[TWIP_RT_MAX_DELAY + 1][2];   /* volts issued, waiting `delay` periods */
    const int delay = m->delay < 0 ? 0 : (m->delay > TWIP_RT_MAX_DELAY ? TWIP_RT_MAX_DELAY : m->delay);
    twip_balancer bal;
    twip_prepared q;
    int k, j;
    twip_prepare_vector(p, &q);
    sim->status_out[i] = twip_balancer_init(&bal, ss->config + i * ss->config_stride,
                                            sim->controller + i * sim->controller_stride);
    memset(queue, 0, sizeof queue);
    memcpy(xi, sim->x0 + 6 * i, 6 * sizeof(double));
    sim->fell_step[i] = -1;
    for (k = 0; k <= n_steps; ++k) {
        double x[6], applied[2];
        twip_sensors sens;
        twip_commands cmd;
        twip_actuators act;
        memcpy(x, xi + 6 * k, sizeof x);
        twip_rt_read_sensors(m, x, bias[k], an ? an[k] : 0.0, &sens);
        cmd.speed = ci ? ci[2 * k] : 0.0;
        cmd.turn_rate = ci ? ci[2 * k + 1] : 0.0;
        sim->status_out[i] |= twip_balancer_step(&bal, &sens, &cmd, &act);
        memcpy(xh + 6 * k, bal.x_hat, 6 * sizeof(double));
        pw[2 * k] = act.pwm[0];
        pw[2 * k + 1] = act.pwm[1];
        ui[2 * k] = act.volts[0];
        ui[2 * k + 1] = act.volts[1];
        si[2 * k] = si[2 * k + 1] = 0.0;
        if (k == n_steps) break;
        queue[k % (delay + 1)][0] = act.volts[0];
        queue[k % (delay + 1)][1] = act.volts[1];
        /* the volts issued at k - delay (zero before the first) */
        for (j = 0; j < 2; ++j) {
            applied[j] = (k >= delay ? queue[(k - delay) % (delay + 1)][j] : 0.0) + (oi ? oi[2 * k + j] : 0.0);
        }
        plant_period(sim, Ai, Bi, Ei, p, &q, x, applied, di + 3 * k, h);
        memcpy(xi + 6 * (k + 1), x, sizeof x);
        if (!(fabs(x[2]) < half_pi)) {  /* also catches NaN */
            sim->fell_step[i] = k + 1;
            for (j = 6 * (k + 2); j < 6 * (n_steps + 1); ++j) { xi[j] = NAN; }
            for (j = 6 * (k + 1); j < 6 * (n_steps + 1); ++j) { xh[j] = NAN; }
            for (j = 2 * (k + 1); j < 2 * (n_steps + 1); ++j) { ui[j] = NAN; si[j] = NAN; pw[j] = 0; }
            break;
        }
    }
}

typedef struct {
    const twip_rt_simulation *sim;
    const twip_rt_sensor_sim *ss;
    int next;
} sensor_queue;

static void *simulate_sensor_worker(void *arg) {
    sensor_queue *q = arg;
    fp_mode mode = flush_subnormals();
    int i;
    while ((i = __atomic_fetch_add(&q->next, 1, __ATOMIC_RELAXED)) < q->sim->n_traj) {
        simulate_trajectory_sensors(q->sim, q->ss, i);
    }
    restore_fp_mode(mode);
    return NULL;
}

/* twip_rt_simulate at the sensor level (sim->noise, sim->reference and sim->lanes are not read).
 * Returns the number of threads used. */
int twip_rt_simulate_sensors(const twip_rt_simulation *sim, const twip_rt_sensor_sim *ss) {
    enum { MAX_THREADS = 256 };
    pthread_t threads[MAX_THREADS];
    sensor_queue q = {sim, ss, 0};
    int n = sim->n_threads < 1 ? 1 : sim->n_threads, started = 0, t;
    if (n > sim->n_traj) n = sim->n_traj;
    if (n > MAX_THREADS) n = MAX_THREADS;
    for (t = 1; t < n; ++t) {
        if (pthread_create(&threads[started], NULL, simulate_sensor_worker, &q) != 0) break;
        ++started;
    }
    simulate_sensor_worker(&q);
    for (t = 0; t < started; ++t) pthread_join(threads[t], NULL);
    return started + 1;
}

/* Sizes and offsets for the ctypes mirrors: which 0 the sensor model, 1 the sensor simulation,
 * 2 the balance config, 3 the balancer (size, z, x_hat). */
int twip_rt_sensor_layout(int which, long *out, int n) {
    long v[40];
    int k = 0, i;
#define PUT(x) (v[k++] = (long)(x))
    if (which == 0) {
        PUT(sizeof(twip_rt_sensor_model)); PUT(offsetof(twip_rt_sensor_model, delay));
        PUT(offsetof(twip_rt_sensor_model, has_accel));
    } else if (which == 1) {
        PUT(sizeof(twip_rt_sensor_sim)); PUT(offsetof(twip_rt_sensor_sim, gyro_bias));
        PUT(offsetof(twip_rt_sensor_sim, pwm_out));
    } else if (which == 2) {
        PUT(sizeof(twip_balance_config)); PUT(offsetof(twip_balance_config, dt));
        PUT(offsetof(twip_balance_config, ref_gain)); PUT(offsetof(twip_balance_config, turn_gain));
    } else if (which == 3) {
        PUT(sizeof(twip_balancer)); PUT(offsetof(twip_balancer, law)); PUT(offsetof(twip_balancer, z));
        PUT(offsetof(twip_balancer, x_hat));
    }
#undef PUT
    for (i = 0; i < k && i < n; ++i) out[i] = v[i];
    return k < n ? k : n;
}

/* One balancer for tests and the CLI: init (returns its status), step. */
int twip_rt_balancer_size(void) { return (int)sizeof(twip_balancer); }
int twip_rt_balancer_init(twip_balancer *b, const twip_balance_config *cfg, const twip_controller *law) {
    return twip_balancer_init(b, cfg, law);
}
int twip_rt_balancer_step(twip_balancer *b, const twip_sensors *s, const twip_commands *c, twip_actuators *a,
                          double *x_hat) {
    int status = twip_balancer_step(b, s, c, a);
    memcpy(x_hat, b->x_hat, sizeof b->x_hat);
    return status;
}
