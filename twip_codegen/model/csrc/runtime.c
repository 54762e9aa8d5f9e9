/* runtime.c: batched entry points over the generated double API (generated/c/twip.h), for the
 * Python package.  Arrays are row-major and contiguous; "stride" flags are 0 (one value shared
 * by every trajectory) or 1 (one value per trajectory).  The structs passed in are mirrored by
 * ctypes.Structure classes in twip_codegen/model/runtime_types.py; twip_rt_layout() lets a test compare them. */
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
    TWIP_RT_PLANT_PHYSICS = 0,         /* the physics model, twip_rk4_step_prepared */
    TWIP_RT_PLANT_LINEAR = 1,          /* x_dot = A x + B u + E d, twip_rk4_linear_step */
    TWIP_RT_PLANT_PHYSICS_3D = 2       /* the physics-3d model, twip_rk4_step_3d_prepared */
};

/* Everything a batched closed-loop simulation takes (mirrored by native.Simulation). */
typedef struct {
    int n_traj;                        /* trajectories */
    int n_steps;                       /* control periods per trajectory */
    int substeps;                      /* RK4 steps of dt/substeps per period */
    int plant;                         /* enum twip_rt_plant */
    int n_threads;                     /* threads to run the trajectories on (< 1: one) */
    int lanes;                         /* 1: the physics or physics-3d plant TWIP_RT_LANES trajectories
                                          at a time (twip_rk4_step[_3d]_lanes, vectorised); 0: one at a time */
    double dt;                         /* control period [s] */
    const double *p;                   /* (n_traj or 1, TWIP_N_PARAMETER) robot parameters */
    int p_stride;
    const double *A, *B, *E;           /* (n_traj or 1, 36 / 12 / 18), linear plant only */
    int lin_stride;
    const twip_controller *controller; /* n_traj or 1 */
    int controller_stride;
    const double *x0;                  /* (n_traj, 6) */
    const double *disturbance;         /* (n_traj or 1, n_steps, 3) [N]; NULL: zero */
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
    int record;                        /* store every record-th sample (< 2: every one): x_out, u_out,
                                          sigma_out hold n_steps / record + 1 rows (the one-at-a-time and
                                          the lane paths); the sensor paths store every sample */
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

/* ---- The nonlinear plants' entry points -------------------------------------------------------
 * One row per plant kind with generated functions (physics, physics-3d): its calls on the parameter
 * vector p (TWIP_N_PARAMETER doubles, the layout of twip_params) and on its prepared constants q
 * (n_prepared doubles, the layout of twip_prepared / twip_prepared_3d, whose c[] the generated
 * functions read).  The entry points below take the kind once and go through this table; the
 * adapters only map the generated API's types (p is copied into a twip_params, as before). */
#define TWIP_RT_MAX_PREPARED (TWIP_N_PREPARED > TWIP_N_PREPARED_3D ? TWIP_N_PREPARED : TWIP_N_PREPARED_3D)

typedef struct {
    int n_prepared;
    void (*prepare)(const double *p, double *q);
    void (*dynamics)(const double *p, const double *x, const double *u, const double *d, double *xdot);
    /* dfdx (6x6), dfdu (6x2) and, if the kind's Jacobian has it (physics-3d), dfdd (6x3) */
    int (*jacobian)(const double *p, const double *x, const double *u, const double *d, double *dfdx,
                    double *dfdu, double *dfdd);
    void (*rk4)(const double *p, const double *x, const double *u, const double *d, double h, double *x_next);
    double (*energy)(const double *p, const double *x);
    void (*dynamics_q)(const double *q, const double *x, const double *u, const double *d, double *xdot);
    int (*jacobian_q)(const double *q, const double *x, const double *u, const double *d, double *dfdx,
                      double *dfdu, double *dfdd);
    void (*rk4_q)(const double *q, const double *x, const double *u, const double *d, double h, double *x_next);
} plant_functions;

#define Q(q) ((const twip_prepared *)(q))
#define Q3(q) ((const twip_prepared_3d *)(q))
#define M6(a) ((double (*)[6])(a))
#define M2(a) ((double (*)[2])(a))
#define M3(a) ((double (*)[3])(a))

static void prepare_physics(const double *p, double *q) { twip_prepare_vector(p, (twip_prepared *)q); }
static void dynamics_physics(const double *p, const double *x, const double *u, const double *d, double *xdot) {
    twip_params prm;
    params_from(p, &prm);
    twip_dynamics(&prm, x, u, d, xdot);
}
static int jacobian_physics(const double *p, const double *x, const double *u, const double *d, double *dfdx,
                            double *dfdu, double *dfdd) {
    twip_params prm;
    (void)dfdd;
    params_from(p, &prm);
    twip_dynamics_jacobian(&prm, x, u, d, M6(dfdx), M2(dfdu));
    return 2;
}
static void dynamics_q_physics(const double *q, const double *x, const double *u, const double *d, double *xdot) {
    twip_dynamics_prepared(Q(q), x, u, d, xdot);
}
static int jacobian_q_physics(const double *q, const double *x, const double *u, const double *d, double *dfdx,
                              double *dfdu, double *dfdd) {
    (void)dfdd;
    twip_dynamics_jacobian_prepared(Q(q), x, u, d, M6(dfdx), M2(dfdu));
    return 2;
}
static void rk4_q_physics(const double *q, const double *x, const double *u, const double *d, double h, double *next) {
    twip_rk4_step_prepared(Q(q), x, u, d, h, next);
}
static double energy_physics(const double *p, const double *x) {
    twip_params prm;
    params_from(p, &prm);
    return twip_energy(&prm, x);
}

static void prepare_3d(const double *p, double *q) { twip_prepare_3d_vector(p, (twip_prepared_3d *)q); }
static void dynamics_3d(const double *p, const double *x, const double *u, const double *d, double *xdot) {
    twip_params prm;
    params_from(p, &prm);
    twip_dynamics_3d(&prm, x, u, d, xdot);
}
static int jacobian_3d(const double *p, const double *x, const double *u, const double *d, double *dfdx,
                       double *dfdu, double *dfdd) {
    double scratch[18];
    twip_params prm;
    params_from(p, &prm);
    twip_dynamics_jacobian_3d(&prm, x, u, d, M6(dfdx), M2(dfdu), M3(dfdd ? dfdd : scratch));
    return 3;
}
static void dynamics_q_3d(const double *q, const double *x, const double *u, const double *d, double *xdot) {
    twip_dynamics_3d_prepared(Q3(q), x, u, d, xdot);
}
static int jacobian_q_3d(const double *q, const double *x, const double *u, const double *d, double *dfdx,
                         double *dfdu, double *dfdd) {
    double scratch[18];
    twip_dynamics_jacobian_3d_prepared(Q3(q), x, u, d, M6(dfdx), M2(dfdu), M3(dfdd ? dfdd : scratch));
    return 3;
}
static void rk4_q_3d(const double *q, const double *x, const double *u, const double *d, double h, double *next) {
    twip_rk4_step_3d_prepared(Q3(q), x, u, d, h, next);
}
static double energy_3d(const double *p, const double *x) {
    twip_params prm;
    params_from(p, &prm);
    return twip_energy_3d(&prm, x);
}

static const plant_functions PLANTS[] = {
    /* TWIP_RT_PLANT_PHYSICS */
    {TWIP_N_PREPARED, prepare_physics, dynamics_physics, jacobian_physics, twip_rk4_step_vector,
     energy_physics, dynamics_q_physics, jacobian_q_physics, rk4_q_physics},
    /* TWIP_RT_PLANT_LINEAR: no generated functions */
    {0, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL},
    /* TWIP_RT_PLANT_PHYSICS_3D */
    {TWIP_N_PREPARED_3D, prepare_3d, dynamics_3d, jacobian_3d, twip_rk4_step_3d_vector,
     energy_3d, dynamics_q_3d, jacobian_q_3d, rk4_q_3d},
};

#undef Q
#undef Q3
#undef M6
#undef M2
#undef M3

/* The row of a nonlinear plant kind, or NULL (the linear plant, an unknown kind). */
static const plant_functions *plant_of(int kind) {
    if (kind < 0 || kind >= (int)(sizeof PLANTS / sizeof PLANTS[0]) || !PLANTS[kind].prepare) return NULL;
    return &PLANTS[kind];
}

/* The batched calls: n points, row i with parameters p (n, TWIP_N_PARAMETER), x (n, 6), u (n, 2),
 * d (n, 3).  Each returns 0, or -1 (nothing written) for a kind without generated functions. */
int twip_rt_dynamics(int kind, int n, const double *p, const double *x, const double *u, const double *d,
                     double *xdot) {
    const plant_functions *f = plant_of(kind);
    int i;
    if (!f) return -1;
    for (i = 0; i < n; ++i) {
        f->dynamics(p + TWIP_N_PARAMETER * i, x + 6 * i, u + 2 * i, d + 3 * i, xdot + 6 * i);
    }
    return 0;
}

/* dfdx (n, 6, 6), dfdu (n, 6, 2) and dfdd (n, 6, 3) (NULL: not wanted; written for physics-3d
 * only, whose generated Jacobian has it).  Returns the number of blocks per point written (2 or
 * 3), or -1 for a kind without generated functions. */
int twip_rt_jacobian(int kind, int n, const double *p, const double *x, const double *u, const double *d,
                     double *dfdx, double *dfdu, double *dfdd) {
    const plant_functions *f = plant_of(kind);
    int i, blocks = -1;
    if (!f) return -1;
    for (i = 0; i < n; ++i) {
        blocks = f->jacobian(p + TWIP_N_PARAMETER * i, x + 6 * i, u + 2 * i, d + 3 * i, dfdx + 36 * i,
                             dfdu + 12 * i, dfdd ? dfdd + 18 * i : NULL);
    }
    return n > 0 ? blocks : (kind == TWIP_RT_PLANT_PHYSICS_3D ? 3 : 2);
}

/* Energy [J] of n states x (n, 6), parameters p (n, TWIP_N_PARAMETER). */
int twip_rt_energy(int kind, int n, const double *p, const double *x, double *energy) {
    const plant_functions *f = plant_of(kind);
    int i;
    if (!f) return -1;
    for (i = 0; i < n; ++i) energy[i] = f->energy(p + TWIP_N_PARAMETER * i, x + 6 * i);
    return 0;
}

/* One RK4 step of dt with u, d held, for each of the n points. */
int twip_rt_rk4_step(int kind, int n, const double *p, const double *x, const double *u, const double *d,
                     double dt, double *x_next) {
    const plant_functions *f = plant_of(kind);
    int i;
    if (!f) return -1;
    for (i = 0; i < n; ++i) {
        f->rk4(p + TWIP_N_PARAMETER * i, x + 6 * i, u + 2 * i, d + 3 * i, dt, x_next + 6 * i);
    }
    return 0;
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

/* The number of a kind's derived constants (TWIP_N_PREPARED, TWIP_N_PREPARED_3D), -1 if it has none. */
int twip_rt_n_prepared(int kind) {
    const plant_functions *f = plant_of(kind);
    return f ? f->n_prepared : -1;
}

/* The robot's derived constants of a kind (twip_prepare_vector, twip_prepare_3d_vector) into q;
 * returns their number, or -1 (nothing written). */
int twip_rt_prepare(int kind, const double *p, double *q) {
    const plant_functions *f = plant_of(kind);
    if (!f) return -1;
    f->prepare(p, q);
    return f->n_prepared;
}

/* One state, for the calls from Python (Plant.rhs, Plant.jacobian): everything in one block of
 * doubles, so that ctypes converts one argument.  Layout (twip_rt_block_layout, mirrored by
 * native.PlantBlock): the robot's prepared constants of its kind (twip_rt_prepare), x (6), u (2),
 * d (3), x_dot (6), df/dx (6x6 row-major), df/du (6x2), df/dd (6x3, physics-3d only). */
enum {
    BLOCK_P = 0,
    BLOCK_X = BLOCK_P + TWIP_RT_MAX_PREPARED,
    BLOCK_U = BLOCK_X + 6,
    BLOCK_D = BLOCK_U + 2,
    BLOCK_XDOT = BLOCK_D + 3,
    BLOCK_DFDX = BLOCK_XDOT + 6,
    BLOCK_DFDU = BLOCK_DFDX + 36,
    BLOCK_DFDD = BLOCK_DFDU + 12,
    BLOCK_SIZE = BLOCK_DFDD + 18
};

int twip_rt_block_layout(long *out, int n) {
    long v[9] = {BLOCK_P, BLOCK_X, BLOCK_U, BLOCK_D, BLOCK_XDOT, BLOCK_DFDX, BLOCK_DFDU, BLOCK_DFDD, BLOCK_SIZE};
    int i;
    for (i = 0; i < 9 && i < n; ++i) out[i] = v[i];
    return i;
}

/* x_dot of the block's state; returns 0, or -1 for a kind without generated functions. */
int twip_rt_block_dynamics(int kind, double *b) {
    const plant_functions *f = plant_of(kind);
    if (!f) return -1;
    f->dynamics_q(b + BLOCK_P, b + BLOCK_X, b + BLOCK_U, b + BLOCK_D, b + BLOCK_XDOT);
    return 0;
}

/* The Jacobians of the block's state; returns the number of blocks written (2 or 3), or -1. */
int twip_rt_block_jacobian(int kind, double *b) {
    const plant_functions *f = plant_of(kind);
    if (!f) return -1;
    return f->jacobian_q(b + BLOCK_P, b + BLOCK_X, b + BLOCK_U, b + BLOCK_D, b + BLOCK_DFDX, b + BLOCK_DFDU,
                         b + BLOCK_DFDD);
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

/* The nonlinear plant a simulation integrates (physics for an unknown kind), NULL for the linear one. */
static const plant_functions *sim_plant(const twip_rt_simulation *sim) {
    const plant_functions *f = plant_of(sim->plant);
    return sim->plant == TWIP_RT_PLANT_LINEAR ? NULL : (f ? f : &PLANTS[TWIP_RT_PLANT_PHYSICS]);
}

/* A trajectory's robot p prepared for its plant kind into q (TWIP_RT_MAX_PREPARED doubles). */
static void sim_prepare(const twip_rt_simulation *sim, const double *p, double *q) {
    const plant_functions *f = sim_plant(sim);
    if (f) f->prepare(p, q);
}

/* Zero disturbance rows, for sim->disturbance NULL: each period reads the same row (step 0). */
static const double no_disturbance[3] = {0.0, 0.0, 0.0};

/* Trajectory i's disturbance rows (its first period's), or no_disturbance. */
static const double *sim_disturbance(const twip_rt_simulation *sim, int i) {
    return sim->disturbance ? sim->disturbance + (size_t)3 * sim->n_steps * i * sim->disturbance_stride
                            : no_disturbance;
}

/* One control period of the plant: `substeps` RK4 steps of h from x to x_end with the voltages
 * `applied` and the disturbance `d` held, on the plant f (sim_plant: physics, physics-3d, with the
 * prepared constants q of sim_prepare; NULL: the linear plant A, B, E).  x_end must not overlap x;
 * the steps between go through scratch (12 doubles).  No state is copied: each step writes where
 * the next reads (a copy of doubles the step stored one by one, in 16-byte moves, would wait for
 * those stores to retire: the store-to-load forwarding of x86 does not merge two stores). */
static void plant_period(const plant_functions *f, int substeps, const double *A, const double *B,
                         const double *E, const double *q, const double *x, double *x_end,
                         double *scratch, const double applied[2], const double *d, double h) {
    int s;
    for (s = 0; s < substeps; ++s) {
        double *next = s == substeps - 1 ? x_end : scratch + 6 * (s & 1);
        if (f) {
            f->rk4_q(q, x, applied, d, h, next);
        } else {
            twip_rk4_linear_step(A, B, E, x, applied, d, h, next);
        }
        x = next;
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
        const double *di = sim_disturbance(sim, i);
        const int d_step = sim->disturbance ? 3 : 0;
        const double *oi = sim->input_offset
            ? sim->input_offset + (size_t)2 * n_steps * i * sim->input_offset_stride : NULL;
        const double *ri = sim->reference
            ? sim->reference + (size_t)8 * (n_steps + 1) * i * sim->reference_stride : NULL;
        const double *ni = sim->noise ? sim->noise + (size_t)6 * n_steps * i : NULL;
        double *xi = sim->x_out + 6 * rows * i;
        double *ui = sim->u_out + 2 * rows * i;
        double *si = sim->sigma_out + 2 * rows * i;
        /* x: the state at sample k, in its record row when the row is stored (phase 0), else in
         * one of the buffers of `state_buffer`; u and sigma go straight into their rows when sample
         * k is stored, else into `spare` (no copies: see plant_period). */
        double state_buffer[2][6], scratch[12], spare[4];
        const double *x = xi;
        int status = TWIP_OK, phase = 0;  /* phase = k % record; the sample's row is `row` */
        size_t row = 0;
        double q[TWIP_RT_MAX_PREPARED];  /* the robot's derived constants, once per trajectory */
        const plant_functions *f = sim_plant(sim);
        const int substeps = sim->substeps;
        const double *x0 = sim->x0 + 6 * i;
        sim_prepare(sim, p, q);
        twip_reset(&state);
        for (j = 0; j < 6; ++j) xi[j] = x0[j];
        sim->fell_step[i] = -1;
        for (k = 0; ; ++k) {
            double meas[6], applied[2], *u, *sigma, *x_next;
            if (ni) {
                const double *nk = ni + 6 * (k < n_steps ? k : n_steps - 1);
                for (j = 0; j < 6; ++j) meas[j] = x[j] + nk[j];
            } else {
                for (j = 0; j < 6; ++j) meas[j] = x[j] + 0.0;   /* as with noise 0: -0.0 becomes 0.0 */
            }
            u = phase == 0 ? ui + 2 * row : spare;
            sigma = phase == 0 ? si + 2 * row : spare + 2;
            status |= twip_control_ref(c, &state, meas, ri ? (const twip_reference *)(ri + 8 * k) : NULL,
                                       u, sigma);
            if (k == n_steps) break;
            applied[0] = u[0] + (oi ? oi[2 * k] : 0.0);
            applied[1] = u[1] + (oi ? oi[2 * k + 1] : 0.0);
            if (++phase == record) {      /* sample k + 1 is stored */
                phase = 0;
                x_next = xi + 6 * ++row;
            } else {
                x_next = state_buffer[k & 1];
            }
            if (substeps == 1 && f) {     /* the common case, without plant_period's call */
                f->rk4_q(q, x, applied, di + d_step * k, h, x_next);
            } else {
                plant_period(f, substeps, Ai, Bi, Ei, q, x, x_next, scratch, applied, di + d_step * k, h);
            }
            x = x_next;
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
 * (generated/c/twip_lanes.c; physics-3d: twip_rk4_step_3d_lanes, twip_lanes_3d.c), structure of arrays, compiled with -O3 -fopenmp-simd -ffp-contract=off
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
/* The same kernels compiled for AVX2 and AVX-512 (model/build.py renames them on the command line). */
void twip_rk4_step_lanes_avx2(int, int, const double *, const double *, const double *, const double *,
                              double, double *);
void twip_rk4_step_lanes_avx512(int, int, const double *, const double *, const double *, const double *,
                                double, double *);
void twip_rk4_step_3d_lanes_avx2(int, int, const double *, const double *, const double *, const double *,
                                 double, double *);
void twip_rk4_step_3d_lanes_avx512(int, int, const double *, const double *, const double *, const double *,
                                   double, double *);
#endif

/* The lane kernel of a plant kind (physics: twip_rk4_step_lanes, physics-3d: twip_rk4_step_3d_lanes). */
static lanes_kernel pick_lanes_kernel(int plant) {
    const int three_d = plant == TWIP_RT_PLANT_PHYSICS_3D;
#if defined(TWIP_RT_LANE_VARIANTS) && defined(__GNUC__) && defined(__x86_64__)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return three_d ? twip_rk4_step_3d_lanes_avx512 : twip_rk4_step_lanes_avx512;
    if (__builtin_cpu_supports("avx2")) return three_d ? twip_rk4_step_3d_lanes_avx2 : twip_rk4_step_lanes_avx2;
#endif
    return three_d ? twip_rk4_step_3d_lanes : twip_rk4_step_lanes;
}

/* The physics kernel with one step per lane (twip_rk4_step_lanes_h, generated/c/twip_lanes.c): the
 * sensor-level lanes whose trajectories run different period schedules (sensor_sim.periods_stride). */
typedef void (*lanes_kernel_h)(int, int, const double *, const double *, const double *, const double *,
                               const double *, double *);
void twip_rk4_step_lanes_h(int, int, const double *, const double *, const double *, const double *,
                           const double *, double *);
#if defined(TWIP_RT_LANE_VARIANTS)
void twip_rk4_step_lanes_h_avx2(int, int, const double *, const double *, const double *, const double *,
                                const double *, double *);
void twip_rk4_step_lanes_h_avx512(int, int, const double *, const double *, const double *, const double *,
                                  const double *, double *);
#endif

static lanes_kernel_h pick_lanes_kernel_h(void) {
#if defined(TWIP_RT_LANE_VARIANTS) && defined(__GNUC__) && defined(__x86_64__)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return twip_rk4_step_lanes_h_avx512;
    if (__builtin_cpu_supports("avx2")) return twip_rk4_step_lanes_h_avx2;
#endif
    return twip_rk4_step_lanes_h;
}

int twip_rt_lanes_kernel(void) {       /* which kernel runs: 0 baseline, 2 AVX2, 3 AVX-512 */
    lanes_kernel k = pick_lanes_kernel(TWIP_RT_PLANT_PHYSICS);
#if defined(TWIP_RT_LANE_VARIANTS)
    if (k == twip_rk4_step_lanes_avx512) return 3;
    if (k == twip_rk4_step_lanes_avx2) return 2;
#endif
    return k == twip_rk4_step_lanes ? 0 : -1;
}

/* The control laws over lanes (twip_control_lanes, generated/c/twip_lanes.c, in the same builds as
 * the RK4 kernel): every kind, its state, the reference and feed-forward, the saturation and the
 * NaN guard as one branch-free loop over the lanes, each lane equal to twip_control_ref bit for bit
 * (tests/test_lane_laws.py). */
typedef int (*lanes_law)(int, int, int, const double *, double *, int *, const double *, const double *,
                         double *, double *, int *);
#if defined(TWIP_RT_LANE_VARIANTS)
int twip_control_lanes_avx2(int, int, int, const double *, double *, int *, const double *, const double *,
                            double *, double *, int *);
int twip_control_lanes_avx512(int, int, int, const double *, double *, int *, const double *, const double *,
                              double *, double *, int *);
#endif

static lanes_law pick_lanes_law(void) {
#if defined(TWIP_RT_LANE_VARIANTS) && defined(__GNUC__) && defined(__x86_64__)
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return twip_control_lanes_avx512;
    if (__builtin_cpu_supports("avx2")) return twip_control_lanes_avx2;
#endif
    return twip_control_lanes;
}

enum { LANE_ROWS = TWIP_LANE_CONTROLLER_ROWS };

/* Controller c as lane l of the rows of twip_control_lanes (leading dimension ld): the constants
 * of its law (the union, as doubles), u_max, dt. */
static void controller_to_lanes(const twip_controller *c, double *rows, int l, int ld) {
    double v[LANE_ROWS];
    int j;
    memcpy(v, &c->law, sizeof c->law);
    v[LANE_ROWS - 2] = c->u_max;
    v[LANE_ROWS - 1] = c->dt;
    for (j = 0; j < LANE_ROWS; ++j) rows[j * ld + l] = v[j];
}

/* twip_rt_control_ref through the lane law (twip_control_lanes, the build the CPU runs), for the
 * tests: n states, controller c[i * c_stride] (all of one kind), state s[i] advanced in place.
 * Returns TWIP_ERR_KIND (nothing written) if the kinds differ or are unknown, else TWIP_OK. */
int twip_rt_control_lanes(int n, const twip_controller *c, int c_stride, twip_controller_state *s,
                          const double *x, const double *ref, double *u, double *sigma, int *status) {
    enum { L = TWIP_RT_LANES };
    const lanes_law law = pick_lanes_law();
    double rows[LANE_ROWS][L], z[TWIP_MAX_CONTROLLER_STATE][L], xs[6][L], rs[8][L], us[2][L], ss[2][L];
    int started[L], st[L], i0, l, j, i;
    if (n <= 0) return TWIP_OK;
    for (i = 0; i < n; ++i) {
        if (c[i * c_stride].kind != c[0].kind) return TWIP_ERR_KIND;
    }
    for (i0 = 0; i0 < n; i0 += L) {
        const int nl = n - i0 < L ? n - i0 : L;
        for (l = 0; l < nl; ++l) {
            i = i0 + l;
            controller_to_lanes(c + i * c_stride, &rows[0][0], l, L);
            for (j = 0; j < TWIP_MAX_CONTROLLER_STATE; ++j) z[j][l] = s[i].z[j];
            started[l] = s[i].started;
            for (j = 0; j < 6; ++j) xs[j][l] = x[6 * i + j];
            for (j = 0; j < 8; ++j) rs[j][l] = ref ? ref[8 * i + j] : 0.0;
        }
        if (law(c[0].kind, nl, L, &rows[0][0], &z[0][0], started, &xs[0][0], ref ? &rs[0][0] : NULL,
                &us[0][0], &ss[0][0], st) != TWIP_OK) return TWIP_ERR_KIND;
        for (l = 0; l < nl; ++l) {
            i = i0 + l;
            for (j = 0; j < TWIP_MAX_CONTROLLER_STATE; ++j) s[i].z[j] = z[j][l];
            s[i].started = started[l];
            for (j = 0; j < 2; ++j) { u[2 * i + j] = us[j][l]; sigma[2 * i + j] = ss[j][l]; }
            status[i] = st[l];
        }
    }
    return TWIP_OK;
}

/* out[j] = a[j] + 0.0 for n doubles (n even): the scalar path's measured state without noise
 * (-0 becomes +0), two at a time with GCC's and clang's vector extension (the same IEEE additions). */
static void plus_zero(double *out, const double *a, int n) {
    int j;
#if defined(__GNUC__)
    typedef double pair __attribute__((vector_size(16), aligned(8), may_alias));
    const pair zero = {0.0, 0.0};
    for (j = 0; j + 1 < n; j += 2) *(pair *)(out + j) = *(const pair *)(a + j) + zero;
    for (; j < n; ++j) out[j] = a[j] + 0.0;
#else
    for (j = 0; j < n; ++j) out[j] = a[j] + 0.0;
#endif
}

/* The plant of TWIP_RT_LANES trajectories i0 .. i0 + nl - 1 advancing together in the lane
 * kernel, and each lane's records: shared by the closed loop (simulate_lanes) and the
 * sensor-level loop (simulate_sensor_lanes).  The kernel always gets all TWIP_RT_LANES lanes:
 * unused lanes hold a copy of lane 0's robot and an upright state, fallen lanes an upright state
 * with no input, so that every lane the kernel computes stays finite. */
typedef struct {
    double q[TWIP_RT_MAX_PREPARED][TWIP_RT_LANES];   /* each lane's prepared constants (sim_prepare) */
    double buf[2][6][TWIP_RT_LANES];                 /* the state and the kernel's output, in turn */
    double (*x)[TWIP_RT_LANES];                      /* the current state: buf[0] or buf[1] */
    double u[2][TWIP_RT_LANES], d[3][TWIP_RT_LANES]; /* the plant's inputs, held over a period */
    int alive[TWIP_RT_LANES], n_alive, i0, nl;
    size_t rows;                                     /* rows of each trajectory's records */
    double *x_out[TWIP_RT_LANES], *u_out[TWIP_RT_LANES], *sigma_out[TWIP_RT_LANES];
    double *x_hat_out[TWIP_RT_LANES];                /* sensor level (else NULL) */
    int *pwm_out[TWIP_RT_LANES];
} plant_lanes;

/* The lanes' robots prepared for the simulation's plant kind, their initial states, the records'
 * first rows (x at row 0), fell_step -1. */
static void plant_lanes_init(plant_lanes *pl, const twip_rt_simulation *sim, int i0, int nl, size_t rows) {
    const plant_functions *f = sim_plant(sim);
    int l, j;
    pl->x = pl->buf[0];
    pl->n_alive = nl;
    pl->i0 = i0;
    pl->nl = nl;
    pl->rows = rows;
    for (l = 0; l < TWIP_RT_LANES; ++l) {
        const int i = i0 + (l < nl ? l : 0);        /* unused lanes: a copy of lane 0 */
        double prepared[TWIP_RT_MAX_PREPARED];
        sim_prepare(sim, sim->p + TWIP_N_PARAMETER * i * sim->p_stride, prepared);
        for (j = 0; j < TWIP_RT_MAX_PREPARED; ++j) pl->q[j][l] = j < f->n_prepared ? prepared[j] : 0.0;
        for (j = 0; j < 6; ++j) pl->x[j][l] = l < nl ? sim->x0[6 * i + j] : 0.0;
        pl->u[0][l] = pl->u[1][l] = 0.0;
        pl->d[0][l] = pl->d[1][l] = pl->d[2][l] = 0.0;
        pl->alive[l] = l < nl;
        pl->x_out[l] = sim->x_out + 6 * rows * i;
        pl->u_out[l] = sim->u_out + 2 * rows * i;
        pl->sigma_out[l] = sim->sigma_out + 2 * rows * i;
        pl->x_hat_out[l] = NULL;
        pl->pwm_out[l] = NULL;
        if (l < nl) {
            memcpy(pl->x_out[l], sim->x0 + 6 * i, 6 * sizeof(double));
            sim->fell_step[i] = -1;
        }
    }
}

/* One control period k of the plant on every lane: `substeps` kernel steps of h with u and d
 * held.  Then each live lane's new state is stored (as row `row` if `stored`: sample k + 1 is
 * kept) and checked for a fall (|theta_p| >= pi/2 or NaN): fell_step = k + 1, NaN in x after
 * the last row stored and in u, sigma (x_hat; pwm 0) from the first row of sample k + 1 on, and
 * the lane becomes upright with no input.  Lanes that are not alive are set upright. */
static void plant_lanes_after(plant_lanes *pl, const twip_rt_simulation *sim, int k, int stored, size_t row);

static void plant_lanes_period(plant_lanes *pl, const twip_rt_simulation *sim, lanes_kernel kernel, int k,
                               int stored, size_t row, double period) {
    enum { L = TWIP_RT_LANES };
    const double h = period / sim->substeps;
    double (*x)[L] = pl->x;
    int s;
    for (s = 0; s < sim->substeps; ++s) {
        double (*next)[L] = x == pl->buf[0] ? pl->buf[1] : pl->buf[0];
        kernel(L, L, &pl->q[0][0], &x[0][0], &pl->u[0][0], &pl->d[0][0], h, &next[0][0]);
        x = next;
    }
    pl->x = x;
    plant_lanes_after(pl, sim, k, stored, row);
}

/* plant_lanes_period with one period per lane, s (each lane's step period[l] / substeps, the
 * division the scalar path makes). */
static void plant_lanes_period_h(plant_lanes *pl, const twip_rt_simulation *sim, lanes_kernel_h kernel, int k,
                                 int stored, size_t row, const double period[TWIP_RT_LANES]) {
    enum { L = TWIP_RT_LANES };
    double (*x)[L] = pl->x, h[L];
    int s, l;
    for (l = 0; l < L; ++l) h[l] = period[l] / sim->substeps;
    for (s = 0; s < sim->substeps; ++s) {
        double (*next)[L] = x == pl->buf[0] ? pl->buf[1] : pl->buf[0];
        kernel(L, L, &pl->q[0][0], &x[0][0], &pl->u[0][0], &pl->d[0][0], h, &next[0][0]);
        x = next;
    }
    pl->x = x;
    plant_lanes_after(pl, sim, k, stored, row);
}

/* After a period's steps: each live lane's new state stored and checked for a fall (see
 * plant_lanes_period). */
static void plant_lanes_after(plant_lanes *pl, const twip_rt_simulation *sim, int k, int stored, size_t row) {
    enum { L = TWIP_RT_LANES };
    const double half_pi = 1.57079632679489661923;
    double (*x)[L] = pl->x;
    int l, j;
    for (l = 0; l < L; ++l) {
        if (!pl->alive[l]) {              /* spare or fallen: upright, no input, stays finite */
            for (j = 0; j < 6; ++j) x[j][l] = 0.0;
            continue;
        }
        if (stored) {                     /* the lane's row of x_out, unrolled */
            double *r = pl->x_out[l] + 6 * row;
            r[0] = x[0][l]; r[1] = x[1][l]; r[2] = x[2][l];
            r[3] = x[3][l]; r[4] = x[4][l]; r[5] = x[5][l];
        }
        if (!(fabs(x[2][l]) < half_pi)) {  /* also catches NaN */
            const size_t first_u = stored ? row : row + 1, rows = pl->rows;
            double *xo = pl->x_out[l], *uo = pl->u_out[l], *so = pl->sigma_out[l];
            size_t m;
            sim->fell_step[pl->i0 + l] = k + 1;
            for (m = 6 * (row + 1); m < 6 * rows; ++m) xo[m] = NAN;
            for (m = 2 * first_u; m < 2 * rows; ++m) { uo[m] = NAN; so[m] = NAN; }
            if (pl->x_hat_out[l]) {
                for (m = 6 * first_u; m < 6 * rows; ++m) pl->x_hat_out[l][m] = NAN;
                for (m = 2 * first_u; m < 2 * rows; ++m) pl->pwm_out[l][m] = 0;
            }
            pl->alive[l] = 0;
            --pl->n_alive;
            for (j = 0; j < 6; ++j) x[j][l] = 0.0;
            pl->u[0][l] = pl->u[1][l] = 0.0;
            pl->d[0][l] = pl->d[1][l] = pl->d[2][l] = 0.0;
        }
    }
}

/* The closed loop of TWIP_RT_LANES trajectories i0 .. i0 + nl - 1 together (plant_lanes): the law
 * on all lanes at once (twip_control_lanes; law NULL or the controllers' kinds differ: each live
 * lane calls twip_control_ref), then the plant's period.  Samples 0, record, 2 record, ... are
 * stored, as simulate_trajectory does, with the same numbers bit for bit. */
static void simulate_lanes(const twip_rt_simulation *sim, int i0, int nl, lanes_kernel kernel, lanes_law law) {
    enum { L = TWIP_RT_LANES };
    static const double no_offset[2] = {0.0, 0.0};
    const int n_steps = sim->n_steps, record = sim->record > 1 ? sim->record : 1;
    const size_t rows = (size_t)(n_steps / record) + 1;
    plant_lanes pl;
    twip_controller_state state[L];
    /* the lane law's controllers, states and inputs */
    double rows_c[LANE_ROWS][L], z[TWIP_MAX_CONTROLLER_STATE][L], meas[6][L], ref[8][L], uc[2][L], sc[2][L];
    int started[L], st[L], status[L];
    const int kind = sim->controller[i0 * sim->controller_stride].kind;
    /* each lane's rows, found once */
    const twip_controller *cl[L];
    const double *dl[L], *ol[L], *nsl[L], *rl[L];
    const int offset_step = sim->input_offset ? 2 : 0;   /* no offset: no_offset stays */
    const int d_step = sim->disturbance ? 3 : 0;
    int l, j, k, phase = 0;              /* phase = k % record; sample k's row is `row` */
    size_t row = 0;
    plant_lanes_init(&pl, sim, i0, nl, rows);
    for (l = 0; l < L; ++l) {
        const int i = i0 + (l < nl ? l : 0);        /* unused lanes: a copy of lane 0 */
        twip_reset(&state[l]);
        cl[l] = sim->controller + i * sim->controller_stride;
        if (cl[l]->kind != kind) law = NULL;
        controller_to_lanes(cl[l], &rows_c[0][0], l, L);
        for (j = 0; j < TWIP_MAX_CONTROLLER_STATE; ++j) z[j][l] = 0.0;   /* twip_reset */
        started[l] = 0;
        status[l] = st[l] = TWIP_OK;
        dl[l] = sim_disturbance(sim, i);
        ol[l] = sim->input_offset ? sim->input_offset + (size_t)2 * n_steps * i * sim->input_offset_stride
                                  : no_offset;
        nsl[l] = sim->noise ? sim->noise + (size_t)6 * n_steps * i : NULL;
        rl[l] = sim->reference ? sim->reference + (size_t)8 * (n_steps + 1) * i * sim->reference_stride : NULL;
    }
    if (law && law(kind, 0, L, &rows_c[0][0], &z[0][0], started, &pl.x[0][0], NULL, &uc[0][0], &sc[0][0], st)
               != TWIP_OK) {
        law = NULL;                        /* an unknown kind: twip_control_ref refuses it per lane */
    }
    for (k = 0; ; ++k) {
        const int kn = k < n_steps ? k : n_steps - 1;
        double (*x)[L] = pl.x;
        if (law) {                         /* the measured state of the law on all lanes */
            if (sim->noise) {
                for (l = 0; l < L; ++l) {
                    for (j = 0; j < 6; ++j) meas[j][l] = x[j][l] + nsl[l][kn * 6 + j];
                }
            } else {                       /* + 0.0 as the scalar path: -0 becomes +0 there too */
                plus_zero(&meas[0][0], &x[0][0], 6 * L);
            }
        }
        if (law) {                         /* the law on all lanes at once */
            if (sim->reference) {
                for (l = 0; l < L; ++l) {
                    for (j = 0; j < 8; ++j) ref[j][l] = rl[l][8 * k + j];
                }
            }
            law(kind, L, L, &rows_c[0][0], &z[0][0], started, &meas[0][0], sim->reference ? &ref[0][0] : NULL,
                &uc[0][0], &sc[0][0], st);
        } else {                           /* each live lane's own call */
            for (l = 0; l < nl; ++l) {
                double meas1[6], u1[2], s1[2];
                if (!pl.alive[l]) continue;
                for (j = 0; j < 6; ++j) meas1[j] = x[j][l] + (nsl[l] ? nsl[l][kn * 6 + j] : 0.0);
                st[l] = twip_control_ref(cl[l], &state[l], meas1,
                                         rl[l] ? (const twip_reference *)(rl[l] + 8 * k) : NULL, u1, s1);
                uc[0][l] = u1[0]; uc[1][l] = u1[1];
                sc[0][l] = s1[0]; sc[1][l] = s1[1];
            }
        }
        for (l = 0; l < L; ++l) status[l] |= st[l] & -pl.alive[l];   /* the live lanes' */
        if (phase == 0) {                  /* sample k is stored: each live lane's u, sigma */
            for (l = 0; l < nl; ++l) {
                double *ur = pl.u_out[l] + 2 * row, *sr = pl.sigma_out[l] + 2 * row;
                if (!pl.alive[l]) continue;
                ur[0] = uc[0][l]; ur[1] = uc[1][l];
                sr[0] = sc[0][l]; sr[1] = sc[1][l];
            }
        }
        if (k == n_steps) break;
        for (l = 0; l < L; ++l) {          /* the plant's inputs; spare and fallen lanes: none */
            const double *dk = dl[l], *ok = ol[l];
            dl[l] = dk + d_step;           /* the next period's rows (none: the zero rows stay) */
            ol[l] = ok + offset_step;
            if (pl.alive[l]) {             /* + 0.0 without an offset, as the scalar path */
                pl.u[0][l] = uc[0][l] + ok[0];
                pl.u[1][l] = uc[1][l] + ok[1];
                pl.d[0][l] = dk[0];
                pl.d[1][l] = dk[1];
                pl.d[2][l] = dk[2];
            }
        }
        if (++phase == record) {           /* sample k + 1 is stored */
            phase = 0;
            ++row;
        }
        plant_lanes_period(&pl, sim, kernel, k, phase == 0, row, sim->dt);
        if (pl.n_alive == 0) break;
    }
    for (l = 0; l < nl; ++l) sim->status_out[i0 + l] = status[l];
}

/* Worker threads take trajectories from a shared counter (a fallen trajectory ends early, so a
 * fixed split would leave a thread idle).  The subnormal flush is per thread (MXCSR and FPCR are
 * thread state): each worker sets it and restores it itself. */
typedef struct {
    const twip_rt_simulation *sim;
    int next;                          /* the next trajectory to take (atomic) */
    lanes_kernel kernel;               /* NULL: the scalar path */
    lanes_law law;                     /* the lane law (with kernel) */
} work_queue;

static void *simulate_worker(void *arg) {
    work_queue *q = arg;
    fp_mode mode = flush_subnormals();
    int i;
    if (q->kernel) {
        while ((i = __atomic_fetch_add(&q->next, TWIP_RT_LANES, __ATOMIC_RELAXED)) < q->sim->n_traj) {
            const int left = q->sim->n_traj - i;
            simulate_lanes(q->sim, i, left < TWIP_RT_LANES ? left : TWIP_RT_LANES, q->kernel, q->law);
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
    work_queue q = {sim, 0, NULL, NULL};
    int n = sim->n_threads < 1 ? 1 : sim->n_threads, started = 0, t, units = sim->n_traj;
    if (sim->lanes && (sim->plant == TWIP_RT_PLANT_PHYSICS || sim->plant == TWIP_RT_PLANT_PHYSICS_3D)) {
        q.kernel = pick_lanes_kernel(sim->plant);
        q.law = pick_lanes_law();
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


/* ---- Sensor-level closed loop (twip_codegen/sim/sensors.py) ------------------------------------
 * The controller sees no state: each period the true state is turned into raw readings (the
 * sensor model below), twip_balancer_step (generated/c/twip_balance.c) estimates the state, runs
 * the law and gives whole per cent PWM of the battery, and the plant gets the PWM's volts
 * `delay` periods later (zero before).  Two paths with the same numbers bit for bit: one
 * trajectory at a time (simulate_trajectory_sensors) and TWIP_RT_LANES trajectories together
 * (simulate_sensor_lanes, sim->lanes on the physics plant: the plant in twip_rk4_step_lanes, the
 * readings and the estimator as structure-of-arrays loops, the law per lane). */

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
    const double *periods;     /* (n_traj or 1, n_steps) [s] the true time from call k to call k + 1
                                  (the timing envelope: a late task, an overrun); NULL: sim->dt every
                                  period.  The balancer still assumes its config's dt. */
    int periods_stride;        /* 0: one schedule for the batch, 1: one per trajectory */
} twip_rt_sensor_sim;

/* Trajectory i's schedule (NULL: none). */
static const double *sensor_periods(const twip_rt_sensor_sim *ss, int n_steps, int i) {
    return ss->periods ? ss->periods + (size_t)n_steps * i * ss->periods_stride : NULL;
}

#define TWIP_RT_MAX_DELAY 16

/* floor(v) for every double v (NaN, infinities and -0 included) by arithmetic and selects only,
 * no branch and no libm call, so that the lanes' readings vectorise: v to the nearest whole
 * number by adding and subtracting 2^52 (exact for |v| < 2^52 in round-to-nearest), one less
 * where that lies above v; from 2^52 on every double is whole.  Both paths call it. */
static double floor_select(double v) {
    const double big = 4503599627370496.0;              /* 2^52 */
    const double a = fabs(v);
    const double r = copysign((a + big) - big, v);
    const double f = r - (r > v ? 1.0 : 0.0);
    return a < big ? f : v;
}

/* The sensor model of n lanes (structure of arrays; the scalar path is one lane). */
typedef struct {
    double gyro_scale[TWIP_RT_LANES], encoder_scale[TWIP_RT_LANES], gyro_min[TWIP_RT_LANES],
        gyro_max[TWIP_RT_LANES], battery_mv[TWIP_RT_LANES], wheel_radius[TWIP_RT_LANES],
        track_width[TWIP_RT_LANES], has_accel[TWIP_RT_LANES];
} sensor_lanes;

static void sensor_lane_set(sensor_lanes *s, int l, const twip_rt_sensor_model *m) {
    s->gyro_scale[l] = m->gyro_scale;
    s->encoder_scale[l] = m->encoder_scale;
    s->gyro_min[l] = m->gyro_min;
    s->gyro_max[l] = m->gyro_max;
    s->battery_mv[l] = m->battery_mv;
    s->wheel_radius[l] = m->wheel_radius;
    s->track_width[l] = m->track_width;
    s->has_accel[l] = m->has_accel ? 1.0 : 0.0;
}

/* The readings of n lanes' states x[j * ld + l] (floor for the encoders' whole counts, nearest for
 * the gyro's ADC, clamped to its range; each a select): rd[0..4][l] = gyro [count], encoder
 * left, right [count], battery [mV], accelerometer pitch [rad] (0 without one). */
static void read_sensors_lanes(int n, int ld, const sensor_lanes *m, const double *x, const double *bias,
                               const double *accel_noise, double *rd) {
    int l;
    for (l = 0; l < n; ++l) {
        const double half = 0.5 * m->track_width[l];
        const double th_l = (x[0 * ld + l] - half * x[4 * ld + l]) / m->wheel_radius[l];
        const double th_r = (x[0 * ld + l] + half * x[4 * ld + l]) / m->wheel_radius[l];
        double g = floor_select(m->gyro_scale[l] * x[3 * ld + l] + bias[l] + 0.5);
        g = g < m->gyro_min[l] ? m->gyro_min[l] : g;
        g = g > m->gyro_max[l] ? m->gyro_max[l] : g;
        rd[0 * ld + l] = g;
        rd[1 * ld + l] = floor_select(m->encoder_scale[l] * (th_l - x[2 * ld + l]));
        rd[2 * ld + l] = floor_select(m->encoder_scale[l] * (th_r - x[2 * ld + l]));
        rd[3 * ld + l] = m->battery_mv[l];
        rd[4 * ld + l] = m->has_accel[l] != 0.0 ? x[2 * ld + l] + accel_noise[l] : 0.0;
    }
}

/* The readings of state x at one sample (one lane of read_sensors_lanes). */
void twip_rt_read_sensors(const twip_rt_sensor_model *m, const double x[6], double bias, double accel_noise,
                          twip_sensors *out) {
    sensor_lanes one;
    double rd[5];
    sensor_lane_set(&one, 0, m);
    read_sensors_lanes(1, 1, &one, x, &bias, &accel_noise, rd);
    out->gyro = rd[0];
    out->encoder[0] = rd[1];
    out->encoder[1] = rd[2];
    out->battery = rd[3];
    out->accel_pitch = rd[4];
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
    const double *di = sim_disturbance(sim, i);
    const int d_step = sim->disturbance ? 3 : 0;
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
    const double *periods = sensor_periods(ss, n_steps, i);
    double queue[TWIP_RT_MAX_DELAY + 1][2];   /* volts issued, waiting `delay` periods */
    const int delay = m->delay < 0 ? 0 : (m->delay > TWIP_RT_MAX_DELAY ? TWIP_RT_MAX_DELAY : m->delay);
    twip_balancer bal;
    double q[TWIP_RT_MAX_PREPARED];
    int k, j;
    sim_prepare(sim, p, q);
    sim->status_out[i] = twip_balancer_init(&bal, ss->config + i * ss->config_stride,
                                            sim->controller + i * sim->controller_stride);
    memset(queue, 0, sizeof queue);
    memcpy(xi, sim->x0 + 6 * i, 6 * sizeof(double));
    sim->fell_step[i] = -1;
    for (k = 0; k <= n_steps; ++k) {
        double x[6], applied[2], scratch[12];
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
        plant_period(sim_plant(sim), sim->substeps, Ai, Bi, Ei, q, x, xi + 6 * (k + 1), scratch, applied,
                     di + d_step * k, periods ? periods[k] / sim->substeps : h);
        if (!(fabs(xi[6 * (k + 1) + 2]) < half_pi)) {  /* also catches NaN */
            sim->fell_step[i] = k + 1;
            for (j = 6 * (k + 2); j < 6 * (n_steps + 1); ++j) { xi[j] = NAN; }
            for (j = 6 * (k + 1); j < 6 * (n_steps + 1); ++j) { xh[j] = NAN; }
            for (j = 2 * (k + 1); j < 2 * (n_steps + 1); ++j) { ui[j] = NAN; si[j] = NAN; pw[j] = 0; }
            break;
        }
    }
}

/* The estimator step over lanes (generated/c/twip_est_lanes.c, derive/codegen/estimator.py lanes_c):
 * z (5), y (4), g (7) and dt (1) per lane in, out = z_next (5) then x_hat (6) per lane. */
void twip_estimator_step_lanes(int n, int ld, const double *z, const double *y, const double *g,
                               const double *dt_lanes, double *out);

/* The balancers of TWIP_RT_LANES lanes, each a twip_balancer (its config, law, law state and
 * estimator state), with the estimator's gains and period as structure of arrays. */
typedef struct {
    twip_balancer b[TWIP_RT_LANES];
    double g[7][TWIP_RT_LANES], dt[TWIP_RT_LANES];
} balancer_lanes;

static int balancer_lane_init(balancer_lanes *bl, int l, const twip_balance_config *cfg, const twip_controller *law) {
    const int status = twip_balancer_init(&bl->b[l], cfg, law);
    double gains[7];
    int j;
    twip_balancer_gains(cfg, gains);
    for (j = 0; j < 7; ++j) bl->g[j][l] = gains[j];
    bl->dt[l] = cfg->dt;
    return status;
}

/* twip_balancer_step of each live lane on readings rd (read_sensors_lanes) and commands cmd[2][l]:
 * the status to st[l], the PWM and volts to act[l].  A lane that runs the derived estimator and
 * has started takes the structure-of-arrays path: twip_balancer_step's own parts
 * (twip_balancer_check, then one twip_estimator_step_lanes for all lanes in place of the scalar
 * estimator call, then twip_balancer_act: reference, law, PWM and volts; generated from
 * derive/templates/twip_balance.c.j2), so the two paths make the same operations.  Any other lane
 * (nxtOSEK's algorithm, the first period after a reset, which starts the estimator) calls
 * twip_balancer_step itself.  tests/test_sensor_lanes.py holds the two paths equal bit for bit. */
static void balancer_step_lanes(balancer_lanes *bl, const int live[TWIP_RT_LANES],
                                const double rd[5][TWIP_RT_LANES], const double cmd[2][TWIP_RT_LANES],
                                twip_actuators act[TWIP_RT_LANES], int st[TWIP_RT_LANES]) {
    enum { L = TWIP_RT_LANES };
    double z[TWIP_BAL_N_Z][L], y[4][L], out[TWIP_BAL_N_Z + 6][L], vbat[L], command[2][L];
    int fused[L], any = 0, l, j;
    for (l = 0; l < L; ++l) {
        twip_balancer *b = &bl->b[l];
        twip_sensors s;
        twip_commands c;
        double yl[4], cl[2];
        fused[l] = 0;
        for (j = 0; j < TWIP_BAL_N_Z; ++j) z[j][l] = b->z[j];
        for (j = 0; j < 4; ++j) y[j][l] = 0.0;
        if (!live[l]) continue;
        s.gyro = rd[0][l]; s.encoder[0] = rd[1][l]; s.encoder[1] = rd[2][l];
        s.battery = rd[3][l]; s.accel_pitch = rd[4][l];
        c.speed = cmd[0][l]; c.turn_rate = cmd[1][l];
        if (b->config.algorithm != TWIP_BAL_ESTIMATOR || !b->started) {   /* nxtOSEK, or the estimator's start */
            st[l] = twip_balancer_step(b, &s, &c, &act[l]);
            continue;
        }
        st[l] = twip_balancer_check(b, &s, &c, yl, cl, &vbat[l]);
        if (st[l] != TWIP_OK) {
            act[l].pwm[0] = act[l].pwm[1] = 0;
            act[l].volts[0] = act[l].volts[1] = 0;
            act[l].status = st[l];
            continue;
        }
        for (j = 0; j < 4; ++j) y[j][l] = yl[j];
        command[0][l] = cl[0];
        command[1][l] = cl[1];
        fused[l] = any = 1;
    }
    if (!any) return;
    twip_estimator_step_lanes(L, L, &z[0][0], &y[0][0], &bl->g[0][0], bl->dt, &out[0][0]);
    for (l = 0; l < L; ++l) {
        twip_balancer *b = &bl->b[l];
        double cl[2];
        if (!fused[l]) continue;
        b->encoder_prev[0] = y[1][l];
        b->encoder_prev[1] = y[2][l];
        for (j = 0; j < TWIP_BAL_N_Z; ++j) b->z[j] = out[j][l];
        for (j = 0; j < 6; ++j) b->x_hat[j] = out[TWIP_BAL_N_Z + j][l];
        cl[0] = command[0][l];
        cl[1] = command[1][l];
        st[l] = twip_balancer_act(b, cl, vbat[l], &act[l]);
    }
}

/* TWIP_RT_LANES trajectories i0 .. i0 + nl - 1 of the sensor-level loop together: the readings
 * (read_sensors_lanes), the balancers (balancer_step_lanes), the delay line per lane and the plant
 * in the lane kernel (plant_lanes, as simulate_lanes), with the numbers of
 * simulate_trajectory_sensors bit for bit. */
static void simulate_sensor_lanes(const twip_rt_simulation *sim, const twip_rt_sensor_sim *ss, int i0, int nl,
                                  lanes_kernel kernel, lanes_kernel_h kernel_h) {
    enum { L = TWIP_RT_LANES };
    const int n_steps = sim->n_steps;
    const size_t rows = (size_t)n_steps + 1;
    double queue[TWIP_RT_MAX_DELAY + 1][2][L];   /* volts issued, waiting `delay` periods */
    plant_lanes pl;
    sensor_lanes sm;
    balancer_lanes bl;
    const double *dl[L], *ol[L], *bl_bias[L], *anl[L], *cl[L], *pr[L];
    const int own_periods = ss->periods && ss->periods_stride;   /* a schedule per lane: kernel_h */
    int delay[L], l, j, k;
    memset(queue, 0, sizeof queue);
    plant_lanes_init(&pl, sim, i0, nl, rows);
    for (l = 0; l < L; ++l) {
        const int i = i0 + (l < nl ? l : 0);        /* unused lanes: a copy of lane 0 */
        const twip_rt_sensor_model *m = ss->model + i * ss->model_stride;
        int status;
        sensor_lane_set(&sm, l, m);
        delay[l] = m->delay < 0 ? 0 : (m->delay > TWIP_RT_MAX_DELAY ? TWIP_RT_MAX_DELAY : m->delay);
        status = balancer_lane_init(&bl, l, ss->config + i * ss->config_stride,
                                    sim->controller + i * sim->controller_stride);
        dl[l] = sim_disturbance(sim, i);
        ol[l] = sim->input_offset ? sim->input_offset + (size_t)2 * n_steps * i * sim->input_offset_stride : NULL;
        bl_bias[l] = ss->gyro_bias + rows * i;
        anl[l] = ss->accel_noise ? ss->accel_noise + rows * i : NULL;
        cl[l] = ss->commands ? ss->commands + 2 * rows * i * ss->commands_stride : NULL;
        pl.x_hat_out[l] = ss->x_hat_out + 6 * rows * i;
        pl.pwm_out[l] = ss->pwm_out + 2 * rows * i;
        pr[l] = sensor_periods(ss, n_steps, i);                 /* unused lanes: lane 0's */
        if (l < nl) sim->status_out[i] = status;
    }
    for (k = 0; k <= n_steps && pl.n_alive > 0; ++k) {
        const int *alive = pl.alive;
        double bias[L], an[L], rd[5][L], cmd[2][L];
        twip_actuators act[L];
        int st[L];
        for (l = 0; l < L; ++l) {
            bias[l] = alive[l] ? bl_bias[l][k] : 0.0;
            an[l] = alive[l] && anl[l] ? anl[l][k] : 0.0;
            cmd[0][l] = alive[l] && cl[l] ? cl[l][2 * k] : 0.0;
            cmd[1][l] = alive[l] && cl[l] ? cl[l][2 * k + 1] : 0.0;
        }
        read_sensors_lanes(L, L, &sm, &pl.x[0][0], bias, an, &rd[0][0]);
        balancer_step_lanes(&bl, alive, (const double (*)[L])rd, (const double (*)[L])cmd, act, st);
        for (l = 0; l < L; ++l) {
            if (!alive[l]) continue;
            sim->status_out[i0 + l] |= st[l];
            memcpy(pl.x_hat_out[l] + 6 * k, bl.b[l].x_hat, 6 * sizeof(double));
            pl.pwm_out[l][2 * k] = act[l].pwm[0];
            pl.pwm_out[l][2 * k + 1] = act[l].pwm[1];
            pl.u_out[l][2 * k] = act[l].volts[0];
            pl.u_out[l][2 * k + 1] = act[l].volts[1];
            pl.sigma_out[l][2 * k] = pl.sigma_out[l][2 * k + 1] = 0.0;
            if (k == n_steps) continue;
            queue[k % (delay[l] + 1)][0][l] = act[l].volts[0];
            queue[k % (delay[l] + 1)][1][l] = act[l].volts[1];
            /* the volts issued at k - delay (zero before the first) */
            for (j = 0; j < 2; ++j) {
                pl.u[j][l] = (k >= delay[l] ? queue[(k - delay[l]) % (delay[l] + 1)][j][l] : 0.0)
                    + (ol[l] ? ol[l][2 * k + j] : 0.0);
            }
            for (j = 0; j < 3; ++j) pl.d[j][l] = dl[l][(sim->disturbance ? 3 * k : 0) + j];
        }
        if (k == n_steps) break;
        if (own_periods) {
            double period[L];
            for (l = 0; l < L; ++l) period[l] = pr[l][k];
            plant_lanes_period_h(&pl, sim, kernel_h, k, 1, (size_t)k + 1, period);
        } else {
            plant_lanes_period(&pl, sim, kernel, k, 1, (size_t)k + 1, ss->periods ? ss->periods[k] : sim->dt);
        }
    }
}

typedef struct {
    const twip_rt_simulation *sim;
    const twip_rt_sensor_sim *ss;
    int next;                          /* the next trajectory to take (atomic) */
    lanes_kernel kernel;               /* NULL: the scalar path */
    lanes_kernel_h kernel_h;           /* one step per lane (periods_stride) */
} sensor_queue;

static void *simulate_sensor_worker(void *arg) {
    sensor_queue *q = arg;
    fp_mode mode = flush_subnormals();
    int i;
    if (q->kernel) {
        while ((i = __atomic_fetch_add(&q->next, TWIP_RT_LANES, __ATOMIC_RELAXED)) < q->sim->n_traj) {
            const int left = q->sim->n_traj - i;
            simulate_sensor_lanes(q->sim, q->ss, i, left < TWIP_RT_LANES ? left : TWIP_RT_LANES, q->kernel,
                                  q->kernel_h);
        }
    } else {
        while ((i = __atomic_fetch_add(&q->next, 1, __ATOMIC_RELAXED)) < q->sim->n_traj) {
            simulate_trajectory_sensors(q->sim, q->ss, i);
        }
    }
    restore_fp_mode(mode);
    return NULL;
}

/* twip_rt_simulate at the sensor level (sim->noise and sim->reference are not read; sim->lanes
 * takes the lane path on the physics plant).  Returns the number of threads used. */
int twip_rt_simulate_sensors(const twip_rt_simulation *sim, const twip_rt_sensor_sim *ss) {
    enum { MAX_THREADS = 256 };
    pthread_t threads[MAX_THREADS];
    sensor_queue q = {sim, ss, 0, NULL, NULL};
    int n = sim->n_threads < 1 ? 1 : sim->n_threads, started = 0, t, units = sim->n_traj;
    if (sim->lanes && sim->plant == TWIP_RT_PLANT_PHYSICS) {   /* the lane kernel is the physics model's */
        q.kernel = pick_lanes_kernel(TWIP_RT_PLANT_PHYSICS);
        q.kernel_h = pick_lanes_kernel_h();
        units = (sim->n_traj + TWIP_RT_LANES - 1) / TWIP_RT_LANES;
    }
    if (n > units) n = units;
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
        PUT(offsetof(twip_rt_sensor_sim, pwm_out)); PUT(offsetof(twip_rt_sensor_sim, periods));
        PUT(offsetof(twip_rt_sensor_sim, periods_stride));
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

/* Zero-phase filtering of records of different lengths by a cascade of second-order sections,
 * scipy.signal.sosfiltfilt's algorithm (padtype "odd", padlen = edge) on each record's finite
 * prefix: odd extension by `edge` samples at both ends, the forward pass from the initial
 * conditions zi * (first sample), the backward pass from zi * (last output), each section in
 * direct form II transposed with SciPy's operation order (scipy/signal/_sosfilt.pyx), so the
 * results are SciPy's bit for bit when compiled without floating-point contraction.
 * u (n_rec, m, channels), out (n_rec, channels, m) row-major (each channel's samples contiguous,
 * the layout SciPy returns along axis 0, so that numpy's reductions over them add in the same
 * order); ends[r] (edge < ends[r] <= m): the samples of record r filtered (out[r, :, :ends[r]];
 * the rest of out[r] is left as it was).  sos (n_sections, 6) with
 * a0 = 1 (n_sections <= 16), zi (n_sections, 2): sosfilt_zi(sos).  work: 8 * (m + 2 * edge) doubles.
 * Returns 0, or -1 if a record is too short or too long. */
#define SOS_LANES 4        /* signals filtered together (independent chains: the CPU overlaps them) */
#define SOS_MAX_SECTIONS 16

/* One pass over SOS_LANES interleaved signals x[k * SOS_LANES + l] of n samples each, from the
 * initial conditions zi * x[0]; each lane's operations are those of SciPy's loop, in its order. */
static void sos_pass(int n_sections, const double *sos, const double *zi, double *x, int n) {
    double z0[SOS_MAX_SECTIONS][SOS_LANES], z1[SOS_MAX_SECTIONS][SOS_LANES];
    int s, k, l;
    for (s = 0; s < n_sections; ++s)
        for (l = 0; l < SOS_LANES; ++l) {
            z0[s][l] = zi[2 * s] * x[l];
            z1[s][l] = zi[2 * s + 1] * x[l];
        }
    for (k = 0; k < n; ++k) {
        double x_cur[SOS_LANES];
        for (l = 0; l < SOS_LANES; ++l) x_cur[l] = x[(size_t)k * SOS_LANES + l];
        for (s = 0; s < n_sections; ++s) {
            const double *c = sos + 6 * s;
            for (l = 0; l < SOS_LANES; ++l) {
                double x_new = c[0] * x_cur[l] + z0[s][l];
                z0[s][l] = c[1] * x_cur[l] - c[4] * x_new + z1[s][l];
                z1[s][l] = c[2] * x_cur[l] - c[5] * x_new;
                x_cur[l] = x_new;
            }
        }
        for (l = 0; l < SOS_LANES; ++l) x[(size_t)k * SOS_LANES + l] = x_cur[l];
    }
}

int twip_rt_sosfiltfilt(int n_rec, int m, int channels, int n_sections, const double *sos, const double *zi,
                        int edge, const int *ends, const double *u, double *work, double *out) {
    int r, j, l, first_signal, n_signals = n_rec * channels;
    if (n_sections < 1 || n_sections > SOS_MAX_SECTIONS) return -1;
    for (r = 0; r < n_rec; ++r)
        if (ends[r] <= edge || ends[r] > m) return -1;
    /* signals (record, channel) in order, SOS_LANES consecutive ones of one length at a time */
    for (first_signal = 0; first_signal < n_signals;) {
        const int e = ends[first_signal / channels], n = e + 2 * edge;
        int lanes = 0;
        double *a = work, *b = work + (size_t)n * SOS_LANES;
        while (lanes < SOS_LANES && first_signal + lanes < n_signals
               && ends[(first_signal + lanes) / channels] == e) ++lanes;
        for (l = 0; l < SOS_LANES; ++l) {
            if (l >= lanes) {               /* an idle lane: zeros stay zeros */
                for (j = 0; j < n; ++j) a[(size_t)j * SOS_LANES + l] = 0.0;
                continue;
            }
            {
                const int sig = first_signal + l;
                const double *x = u + (size_t)(sig / channels) * m * channels + sig % channels;
                const double x0 = x[0], x_end = x[(size_t)(e - 1) * channels];
                for (j = 0; j < edge; ++j) a[(size_t)j * SOS_LANES + l] = 2 * x0 - x[(size_t)(edge - j) * channels];
                for (j = 0; j < e; ++j) a[(size_t)(edge + j) * SOS_LANES + l] = x[(size_t)j * channels];
                for (j = 0; j < edge; ++j)
                    a[(size_t)(edge + e + j) * SOS_LANES + l] = 2 * x_end - x[(size_t)(e - 2 - j) * channels];
            }
        }
        sos_pass(n_sections, sos, zi, a, n);
        for (j = 0; j < n; ++j)
            for (l = 0; l < SOS_LANES; ++l) b[(size_t)j * SOS_LANES + l] = a[(size_t)(n - 1 - j) * SOS_LANES + l];
        sos_pass(n_sections, sos, zi, b, n);
        for (l = 0; l < lanes; ++l) {
            const int sig = first_signal + l;
            double *y = out + ((size_t)(sig / channels) * channels + sig % channels) * m;
            for (j = 0; j < e; ++j) y[j] = b[(size_t)(n - 1 - edge - j) * SOS_LANES + l];
        }
        first_signal += lanes;
    }
    return 0;
}
