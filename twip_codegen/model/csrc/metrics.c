/* metrics.c: the robustness study's per-trajectory metrics (twip_codegen/sim/metrics.py,
 * study_metrics_batch) in one pass over each record, without the GIL.
 *
 * Each figure is the one the numpy functions of metrics.py compute (settling_time_batch,
 * np.nanmax, control_effort_batch, sign_changes_per_s_batch, rms_above_cutoff_batch), bit for bit:
 * the same IEEE operations in the same order (compiled with -ffp-contract=off), and every sum
 * numpy's pairwise summation (pairwise_sum below), so a figure does not depend on this path
 * (tests/test_metrics_study.py compares both on records with falls, short prefixes and noise).
 * Hand-written because numpy's passes over a batch of 10 s records cost about 30 ms per
 * controller and 50 robots (12 CPU-s of a 1000-robot study), this about 1 ms.
 *
 * Records are row-major and contiguous: x (n_rec, m, 6) states, u (n_rec, m, 2) voltages, at the
 * times t (m,).  A record's voltages end at their first non-finite sample (a fall); its
 * states are the settling time's only if all are finite. */
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

/* numpy's pairwise summation of n doubles a[i * stride] (numpy/_core/src/umath/loops_utils.h.src,
 * DOUBLE_pairwise_sum), which every numpy sum and mean along a contiguous axis uses: below 8
 * terms in order, up to 128 in 8 interleaved partial sums, beyond that the two halves (the
 * first a multiple of 8) summed apart. */
static double pairwise_sum(const double *a, ptrdiff_t n, ptrdiff_t stride) {
    if (n < 8) {
        double res = 0.0;
        ptrdiff_t i;
        for (i = 0; i < n; ++i) res += a[i * stride];
        return res;
    }
    if (n <= 128) {
        double r[8], res;
        ptrdiff_t i;
        int j;
        for (j = 0; j < 8; ++j) r[j] = a[j * stride];
        for (i = 8; i < n - (n % 8); i += 8)
            for (j = 0; j < 8; ++j) r[j] += a[(i + j) * stride];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; ++i) res += a[i * stride];
        return res;
    }
    {
        ptrdiff_t n2 = n / 2;
        n2 -= n2 % 8;
        return pairwise_sum(a, n2, stride) + pairwise_sum(a + n2 * stride, n - n2, stride);
    }
}

/* settling_time_batch of one finite signal y (m,) with final=None: the band `band` of the
 * largest deviation from the mean of the last `tail` samples. */
static double settling_time(const double *t, const double *y, int m, double band, int tail) {
    const double final = pairwise_sum(y + (m - tail), tail, 1) / (double)tail;
    double scale = 0.0, limit;
    int k, last;
    for (k = 0; k < m; ++k) {
        const double e = fabs(y[k] - final);
        scale = e > scale ? e : scale;
    }
    if (scale == 0.0) return 0.0;
    limit = band * scale;
    for (last = m - 1; last >= 0 && !(fabs(y[last] - final) > limit); --last) {}
    if (last < 0) return t[0];
    if (last >= m - 1 - (m / 20 > 1 ? m / 20 : 1)) return INFINITY;
    return t[last + 1 < m - 1 ? last + 1 : m - 1];
}

/* The sign of a voltage increment beyond the threshold: -1, 0 or +1. */
static int increment_sign(double du, double threshold) {
    return (du > threshold) - (du < -threshold);
}

/* Per record r: the settling times of x[:, 0] and x[:, 2] (inf where a state is not finite),
 * peak |x[:, 2]| (NaN ignored), the effort sum((u_L^2 + u_R^2) dt) (NaN terms 0), the voltage
 * increment's reversals per second (the larger channel; increments within `threshold` not
 * counted) and ends[r], the length of the finite prefix of u.  One pass over each record's
 * states and one over its voltages (a 10 s record at 1 kHz is 480 kB of states: several passes
 * would each read it from the last-level cache again); the rest over work (3 m doubles).
 * Returns 0, or -1 if m < 2 or tail is not in 1..m. */
int twip_rt_study_metrics(int n_rec, int m, const double *t, const double *x, const double *u,
                          double band, int tail, double threshold, double *position_settling,
                          double *angle_settling, double *peak_tilt, double *effort,
                          double *sign_changes, int *ends, double *work) {
    double *position = work, *angle = work + m, *power = work + 2 * (size_t)m;
    int r, k, c;
    if (m < 2 || tail < 1 || tail > m) return -1;
    for (r = 0; r < n_rec; ++r) {
        const double *xr = x + (size_t)6 * m * r, *ur = u + (size_t)2 * m * r;
        double peak = -INFINITY, span;
        int any = 0, finite_position = 1, finite_angle = 1, e = m, best = 0;
        int count[2] = {0, 0}, prev[2] = {0, 0};
        for (k = 0; k < m; ++k) {
            const double p = xr[(size_t)6 * k], a = xr[(size_t)6 * k + 2], v = fabs(a);
            position[k] = p;
            angle[k] = a;
            finite_position &= isfinite(p) != 0;
            finite_angle &= isfinite(a) != 0;
            if (v == v) {
                any = 1;
                peak = v > peak ? v : peak;
            }
        }
        position_settling[r] = finite_position ? settling_time(t, position, m, band, tail) : INFINITY;
        angle_settling[r] = finite_angle ? settling_time(t, angle, m, band, tail) : INFINITY;
        peak_tilt[r] = any ? peak : NAN;
        for (k = 0; k < m; ++k) {
            const double u0 = ur[2 * k], u1 = ur[2 * k + 1];
            if (k < m - 1) {
                double p = u0 * u0;
                p = p + u1 * u1;
                p = p * (t[k + 1] - t[k]);
                power[k] = isnan(p) ? 0.0 : p;
            }
            if (e < m) continue;
            if (!(isfinite(u0) && isfinite(u1))) {
                e = k;
                continue;
            }
            if (k == 0) continue;
            for (c = 0; c < 2; ++c) {  /* increment k - 1: both its samples finite */
                const int q = increment_sign(ur[2 * k + c] - ur[2 * (k - 1) + c], threshold);
                if (k > 1 && (q - prev[c] == 2 || q - prev[c] == -2)) ++count[c];
                prev[c] = q;
            }
        }
        effort[r] = pairwise_sum(power, m - 1, 1);
        ends[r] = e;
        best = count[1] > count[0] ? count[1] : count[0];
        span = t[e - 1 > 0 ? e - 1 : 0] - t[0];
        sign_changes[r] = (e >= 3 && span > 0) ? (double)best / span : 0.0;
    }
    return 0;
}

/* ---- rms above the cutoff: scipy.signal.sosfiltfilt over each finite prefix ----------------
 * The algorithm of runtime.c's twip_rt_sosfiltfilt (SciPy's: odd extension by `edge` samples,
 * initial conditions zi times the first sample, forward, then backward from the end; each section
 * in direct form II transposed in SciPy's operation order), GROUP signals at a time in vector
 * registers (GCC vector extensions: on each lane the operations of the scalar loop).  The
 * backward pass runs in place from the last row (no reversed copy), so the filtered signal ends
 * up in forward order in rows edge .. edge + e - 1, where the sums of squares read it. */
#define GROUP 8
#define MAX_SECTIONS 16

typedef double vec4 __attribute__((vector_size(32)));

/* macros, not functions: a vec4 passed by value changes the ABI between the clones */
#define LOAD4(v, p) memcpy(&(v), (p), sizeof(vec4))
#define STORE4(p, v) memcpy((p), &(v), sizeof(vec4))
#define SPLAT4(a) ((vec4){(a), (a), (a), (a)})

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define CLONES __attribute__((target_clones("avx2", "default")))
#else
#define CLONES
#endif

/* One pass over GROUP interleaved signals, rows s + k * step (step = +-GROUP) for k < n, in place. */
CLONES static void sos_pass(int n_sections, const double *sos, const double *zi, double *s, int n, ptrdiff_t step) {
    vec4 z0[MAX_SECTIONS][2], z1[MAX_SECTIONS][2];
    int j, k, h;
    for (j = 0; j < n_sections; ++j)
        for (h = 0; h < 2; ++h) {
            vec4 first;
            LOAD4(first, s + 4 * h);
            z0[j][h] = SPLAT4(zi[2 * j]) * first;
            z1[j][h] = SPLAT4(zi[2 * j + 1]) * first;
        }
    for (k = 0; k < n; ++k) {
        double *row = s + k * step;
        vec4 a, b;
        LOAD4(a, row);
        LOAD4(b, row + 4);
        for (j = 0; j < n_sections; ++j) {
            const double *c = sos + 6 * j;
            const vec4 c0 = SPLAT4(c[0]), c1 = SPLAT4(c[1]), c2 = SPLAT4(c[2]);
            const vec4 c4 = SPLAT4(c[4]), c5 = SPLAT4(c[5]);
            const vec4 na = c0 * a + z0[j][0], nb = c0 * b + z0[j][1];
            z0[j][0] = c1 * a - c4 * na + z1[j][0];
            z0[j][1] = c1 * b - c4 * nb + z1[j][1];
            z1[j][0] = c2 * a - c5 * na;
            z1[j][1] = c2 * b - c5 * nb;
            a = na;
            b = nb;
        }
        STORE4(row, a);
        STORE4(row + 4, b);
    }
}

/* pairwise_sum of the squares of each lane of n rows s + k * GROUP, all lanes at once (each
 * lane's additions those of pairwise_sum over the squares: numpy's sum of y**2). */
CLONES static void pairwise_squares(const double *s, ptrdiff_t n, double *out) {
    vec4 res[2];
    int h, j;
    if (n < 8) {
        ptrdiff_t i;
        res[0] = res[1] = SPLAT4(0.0);
        for (i = 0; i < n; ++i)
            for (h = 0; h < 2; ++h) {
                vec4 v;
                LOAD4(v, s + i * GROUP + 4 * h);
                res[h] += v * v;
            }
    } else if (n <= 128) {
        vec4 r[8][2];
        ptrdiff_t i;
        for (j = 0; j < 8; ++j)
            for (h = 0; h < 2; ++h) {
                vec4 v;
                LOAD4(v, s + j * GROUP + 4 * h);
                r[j][h] = v * v;
            }
        for (i = 8; i < n - (n % 8); i += 8)
            for (j = 0; j < 8; ++j)
                for (h = 0; h < 2; ++h) {
                    vec4 v;
                    LOAD4(v, s + (i + j) * GROUP + 4 * h);
                    r[j][h] += v * v;
                }
        for (h = 0; h < 2; ++h)
            res[h] = ((r[0][h] + r[1][h]) + (r[2][h] + r[3][h])) + ((r[4][h] + r[5][h]) + (r[6][h] + r[7][h]));
        for (; i < n; ++i)
            for (h = 0; h < 2; ++h) {
                vec4 v;
                LOAD4(v, s + i * GROUP + 4 * h);
                res[h] += v * v;
            }
    } else {
        ptrdiff_t n2 = n / 2;
        double left[GROUP], right[GROUP];
        n2 -= n2 % 8;
        pairwise_squares(s, n2, left);
        pairwise_squares(s + n2 * GROUP, n - n2, right);
        for (j = 0; j < GROUP; ++j) out[j] = left[j] + right[j];
        return;
    }
    STORE4(out, res[0]);
    STORE4(out + 4, res[1]);
}

/* rms[r] = max over the 2 channels of sqrt(mean(y^2)), y the zero-phase high-pass of u[r, :ends[r], ch]
 * with design[r]'s sections (sos[design[r]] (n_sections, 6), a0 = 1; zi[design[r]] (n_sections, 2):
 * sosfilt_zi), as rms_above_cutoff_batch; rms[r] = 0 where design[r] < 0.  Returns 0, -1 for a
 * prefix of at most `edge` or more than m samples or too many sections, -2 if out of memory. */
int twip_rt_study_rms(int n_rec, int m, const double *u, const int *ends, const int *design, int n_sections,
                      const double *sos, const double *zi, int edge, double *rms) {
    const int n_signals = 2 * n_rec;
    int *done, sig, r, j, l;
    double *a, *value;
    if (n_sections < 1 || n_sections > MAX_SECTIONS) return -1;
    for (r = 0; r < n_rec; ++r) {
        rms[r] = 0.0;
        if (design[r] >= 0 && (ends[r] <= edge || ends[r] > m)) return -1;
    }
    a = malloc(sizeof(double) * ((size_t)GROUP * (m + 2 * edge) + n_signals));
    done = calloc((size_t)n_signals + 1, sizeof(int));
    if (!a || !done) {
        free(a);
        free(done);
        return -2;
    }
    value = a + (size_t)GROUP * (m + 2 * edge);
    for (sig = 0; sig < n_signals; ++sig) {
        const double *x[GROUP];
        double sums[GROUP];
        int members[GROUP], lanes = 0, other, e, n, d;
        if (done[sig] || design[sig / 2] < 0) continue;
        e = ends[sig / 2];
        d = design[sig / 2];
        n = e + 2 * edge;
        for (other = sig; other < n_signals && lanes < GROUP; ++other)   /* signals of one length and design */
            if (!done[other] && design[other / 2] == d && ends[other / 2] == e) {
                members[lanes++] = other;
                done[other] = 1;
            }
        for (l = 0; l < GROUP; ++l)    /* an idle lane filters zeros (a copy of signal 0's rows, zeroed) */
            x[l] = u + (size_t)(members[l < lanes ? l : 0] / 2) * m * 2 + members[l < lanes ? l : 0] % 2;
        for (j = 0; j < edge; ++j)     /* the odd extension, row by row: the head, the signal, the tail */
            for (l = 0; l < GROUP; ++l) a[(size_t)j * GROUP + l] = 2 * x[l][0] - x[l][(size_t)(edge - j) * 2];
        for (j = 0; j < e; ++j)
            for (l = 0; l < GROUP; ++l) a[(size_t)(edge + j) * GROUP + l] = x[l][(size_t)j * 2];
        for (j = 0; j < edge; ++j)
            for (l = 0; l < GROUP; ++l)
                a[(size_t)(edge + e + j) * GROUP + l] = 2 * x[l][(size_t)(e - 1) * 2] - x[l][(size_t)(e - 2 - j) * 2];
        for (j = 0; j < n && lanes < GROUP; ++j)
            for (l = lanes; l < GROUP; ++l) a[(size_t)j * GROUP + l] = 0.0;
        sos_pass(n_sections, sos + (size_t)6 * n_sections * d, zi + (size_t)2 * n_sections * d, a, n, GROUP);
        sos_pass(n_sections, sos + (size_t)6 * n_sections * d, zi + (size_t)2 * n_sections * d,
                 a + (size_t)(n - 1) * GROUP, n, -GROUP);
        pairwise_squares(a + (size_t)edge * GROUP, e, sums);
        for (l = 0; l < lanes; ++l) value[members[l]] = sqrt(sums[l] / (double)e);
    }
    for (r = 0; r < n_rec; ++r) {      /* the larger channel; NaN wins, as numpy's max */
        const double v0 = value[2 * r], v1 = value[2 * r + 1];
        if (design[r] >= 0) rms[r] = (isnan(v0) || isnan(v1)) ? NAN : (v1 > v0 ? v1 : v0);
    }
    free(a);
    free(done);
    return 0;
}
