/* Compiled per-call math of the controllers, the same arithmetic as the numpy reference:
 *
 * - slow controller (controllers/dsc.py SlowController.output and .update, Eqs. 24-36), with
 *   the nominal rigid model of controllers/rigid.py FastRigidModel
 *   (M_ss = K0 + sum_p [Kc_p cos phi_p + Ks_p sin phi_p], phi = S q) and the fuzzy basis of
 *   controllers/fuzzy.py (Eqs. 30-31);
 * - fast controller (controllers/lqr.py FastController.output, Eqs. 14, 16, 57) with the
 *   slow-manifold model of controllers/rigid.py SlowManifoldModel;
 * - the dead-zone actuator (controllers/dead_zone.py actuator_output, Eqs. 13, 21).
 *
 * All constants (fits, gains, fuzzy centres) come from the numpy objects, packed once by
 * controllers/compiled.py; tests/test_kernels.py holds kernel and reference together.
 * Plain C99 and libm only, built with -ffp-contract=off (plant/native.py).
 */
#include <math.h>
#include <string.h>

#include "../plant/kernel_common.h"


/* ------------------------------------------------------------------ slow controller */
typedef struct {
    int n1;                  /* coordinates q0..qn */
    int P;                   /* angle pairs of the rigid model fit */
    const double *S;         /* P * n1: phi = S q */
    const double *K0;        /* n1 * n1 */
    const double *Kc;        /* P * n1 * n1 */
    const double *Ks;        /* P * n1 * n1 */
    int gamma;               /* fuzzy rules */
    int dim;                 /* fuzzy inputs, 4 n1: A = [q, dq, qd, dqd] */
    const double *centres;   /* gamma * dim */
    const double *inv2w2;    /* gamma * dim: 1 / (2 b^2) */
    double c1, c2, eta2, beta1, lambda1, lambda2;
    const double *beta2;     /* n1 */
    int use_approximator;
    double *work;            /* sr_slow_work_size(n1, P, gamma) doubles */
    /* NOT IN THE PAPER (controllers/dsc.py, off by default): tau_c,j -= robust_gain
     * tanh(sigma_j / robust_width), sigma = c1 s1 - robust_rate_weight v2d' / c1, on the joints
     * j = 1..n1-1 */
    int robust_term;
    double robust_gain, robust_width, robust_rate_weight;
} sr_slow;

SR_EXPORT int sr_slow_work_size(int n1, int P, int gamma)
{
    return 2 * P + n1 * n1 + 2 * P * n1 * n1 + 8 * n1 + 2 * gamma + 16;
}

/* O(A) of Eq. 30 in the log domain (max subtracted): positive, sums to one. */
static void fuzzy_basis(const sr_slow *C, const double *A, double *O)
{
    int k, j;
    double gmax = -HUGE_VAL, sum = 0.0;
    for (k = 0; k < C->gamma; k++) {
        double g = 0.0;
        for (j = 0; j < C->dim; j++) {
            const double d = A[j] - C->centres[k * C->dim + j];
            g -= d * d * C->inv2w2[k * C->dim + j];
        }
        O[k] = g;
        if (g > gmax) gmax = g;
    }
    for (k = 0; k < C->gamma; k++) {
        O[k] = exp(O[k] - gmax);
        sum += O[k];
    }
    for (k = 0; k < C->gamma; k++)
        O[k] /= sum;
}

/* tau_c of Eq. 34 from the state [v2d, W (gamma x n1), mu] and u = [q, dq, qd, dqd]. */
SR_EXPORT int sr_slow_output(const sr_slow *C, const double *state, const double *u, double *tau)
{
    const int n1 = C->n1, P = C->P;
    const double *q = u, *dq = u + n1, *qd = u + 2 * n1, *dqd = u + 3 * n1, *v2d = state;
    double *cs = C->work;                 /* 2 P: cos, sin phi */
    double *M = cs + 2 * P;               /* n1 n1 */
    double *D = M + n1 * n1;              /* P n1 n1: dM/dphi_p */
    double *rate = D + P * n1 * n1;       /* P: S dq */
    double *sw = rate + P;                /* P: S v2d */
    double *dv2d = sw + P;                /* n1 */
    double *O = dv2d + n1;                /* gamma */
    int p, i, j, k;

    for (p = 0; p < P; p++) {
        double phi = 0.0, r = 0.0, s = 0.0;
        for (k = 0; k < n1; k++) {
            phi += C->S[p * n1 + k] * q[k];
            r += C->S[p * n1 + k] * dq[k];
            s += C->S[p * n1 + k] * v2d[k];
        }
        cs[2 * p] = cos(phi);
        cs[2 * p + 1] = sin(phi);
        rate[p] = r;
        sw[p] = s;
    }
    for (i = 0; i < n1 * n1; i++) {
        double m = C->K0[i];
        for (p = 0; p < P; p++) {
            m += cs[2 * p] * C->Kc[p * n1 * n1 + i] + cs[2 * p + 1] * C->Ks[p * n1 * n1 + i];
            D[p * n1 * n1 + i] = cs[2 * p] * C->Ks[p * n1 * n1 + i] - cs[2 * p + 1] * C->Kc[p * n1 * n1 + i];
        }
        M[i] = m;
    }
    for (i = 0; i < n1; i++)
        dv2d[i] = ((dqd[i] - C->c1 * (q[i] - qd[i])) - v2d[i]) / C->eta2;      /* Eqs. 25-26 */
    /* h_ss(q, dq) v2d by Christoffel symbols: 1/2 (Mdot(dq) w + Mdot(w) dq - [dq^T dM/dq_k w]_k),
     * w = v2d, with dM/dq_k = sum_p S_pk D_p */
    for (i = 0; i < n1; i++) {
        double t = 0.0, mv = 0.0;
        for (p = 0; p < P; p++) {
            const double *Dp = D + p * n1 * n1;
            double a = 0.0, b = 0.0;
            for (j = 0; j < n1; j++) {
                a += Dp[i * n1 + j] * v2d[j];
                b += Dp[i * n1 + j] * dq[j];
            }
            t += rate[p] * a + sw[p] * b;
        }
        for (p = 0; p < P; p++) {
            const double *Dp = D + p * n1 * n1;
            double quad = 0.0;
            if (C->S[p * n1 + i] == 0.0) continue;
            for (j = 0; j < n1; j++)
                for (k = 0; k < n1; k++)
                    quad += dq[j] * Dp[j * n1 + k] * v2d[k];
            t -= C->S[p * n1 + i] * quad;
        }
        for (j = 0; j < n1; j++)
            mv += M[i * n1 + j] * dv2d[j];
        /* Eq. 34 */
        tau[i] = 0.5 * t + mv - C->c2 * (dq[i] - v2d[i]) - (q[i] - qd[i]);
    }
    if (C->use_approximator) {
        const double *W = state + n1, *mu = state + n1 + C->gamma * n1;
        fuzzy_basis(C, u, O);
        for (i = 0; i < n1; i++) {
            double s = 0.0;
            for (k = 0; k < C->gamma; k++)
                s += O[k] * W[k * n1 + i];
            tau[i] -= s + mu[i];
        }
    }
    if (C->robust_term)                   /* ours, not the paper's (controllers/dsc.py) */
        for (i = 1; i < n1; i++)
            tau[i] -= C->robust_gain * tanh((C->c1 * (q[i] - qd[i]) - C->robust_rate_weight * dv2d[i] / C->c1)
                                            / C->robust_width);
    return 0;
}

/* The state at t + h with the inputs held (SlowController.update, closed form).
 * consts = [e^{-h/eta2}, e^{-lambda1 h}, I(lambda1, 0), I(lambda1, 1/eta2),
 *           e^{-lambda2 h}, I(lambda2, 0), I(lambda2, 1/eta2)]. */
SR_EXPORT int sr_slow_update(const sr_slow *C, const double *state, const double *u, const double *consts,
                             double *out)
{
    const int n1 = C->n1, g = C->gamma;
    const double *q = u, *dq = u + n1, *qd = u + 2 * n1, *dqd = u + 3 * n1;
    const double ef = consts[0], eW = consts[1], IW0 = consts[2], IWr = consts[3];
    const double em = consts[4], Im0 = consts[5], Imr = consts[6];
    double *O = C->work, *a = O + g, *b = a + n1;
    int i, k;
    for (i = 0; i < n1; i++) {
        const double v2t = dqd[i] - C->c1 * (q[i] - qd[i]);          /* Eq. 25 */
        out[i] = v2t + (state[i] - v2t) * ef;                         /* Eq. 26, exact */
        a[i] = dq[i] - v2t;
        b[i] = v2t - state[i];
    }
    if (C->use_approximator) {
        const double *W = state + n1, *mu = state + n1 + g * n1;
        fuzzy_basis(C, u, O);
        for (k = 0; k < g; k++)
            for (i = 0; i < n1; i++)                                  /* Eq. 35, exact */
                out[n1 + k * n1 + i] = eW * W[k * n1 + i] + C->beta1 * (O[k] * (a[i] * IW0 + b[i] * IWr));
        for (i = 0; i < n1; i++)                                      /* Eq. 36, exact */
            out[n1 + g * n1 + i] = em * mu[i] + C->beta2[i] * (a[i] * Im0 + b[i] * Imr);
    } else {
        memcpy(out + n1, state + n1, sizeof(double) * (size_t)((g + 1) * n1));
    }
    return 0;
}

/* d/dt of the state (SlowController.derivatives: Eqs. 26, 35, 36), for the monolithic ODE. */
SR_EXPORT int sr_slow_derivatives(const sr_slow *C, const double *state, const double *u, double *d)
{
    const int n1 = C->n1, g = C->gamma;
    const double *q = u, *dq = u + n1, *qd = u + 2 * n1, *dqd = u + 3 * n1;
    double *O = C->work, *s2 = O + g;
    int i, k;
    for (i = 0; i < n1; i++) {
        const double v2t = dqd[i] - C->c1 * (q[i] - qd[i]);          /* Eq. 25 */
        d[i] = (v2t - state[i]) / C->eta2;                            /* Eq. 26 */
        s2[i] = dq[i] - state[i];                                     /* Eq. 27 */
    }
    if (C->use_approximator) {
        const double *W = state + n1, *mu = state + n1 + g * n1;
        fuzzy_basis(C, u, O);
        for (k = 0; k < g; k++)
            for (i = 0; i < n1; i++)                                  /* Eq. 35 */
                d[n1 + k * n1 + i] = C->beta1 * O[k] * s2[i] - C->lambda1 * W[k * n1 + i];
        for (i = 0; i < n1; i++)                                      /* Eq. 36 */
            d[n1 + g * n1 + i] = C->beta2[i] * s2[i] - C->lambda2 * mu[i];
    } else {
        memset(d + n1, 0, sizeof(double) * (size_t)((g + 1) * n1));
    }
    return 0;
}

/* The FMU's doStep: sr_slow_update into `scratch`; if every entry is finite the state takes it
 * (returns 0), else the state is left as it was and the first non-finite entry + 1 is returned. */
SR_EXPORT int sr_slow_step(const sr_slow *C, double *state, const double *u, const double *consts, double *scratch)
{
    const int n = (C->gamma + 2) * C->n1;
    int i;
    sr_slow_update(C, state, u, consts, scratch);
    for (i = 0; i < n; i++)
        if (!(fabs(scratch[i]) < HUGE_VAL)) return i + 1;      /* NaN or +-inf */
    memcpy(state, scratch, sizeof(double) * (size_t)n);
    return 0;
}

/* ------------------------------------------------------------------ fast controller */
typedef struct {
    int n1;                  /* rigid coordinates */
    int N;                   /* all coordinates; nd = N - n1 fast ones */
    int P;                   /* angle pairs of the slow-manifold fit */
    const double *S;         /* P * n1 */
    const double *coef;      /* (1 + 2P) * (N n1 + N n1 n1): fit of [M[:, :n1], C] */
    const double *K;         /* n1 * 2 nd: the LQR gain (may be rescheduled in place) */
    const double *inv_Ktilde;/* nd */
    double inv_eps, inv_eps2;
    double *work;            /* sr_fast_work_size(n1, N, P) doubles */
} sr_fast;

SR_EXPORT int sr_fast_work_size(int n1, int N, int P)
{
    return 1 + 2 * P + N * n1 + N * n1 * n1 + 2 * N + n1 * n1 + 2 * n1 + 16;
}

/* tau_f = -K P (Eq. 57), P = [delta/eps^2 - z_bar; delta'/eps], z_bar of Eq. 14 in the Schur form
 * K~^-1 [M_fs M_ss^-1 (c_s - tau_c) - c_f] at delta = 0. u = [x (N), x' (N), tau_c (n1)].
 * Returns 0, or 1 if M_ss is not positive definite. */
SR_EXPORT int sr_fast_output(const sr_fast *C, const double *u, double *tau_f)
{
    const int n1 = C->n1, N = C->N, P = C->P, nd = N - n1;
    const int nM = N * n1, ncoef = N * n1 + N * n1 * n1, nb = 1 + 2 * P;
    const double *q = u, *dq = u + N, *tau_c = u + 2 * N;
    double *b = C->work;              /* nb */
    double *y = b + nb;               /* ncoef */
    double *c = y + ncoef;            /* N */
    double *Pv = c + N;               /* 2 nd (<= 2 N) */
    double *L = Pv + 2 * N;           /* n1 n1 */
    double *ys = L + n1 * n1;         /* n1 */
    int p, i, j, k, m;

    b[0] = 1.0;
    for (p = 0; p < P; p++) {
        double phi = 0.0;
        for (k = 0; k < n1; k++)
            phi += C->S[p * n1 + k] * q[k];
        b[1 + p] = cos(phi);
        b[1 + P + p] = sin(phi);
    }
    for (m = 0; m < ncoef; m++) {
        double s = 0.0;
        for (p = 0; p < nb; p++)
            s += b[p] * C->coef[p * ncoef + m];
        y[m] = s;
    }
    /* c_i = sum_jk C_ijk dq_k dq_j */
    for (i = 0; i < N; i++) {
        double s = 0.0;
        for (j = 0; j < n1; j++) {
            double t = 0.0;
            for (k = 0; k < n1; k++)
                t += y[nM + (i * n1 + j) * n1 + k] * dq[k];
            s += t * dq[j];
        }
        c[i] = s;
    }
    /* y_s = M_ss^-1 (c_s - tau_c) by Cholesky */
    for (i = 0; i < n1; i++) {
        for (j = 0; j < n1; j++)
            L[i * n1 + j] = y[i * n1 + j];
        ys[i] = c[i] - tau_c[i];
    }
    if (sr_cholesky_solve(n1, L, ys) != 0)
        return 1;
    for (i = 0; i < nd; i++) {
        double s = 0.0, zbar;
        for (j = 0; j < n1; j++)
            s += y[(n1 + i) * n1 + j] * ys[j];
        zbar = (s - c[n1 + i]) * C->inv_Ktilde[i];
        Pv[i] = q[n1 + i] * C->inv_eps2 - zbar;                    /* p1 = z - z_bar (Eq. 16) */
        Pv[nd + i] = dq[n1 + i] * C->inv_eps;                      /* p2 = eps z' */
    }
    for (i = 0; i < n1; i++) {
        double s = 0.0;
        for (m = 0; m < 2 * nd; m++)
            s += C->K[i * 2 * nd + m] * Pv[m];
        tau_f[i] = -s;
    }
    return 0;
}

/* ------------------------------------------------------------------ dead-zone actuator */
typedef struct {
    int n1;                  /* channels; joints 1..n1-1 have a dead zone */
    const double *b_l, *b_r, *m_l, *m_r;   /* n1 - 1 each */
    int arrangement;         /* 0: slow command only (Eqs. 13, 19), 1: whole joint command */
} sr_dead_zone;

static double dead_zone(const sr_dead_zone *C, int j, double t)
{
    if (t <= C->b_l[j]) return C->m_l[j] * (t - C->b_l[j]);
    if (t >= C->b_r[j]) return C->m_r[j] * (t - C->b_r[j]);
    return 0.0;
}

/* tau from u = [tau_c (n1), tau_f (n1)] (Eq. 21 on the joints; the base channel has none). */
SR_EXPORT int sr_dead_zone_output(const sr_dead_zone *C, const double *u, double *tau)
{
    const int n1 = C->n1;
    const double *tc = u, *tf = u + n1;
    int i;
    tau[0] = tc[0] + tf[0];
    for (i = 1; i < n1; i++)
        tau[i] = C->arrangement == 0 ? dead_zone(C, i - 1, tc[i]) + tf[i] : dead_zone(C, i - 1, tc[i] + tf[i]);
    return 0;
}
