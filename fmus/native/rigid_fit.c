/* The controllers' trigonometric fits of the plant at delta = 0 (rigid_fit.h). */
#include <math.h>
#include <string.h>

#include "linalg.h"
#include "rigid_fit.h"

SR_EXPORT int sr_angle_pairs(int n1) { return n1 > 0 ? n1 * (n1 - 1) / 2 : 0; }
SR_EXPORT int sr_angle_samples(int n1) { return 4 * (2 * sr_angle_pairs(n1) + 1) + 4; }

static unsigned long long splitmix64(unsigned long long *s)
{
    unsigned long long z = (*s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

SR_EXPORT int sr_angle_design(int n1, unsigned long long seed, double *S, double *Q)
{
    const double pi = 3.14159265358979323846;
    const int P = sr_angle_pairs(n1), ns = sr_angle_samples(n1);
    int a, b, p = 0, i;
    unsigned long long state = seed;
    if (n1 < 1) return SR_FIT_BAD_INPUT;
    memset(S, 0, sizeof(double) * (size_t)P * (size_t)n1);
    for (a = 0; a < n1; a++)
        for (b = a + 1; b < n1; b++, p++)
            for (i = a + 1; i <= b; i++) S[p * n1 + i] = 1.0;      /* theta_b - theta_a = q_{a+1} + .. + q_b */
    if (Q)
        for (i = 0; i < ns * n1; i++)
            Q[i] = -pi + 2.0 * pi * ((double)(splitmix64(&state) >> 11) * 0x1.0p-53);
    return SR_FIT_OK;
}

/* X (ns x (1 + 2P)) = [1, cos(S q), sin(S q)] at the samples */
static void design_matrix(int n1, const double *S, const double *Q, double *X)
{
    const int P = sr_angle_pairs(n1), ns = sr_angle_samples(n1), c = 1 + 2 * P;
    int s, p, i;
    for (s = 0; s < ns; s++) {
        X[s * c] = 1.0;
        for (p = 0; p < P; p++) {
            double phi = 0.0;
            for (i = 0; i < n1; i++) phi += S[p * n1 + i] * Q[s * n1 + i];
            X[s * c + 1 + p] = cos(phi);
            X[s * c + 1 + P + p] = sin(phi);
        }
    }
}

/* least squares X coef = Y (X ns x c, Y ns x m; both kept): coef (c x m) into `coef`;
 * max |X coef - Y| per column into colres (m). tmpX: ns c, tmpY: ns m. */
static int fit(int ns, int c, int m, const double *X, const double *Y, double *coef, double *colres, double *tmpX,
               double *tmpY)
{
    int i, j, k;
    memcpy(tmpX, X, sizeof(double) * (size_t)ns * (size_t)c);
    memcpy(tmpY, Y, sizeof(double) * (size_t)ns * (size_t)m);
    if (sr_lstsq(ns, c, tmpX, m, tmpY) != 0) return SR_FIT_SINGULAR;
    memcpy(coef, tmpY, sizeof(double) * (size_t)c * (size_t)m);
    for (j = 0; j < m; j++) colres[j] = 0.0;
    for (i = 0; i < ns; i++)
        for (j = 0; j < m; j++) {
            double r = -Y[i * m + j];
            for (k = 0; k < c; k++) r += X[i * c + k] * coef[k * m + j];
            r = fabs(r);
            if (!(r <= colres[j])) colres[j] = r;
        }
    return SR_FIT_OK;
}

SR_EXPORT int sr_rigid_fit_work_size(int n1, int N)
{
    const int P = sr_angle_pairs(n1), ns = sr_angle_samples(n1), c = 1 + 2 * P, m = n1 * n1;
    if (n1 < 1 || N < n1) return 0;
    return P * n1 + ns * n1 + 2 * ns * c + 2 * ns * m + c * m + m + N * N + 3 * N;
}

SR_EXPORT int sr_rigid_fit(int n1, int N, sr_mass_fn mass, void *ctx, unsigned long long seed, double *K0,
                           double *Kc, double *Ks, double *residual, double *work)
{
    const int P = sr_angle_pairs(n1), ns = sr_angle_samples(n1), c = 1 + 2 * P, m = n1 * n1;
    double *S, *Q, *X, *tX, *Y, *tY, *coef, *colres, *M, *x, *v, *cv, scale = 0.0, res = 0.0;
    int s, i, j, code;
    if (n1 < 1 || N < n1 || mass == NULL) return SR_FIT_BAD_INPUT;
    S = work; Q = S + P * n1; X = Q + ns * n1; tX = X + ns * c; Y = tX + ns * c; tY = Y + ns * m;
    coef = tY + ns * m; colres = coef + c * m; M = colres + m; x = M + N * N; v = x + N; cv = v + N;
    sr_angle_design(n1, seed, S, Q);
    design_matrix(n1, S, Q, X);
    memset(x, 0, sizeof(double) * (size_t)N);
    memset(v, 0, sizeof(double) * (size_t)N);
    for (s = 0; s < ns; s++) {                       /* Y_s = M_ss(q_s).ravel() */
        for (i = 0; i < n1; i++) x[i] = Q[s * n1 + i];
        if (mass(ctx, x, v, M, cv) != 0 || !sr_all_finite(N * N, M)) return SR_FIT_PLANT;
        for (i = 0; i < n1; i++)
            for (j = 0; j < n1; j++) {
                Y[s * m + i * n1 + j] = M[i * N + j];
                if (fabs(M[i * N + j]) > scale) scale = fabs(M[i * N + j]);
            }
    }
    if ((code = fit(ns, c, m, X, Y, coef, colres, tX, tY)) != SR_FIT_OK) return code;
    for (j = 0; j < m; j++)
        if (!(colres[j] <= res)) res = colres[j];
    res = scale > 0.0 ? res / scale : res;
    if (residual) *residual = res;
    if (!(res <= 1e-10)) return SR_FIT_RESIDUAL;
    memcpy(K0, coef, sizeof(double) * (size_t)m);
    memcpy(Kc, coef + m, sizeof(double) * (size_t)P * (size_t)m);
    memcpy(Ks, coef + (1 + P) * m, sizeof(double) * (size_t)P * (size_t)m);
    return SR_FIT_OK;
}

SR_EXPORT int sr_manifold_fit_work_size(int n1, int N)
{
    const int P = sr_angle_pairs(n1), ns = sr_angle_samples(n1), c = 1 + 2 * P, m = N * n1 + N * n1 * n1;
    if (n1 < 1 || N < n1) return 0;
    return P * n1 + ns * n1 + 2 * ns * c + 2 * ns * m + m + N * N + 3 * N + n1 * N;
}

SR_EXPORT int sr_manifold_fit(int n1, int N, sr_mass_fn mass, void *ctx, unsigned long long seed, double *coef,
                              double *residual, double *work)
{
    const int P = sr_angle_pairs(n1), ns = sr_angle_samples(n1), c = 1 + 2 * P, nM = N * n1;
    const int m = nM + N * n1 * n1;
    double *S, *Q, *X, *tX, *Y, *tY, *colres, *M, *x, *v, *cv, *single;
    double scale_M = 0.0, scale_c = 0.0, rM = 0.0, rc = 0.0, r;
    int s, i, j, k, code;
    if (n1 < 1 || N < n1 || mass == NULL) return SR_FIT_BAD_INPUT;
    S = work; Q = S + P * n1; X = Q + ns * n1; tX = X + ns * c; Y = tX + ns * c; tY = Y + ns * m;
    colres = tY + ns * m; M = colres + m; x = M + N * N; v = x + N; cv = v + N; single = cv + N;
    sr_angle_design(n1, seed, S, Q);
    design_matrix(n1, S, Q, X);
    memset(x, 0, sizeof(double) * (size_t)N);
    for (s = 0; s < ns; s++) {
        double *y = Y + (size_t)s * (size_t)m, *cq = y + nM;      /* cq (N, n1, n1) */
        for (i = 0; i < n1; i++) x[i] = Q[s * n1 + i];
        memset(v, 0, sizeof(double) * (size_t)N);
        if (mass(ctx, x, v, M, cv) != 0 || !sr_all_finite(N * N, M)) return SR_FIT_PLANT;
        for (i = 0; i < N; i++)
            for (j = 0; j < n1; j++) y[i * n1 + j] = M[i * N + j];
        for (j = 0; j < n1; j++) {                   /* c(x, e_j): the diagonal C_i,jj */
            memset(v, 0, sizeof(double) * (size_t)N);
            v[j] = 1.0;
            if (mass(ctx, x, v, M, single + j * N) != 0 || !sr_all_finite(N, single + j * N)) return SR_FIT_PLANT;
            for (i = 0; i < N; i++) cq[(i * n1 + j) * n1 + j] = single[j * N + i];
        }
        for (j = 0; j < n1; j++)                     /* (c(e_j + e_k) - c(e_j) - c(e_k)) / 2 */
            for (k = j + 1; k < n1; k++) {
                memset(v, 0, sizeof(double) * (size_t)N);
                v[j] = 1.0;
                v[k] = 1.0;
                if (mass(ctx, x, v, M, cv) != 0 || !sr_all_finite(N, cv)) return SR_FIT_PLANT;
                for (i = 0; i < N; i++) {
                    const double cjk = 0.5 * (cv[i] - single[j * N + i] - single[k * N + i]);
                    cq[(i * n1 + j) * n1 + k] = cq[(i * n1 + k) * n1 + j] = cjk;
                }
            }
        for (i = 0; i < nM; i++)
            if (fabs(y[i]) > scale_M) scale_M = fabs(y[i]);
        for (i = nM; i < m; i++)
            if (fabs(y[i]) > scale_c) scale_c = fabs(y[i]);
    }
    if ((code = fit(ns, c, m, X, Y, coef, colres, tX, tY)) != SR_FIT_OK) return code;
    for (j = 0; j < m; j++) {
        if (j < nM) { if (!(colres[j] <= rM)) rM = colres[j]; }
        else if (!(colres[j] <= rc)) rc = colres[j];
    }
    if (scale_c < 1e-300) scale_c = 1e-300;
    r = rM / scale_M > rc / scale_c ? rM / scale_M : rc / scale_c;
    if (!(scale_M > 0.0)) r = NAN;
    if (residual) *residual = r;
    if (!(r <= 1e-9)) return SR_FIT_RESIDUAL;
    return SR_FIT_OK;
}

SR_EXPORT const char *sr_fit_message(int code)
{
    switch (code) {
    case SR_FIT_OK: return "ok";
    case SR_FIT_BAD_INPUT: return "bad input (sizes, or no plant callback)";
    case SR_FIT_SINGULAR: return "the fit's design matrix has dependent columns";
    case SR_FIT_RESIDUAL: return "the trigonometric basis does not fit (residual above the bound)";
    case SR_FIT_PLANT: return "the plant's mass matrix or velocity terms failed or are not finite";
    default: return "unknown fit code";
    }
}
