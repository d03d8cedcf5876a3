/*
 * msw_ref.c - playmap's base MSW per-sample loop in plain C (the reference for kernel speed).
 *
 * The same loop as playmap.kernels.msw._run_base (what run_msw runs for the base model):
 * the delay lines (power-of-two rings for the caller) held interleaved in one linear buffer,
 * chunk by chunk, with the ring's history copied in front of each chunk (so a Lagrange-3
 * read is one index without a wrap and four loads),
 * Lagrange-3 fractional reads, one-pole loss filters at both ends, the hyperbolic friction
 * law's largest root, the stick/slip hysteresis rule, the online slip bookkeeping of early
 * stopping, and the four recorded outputs. The solve works with fy = f Y (the velocity the
 * friction force adds at the bow): sticking fy = x0, slipping fy = sign (|x0| - D) by the root
 * equation, so no division is left in the loop. Finiteness of v and f is tested on the
 * recorded outputs once, at the end.
 *
 * It takes exactly the arguments of run_msw (the KernelInputs of playmap.physics.model.prepare
 * plus the zeroed buffers and outputs), in the same order, with every array passed as a
 * pointer and the sample count first. Arithmetic is written in the kernel's order, so when
 * compiled without floating-point contraction (-ffp-contract=off, no -ffast-math) it
 * reproduces the numba kernel's results bit for bit.
 *
 * Returns the number of samples simulated, MSW_NONFINITE (-1) if the state became
 * non-finite, or MSW_UNSUPPORTED (-2) for inputs outside the base model (torsion, thermal
 * friction or scaling, dispersion, contact growth, hair compliance, a non-hyperbolic law,
 * no recording).
 *
 * Build: gcc -O3 -march=native -ffp-contract=off -fno-math-errno -shared -fPIC \
 *            -o libmsw_ref.so msw_ref.c -lm
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MSW_NONFINITE (-1)
#define MSW_UNSUPPORTED (-2)
#define HYPERBOLIC 0

/* playmap.kernels.msw._es_slip / _es_stop: es[0:8] ring of the last slip times, es[8] slips
 * seen, es[9] the pattern's slips per period m (0: none), es[10] consecutive slips fitting
 * that pattern, es[11] time of the last slip. */
static inline void es_slip(double *es, int64_t t, double period, double tol)
{
    int64_t n = (int64_t)es[8];
    es[n % 8] = (double)t;
    n += 1;
    es[8] = (double)n;
    int64_t m_found = 0;
    for (int64_t m = 1; m < 5; ++m) {
        if (n > m && fabs((double)t - es[(n - 1 - m) % 8] - period) < tol * period) {
            m_found = m;
            break;
        }
    }
    if (m_found > 0 && m_found == (int64_t)es[9])
        es[10] += 1.0;
    else
        es[10] = m_found > 0 ? 1.0 : 0.0;
    es[9] = (double)m_found;
    es[11] = (double)t;
}

static inline int es_stop(const double *es, int64_t t, int64_t stop_periods, int64_t stop_other,
                          int64_t min_stop, int64_t min_stop_h, double period)
{
    if ((int64_t)es[9] == 1 && es[10] >= (double)stop_periods && t >= min_stop_h)
        return 1;
    return t >= min_stop && (double)t - es[11] > (double)stop_other * period;
}

static int all_finite(const double *x, int64_t n)
{
    for (int64_t i = 0; i < n; ++i)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

int64_t msw_ref(
    int64_t n_total,
    const double *restrict bow_speed,
    const double *restrict bow_force,
    double z0,
    const int64_t *restrict ints,
    const double *restrict reals,
    const double *restrict h_bridge,
    const double *restrict h_nut,
    const double *restrict h_tb,        /* unused: base model */
    const double *restrict h_tn,        /* unused */
    const double *restrict fparams,
    const double *restrict tparams,     /* unused */
    const double *restrict heat_decay,  /* unused */
    const double *restrict heat_gain,   /* unused */
    double *restrict buf_a,
    double *restrict buf_b,
    double *restrict buf_n,
    double *restrict buf_tb,            /* unused */
    double *restrict buf_tn,            /* unused */
    double *restrict heat_state,        /* unused */
    double *restrict ap_state,          /* unused */
    double *restrict out_bridge,
    double *restrict out_v,
    double *restrict out_f,
    int8_t *restrict out_stuck,
    double *restrict out_temp,          /* unused */
    double *restrict out_hair)          /* unused */
{
    (void)h_tb; (void)h_tn; (void)tparams; (void)heat_decay; (void)heat_gain;
    (void)buf_tb; (void)buf_tn; (void)heat_state; (void)ap_state; (void)out_temp;
    (void)out_hair;

    const int64_t mask = ints[0];
    const int64_t n_tb = ints[1];
    const int64_t m_b = ints[2];
    const int64_t m_n = ints[3];
    const int64_t code = ints[4];
    const int64_t stop_periods = ints[12];
    const int64_t min_stop = ints[13];
    const int64_t record = ints[14];
    const int64_t min_stop_h = ints[15];
    const int64_t stop_other = ints[16];
    /* thermal_mode, torsion, n_allpass, contact_growth, hair_mode must be off */
    if (code != HYPERBOLIC || ints[5] != 0 || ints[6] != 0 || ints[9] != 0 || ints[10] != 0
        || ints[11] != 0 || record != 1)
        return MSW_UNSUPPORTED;

    const double nb0_b = -reals[0], a1_b = reals[1];
    const double nb0_n = -reals[2], a1_n = reals[3];
    const double period = reals[16];
    const double stop_tol = reals[17];
    /* the ends' DC restoration (playmap.physics.string.ReflectionFilter): y = g y1 + (1 - g) s */
    const double g_b = reals[18], g_n = reals[19], p_b = reals[20], p_n = reals[21];
    const double gs_b = 1.0 - g_b, gs_n = 1.0 - g_n, ps_b = 1.0 - p_b, ps_n = 1.0 - p_n;
    const double hb0 = h_bridge[0], hb1 = h_bridge[1], hb2 = h_bridge[2], hb3 = h_bridge[3];
    const double hn0 = h_nut[0], hn1 = h_nut[1], hn2 = h_nut[2], hn3 = h_nut[3];

    const double y_trans = 0.5 / z0;
    const double y_str = y_trans + 0.0;
    const double inv_y = 1.0 / y_str;

    /* hyperbolic law: mu(s) = mu_d + (mu_s - mu_d) v0 / (v0 + s) */
    const double mu_s = fparams[0], mu_d = fparams[1], v0 = fparams[2];
    const double mu_s_curve = mu_d + (mu_s - mu_d) * v0 / (v0 + 0.0);
    const double mu_s_y = mu_s_curve * y_str; /* the sticking limit on |x0| is mu_s Y F */
    const double v4 = 4.0 * v0;

    /* the lines interleaved in one linear buffer, chunk by chunk: position p of line L at
     * lin[4 p + L] (0 a, 1 n, 2 b); positions 0 .. h-1 hold the h samples before the chunk,
     * sample t of the chunk starting at t0 sits at position h + t - t0 (no wrap in the loop) */
    const int64_t h = mask + 1, chunk = 4 * h;
    double *lin = malloc(sizeof(double) * (size_t)(4 * (h + chunk)));
    if (lin == NULL)
        return MSW_UNSUPPORTED;
    for (int64_t i = 0; i < h; ++i) { /* position i: sample i - h, at ring index i */
        lin[4 * i] = buf_a[i];
        lin[4 * i + 1] = buf_n[i];
        lin[4 * i + 2] = buf_b[i];
    }
    const int64_t off_b = 4 * (m_b + 2), off_n = 4 * (m_n + 2), off_a = 4 * n_tb;

    double rb = 0.0, rb1 = 0.0, sb = 0.0, wn = 0.0, wn1 = 0.0, sn = 0.0;
    int64_t slip_dir = 0; /* 0 sticking, else the sign of x0 while slipping */
    double es[12] = {0.0};
    es[11] = -1.0;

    int64_t n_done = n_total, t0 = 0, t1 = 0;
    for (;;) {
        t1 = t0 + chunk < n_total ? t0 + chunk : n_total;
        const int64_t qoff = 4 * (h - t0); /* sample t at position t + h - t0 */
        for (int64_t t = t0; t < t1; ++t) {
            const double vb = bow_speed[t];
            const double fb = bow_force[t];
            const int64_t q = 4 * t + qoff;

            /* 1. incoming waves (the newest bridge-side tap enters x0 last) */
            const int64_t ib = q - off_b;
            const double xb = lin[ib + 14];
            const double wb_r = (hb3 * lin[ib + 2] + hb2 * lin[ib + 6]) + hb1 * lin[ib + 10];
            const double wb = wb_r + hb0 * xb;
            const int64_t in = q - off_n;
            const double x_n
                = ((hn3 * lin[in + 1] + hn2 * lin[in + 5]) + hn1 * lin[in + 9]) + hn0 * lin[in + 13];
            wn1 = nb0_n * x_n + a1_n * wn1;
            sn = p_n * sn + ps_n * wn1;
            wn = g_n * wn1 + gs_n * sn;
            const double vh = wb + wn;

            /* 2. friction solve with the hysteresis rule */
            const double x0 = ((vb - wn) - wb_r) - hb0 * xb;
            const double ax = fabs(x0);
            const int64_t direction = x0 >= 0.0 ? 1 : -1;
            int go_slip = 1;
            if (direction != slip_dir)
                go_slip = ax > mu_s_y * fb;
            double fy = x0;
            int slipping = 0;
            if (go_slip) { /* largest root D = s/2 - b/2 of D + k mu(D) = ax */
                const double kk = y_str * fb;
                const double b = (v0 + kk * mu_d) - ax;
                const double s = sqrt(b * b - v4 * (kk * mu_s - ax)); /* NaN: no root */
                if (s > b) {
                    /* sign (ax - D), |.| in [0, the static level] (exactly 0 without bow force) */
                    const double m0 = fma(-0.5, s, ax + 0.5 * b); /* s/2 is exact */
                    const double m = m0 > 0.0 ? m0 : 0.0;
                    const double lim = kk * mu_s;
                    slipping = 1;
                    fy = copysign(lim < m ? lim : m, x0);
                }
            }
            if (slipping) {
                if (slip_dir == 0 && stop_periods > 0) /* stick -> slip transition */
                    es_slip(es, t, period, stop_tol);
                slip_dir = direction;
            } else {
                slip_dir = 0;
            }
            const double f = fy * inv_y;
            const double v = vh + fy;

            /* 3. outgoing waves; bridge reflection */
            const double un = wb + fy;
            lin[q] = wn + fy;
            lin[q + 1] = un;
            const double a = lin[q - off_a];
            rb1 = nb0_b * a + a1_b * rb1;
            sb = p_b * sb + ps_b * rb1;
            rb = g_b * rb1 + gs_b * sb;
            lin[q + 2] = rb;

            /* 4. outputs */
            out_bridge[t] = z0 * (a - rb);
            out_v[t] = v;
            out_f[t] = f;
            out_stuck[t] = slip_dir == 0 ? 1 : 0;

            /* early stop: a settled pattern (see playmap.kernels.msw._es_stop) */
            if (stop_periods > 0
                && es_stop(es, t, stop_periods, stop_other, min_stop, min_stop_h, period)) {
                n_done = t + 1;
                break;
            }
        }
        if (n_done < n_total || t1 >= n_total)
            break;
        /* the chunk's last h positions become the next one's history */
        memcpy(lin, lin + 4 * (t1 - t0), sizeof(double) * (size_t)(4 * h));
        t0 = t1;
    }
    /* positions p0 .. p0 + mask hold samples n_done - h .. n_done - 1 */
    const int64_t p0 = n_done - t0;
    for (int64_t i = 0; i <= mask; ++i) {
        const int64_t j = (n_done + i) & mask, q = 4 * (p0 + i);
        buf_a[j] = lin[q];
        buf_n[j] = lin[q + 1];
        buf_b[j] = lin[q + 2];
    }
    free(lin);
    if (!all_finite(out_v, n_done) || !all_finite(out_f, n_done))
        return MSW_NONFINITE;
    return n_done;
}
