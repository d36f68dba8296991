/* The fast controller's LQR designs (lqr.h; controllers/lqr.py is the reference, held together
 * by tests/test_native_lqr.py). */
#include <math.h>
#include <string.h>

#include "../../plant/kernel_common.h"
#include "linalg.h"
#include "riccati.h"
#include "lqr.h"

static int max_int(int a, int b) { return a > b ? a : b; }

static int discrete_size(int n, int m)
{
    const int p = 2 * (n + m);
    /* G, E, expm work (5 p^2), Ad, Bd, Qd, Rd, Nd, scaled A, B, Q, R, the gain system */
    return 7 * p * p + 4 * n * n + 8 * n * m + 6 * m * m + sr_dare_work_size(n, m) + 16;
}

SR_EXPORT int sr_lqr_work_size(int N, int n1)
{
    const int n = 2 * (N - n1), m = n1;
    const int sub = 2 * N * N + 16;
    const int cont = sr_care_work_size(n, m) + m * m + m * n + 16;
    return n * n + n * m + max_int(sub, max_int(cont, discrete_size(n, m)));
}

SR_EXPORT int sr_fast_subsystem(int N, int n1, const double *M, const double *k_diag, double *A, double *B,
                                double *eps, double *work)
{
    const int nd = N - n1, n = 2 * nd;
    double *Mc = work, *Ni = Mc + N * N, kmin = HUGE_VAL, e2;
    int i, j;
    if (N < 2 || n1 < 1 || nd < 1 || !sr_all_finite(N * N, M) || !sr_all_finite(N, k_diag))
        return SR_RIC_BAD_INPUT;
    for (i = n1; i < N; i++)
        if (k_diag[i] < kmin) kmin = k_diag[i];
    if (!(kmin > 0.0)) return SR_RIC_BAD_INPUT;
    memcpy(Mc, M, sizeof(double) * (size_t)N * (size_t)N);
    sr_eye(N, Ni);
    if (sr_solve(N, Mc, N, Ni, NULL) || !sr_all_finite(N * N, Ni)) return SR_RIC_BAD_INPUT;
    *eps = 1.0 / sqrt(kmin);
    e2 = *eps * *eps;
    memset(A, 0, sizeof(double) * (size_t)n * (size_t)n);
    memset(B, 0, sizeof(double) * (size_t)n * (size_t)n1);
    for (i = 0; i < nd; i++) {
        A[i * n + nd + i] = 1.0;
        for (j = 0; j < nd; j++)            /* -N_ff K~, K~ = eps^2 K_delta (diagonal) */
            A[(nd + i) * n + j] = -Ni[(n1 + i) * N + n1 + j] * (e2 * k_diag[n1 + j]);
        for (j = 0; j < n1; j++)            /* N_fs */
            B[(nd + i) * n1 + j] = Ni[(n1 + i) * N + j];
    }
    return SR_RIC_OK;
}

SR_EXPORT int sr_lqr_continuous(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                                double *K, double *Xi, double *work, sr_riccati_info *info)
{
    double *Rc = work, *BtX = Rc + m * m, *rw = BtX + m * n;
    int code = sr_care(n, m, A, B, Q, R, Xi, rw, info);
    if (code != SR_RIC_OK) return code;
    sr_symmetrize(n, Xi);
    memcpy(Rc, R, sizeof(double) * (size_t)m * (size_t)m);
    sr_mtm(m, n, n, B, Xi, BtX);                    /* B^T Xi */
    if (sr_solve(m, Rc, n, BtX, NULL)) return SR_RIC_BAD_INPUT;
    memcpy(K, BtX, sizeof(double) * (size_t)m * (size_t)n);
    return SR_RIC_OK;
}

SR_EXPORT int sr_lqr_discrete(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                              double Ts, double eps, double *K, double *Xi, double *work, sr_riccati_info *info)
{
    const int q = n + m, p = 2 * q;
    double *G = work, *E = G + p * p, *ew = E + p * p;
    double *Ad = ew + 5 * p * p, *Bd = Ad + n * n, *Qd = Bd + n * m, *Rd = Qd + n * n, *Nd = Rd + m * m;
    double *T = Nd + n * m, *XB = T + n * n, *Rx = XB + n * m, *F = Rx + m * m, *dw = F + m * n + 2 * m * m + 2 * m * n;
    const double s = 1.0 / eps;
    int i, j, code;
    if (!(Ts > 0.0) || !isfinite(Ts) || !(eps > 0.0) || !isfinite(eps)) return SR_RIC_BAD_INPUT;
    if (!sr_all_finite(n * n, A) || !sr_all_finite(n * m, B) || !sr_all_finite(n * n, Q)
        || !sr_all_finite(m * m, R))
        return SR_RIC_BAD_INPUT;
    /* G = [[-F^T, W], [0, F]] Ts, F = [[A, B], [0, 0]] / eps, W = diag(Q, R) / eps */
    memset(G, 0, sizeof(double) * (size_t)p * (size_t)p);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            G[(q + i) * p + q + j] = A[i * n + j] * s * Ts;
            G[j * p + i] = -A[i * n + j] * s * Ts;
            G[i * p + q + j] = Q[i * n + j] * s * Ts;
        }
        for (j = 0; j < m; j++) {
            G[(q + i) * p + q + n + j] = B[i * m + j] * s * Ts;
            G[(n + j) * p + i] = -B[i * m + j] * s * Ts;
        }
    }
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++)
            G[(n + i) * p + q + n + j] = R[i * m + j] * s * Ts;
    if ((code = sr_expm(p, G, E, ew)) != 0) return code < 0 ? SR_RIC_BAD_INPUT : SR_RIC_SINGULAR;
    /* Phi = E[q:, q:], Wd = Phi^T E[:q, q:], symmetrized (in ew, q x q) */
    for (i = 0; i < q; i++)
        for (j = 0; j < q; j++) {
            double acc = 0.0;
            int l;
            for (l = 0; l < q; l++)
                acc += E[(q + l) * p + q + i] * E[l * p + q + j];
            ew[i * q + j] = acc;
        }
    sr_symmetrize(q, ew);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            Ad[i * n + j] = E[(q + i) * p + q + j];
            Qd[i * n + j] = ew[i * q + j];
        }
        for (j = 0; j < m; j++) {
            Bd[i * m + j] = E[(q + i) * p + q + n + j];
            Nd[i * m + j] = ew[i * q + n + j];
        }
    }
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++)
            Rd[i * m + j] = ew[(n + i) * q + n + j];
    code = sr_dare(n, m, Ad, Bd, Qd, Rd, Nd, Xi, dw, info);
    if (code != SR_RIC_OK) return code;
    sr_symmetrize(n, Xi);
    /* K = (Rd + Bd^T Xi Bd)^-1 (Bd^T Xi Ad + Nd^T) */
    sr_mm(n, n, m, Xi, Bd, XB);
    sr_mtm(m, n, m, Bd, XB, Rx);
    for (i = 0; i < m * m; i++) Rx[i] += Rd[i];
    sr_mm(n, n, n, Xi, Ad, T);
    sr_mtm(m, n, n, Bd, T, F);
    for (i = 0; i < m; i++)
        for (j = 0; j < n; j++)
            F[i * n + j] += Nd[j * m + i];
    if (sr_solve(m, Rx, n, F, NULL)) return SR_RIC_SINGULAR;
    memcpy(K, F, sizeof(double) * (size_t)m * (size_t)n);
    return SR_RIC_OK;
}

SR_EXPORT int sr_lqr_design(int N, int n1, const double *M, const double *k_diag, const double *Q, const double *R,
                            int design, double Ts, double *K, double *Xi, double *eps, double *work,
                            sr_riccati_info *info)
{
    const int n = 2 * (N - n1), m = n1;
    double *A = work, *B = A + n * n, *rest = B + n * m;
    int code = sr_fast_subsystem(N, n1, M, k_diag, A, B, eps, rest);
    if (code != SR_RIC_OK) return code;
    if (design == 0)
        return sr_lqr_continuous(n, m, A, B, Q, R, K, Xi, rest, info);
    if (design == 1)
        return sr_lqr_discrete(n, m, A, B, Q, R, Ts, *eps, K, Xi, rest, info);
    return SR_RIC_BAD_INPUT;
}
