/* CARE by the matrix sign function, DARE by the structure-preserving doubling algorithm
 * (riccati.h says what and how). tests/test_native_riccati.py holds both against scipy.
 *
 * References: C. Kenney, A. Laub, "The matrix sign function", IEEE TAC 40 (1995) (Newton with
 * determinant scaling, the stable subspace from sign + I); E. K.-W. Chu, H.-Y. Fan, W.-W. Lin,
 * "A structure-preserving doubling algorithm for continuous-time algebraic Riccati equations",
 * and W.-W. Lin, S.-F. Xu, SIAM J. Matrix Anal. Appl. 28 (2006) (SDA for the DARE).
 */
#include <math.h>
#include <string.h>

#include "../../plant/kernel_common.h"
#include "linalg.h"
#include "riccati.h"

#define SR_RIC_MAX_ITER 100
#define SR_CARE_REFINE 3          /* at most this many Newton refinements of the CARE solution */

/* A change below this (relative, 1-norm) ends an iteration; so does a change below
 * SR_RIC_STAGNATE that no longer decreases (round-off reached). */
#define SR_RIC_STEP_TOL 1e-14
#define SR_RIC_STAGNATE 1e-8

SR_EXPORT const char *sr_riccati_message(int code)
{
    switch (code) {
    case SR_RIC_OK: return "ok";
    case SR_RIC_BAD_INPUT: return "bad input: a size below 1, a non-finite entry, or R not positive definite";
    case SR_RIC_SINGULAR: return "singular iteration matrix: the Hamiltonian (symplectic pencil) has eigenvalues "
                                 "on the imaginary axis (unit circle); no stabilizing solution";
    case SR_RIC_NOT_CONVERGED: return "not converged within the iteration limit";
    case SR_RIC_NO_STABILIZING: return "no stabilizing solution: the closed loop of the solution is not stable";
    case SR_RIC_RESIDUAL: return "residual too large: the solution does not satisfy the equation";
    default: return "unknown code";
    }
}

SR_EXPORT int sr_care_work_size(int n, int m)
{
    /* Z, Zi, Zc (4 n^2 each), LS matrix and rhs (2 n^2 each), R copy, R^-1 B^T, G, residual
     * terms and closed loop (6 n^2), cholesky vector, the refinement's Kronecker matrix (n^4) */
    return 16 * n * n + m * m + m * n + m + 6 * n * n + n * n * n * n + 16;
}

SR_EXPORT int sr_dare_work_size(int n, int m)
{
    return m * m + 2 * m * n + m + 12 * n * n + 2 * n * m + 4 * m * n + m * m + 16;
}

/* R (m x m) symmetric positive definite? (Cholesky of a copy in `tmp`, m^2 + m doubles) */
static int positive_definite(int m, const double *R, double *tmp)
{
    int i, j;
    double *b = tmp + m * m;
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++)
            if (R[i * m + j] != R[j * m + i]) return 0;
    memcpy(tmp, R, sizeof(double) * (size_t)m * (size_t)m);
    for (i = 0; i < m; i++) b[i] = 0.0;
    return sr_cholesky_solve(m, tmp, b) == 0;
}

static int inputs_ok(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                     const double *S, double *tmp)
{
    if (n < 1 || m < 1) return 0;
    if (!sr_all_finite(n * n, A) || !sr_all_finite(n * m, B) || !sr_all_finite(n * n, Q)
        || !sr_all_finite(m * m, R) || (S && !sr_all_finite(n * m, S)))
        return 0;
    return positive_definite(m, R, tmp);
}

/* relative 1-norm distance ||X - Y|| / ||X|| */
static double rel_change(int count_rows, int count_cols, const double *X, const double *Y, double *tmp)
{
    int i;
    const int c = count_rows * count_cols;
    double nx;
    for (i = 0; i < c; i++) tmp[i] = X[i] - Y[i];
    nx = sr_norm1(count_rows, count_cols, X);
    return nx > 0.0 ? sr_norm1(count_rows, count_cols, tmp) / nx : sr_norm1(count_rows, count_cols, tmp);
}

/* The relative CARE residual of X; C receives A^T X + X A - X G X + Q and T2 = G X. */
static double care_residual(int n, const double *A, const double *G, const double *Q, const double *X,
                            double *C, double *T1, double *T2, double *T3)
{
    int i, j;
    double scale;
    sr_mtm(n, n, n, A, X, T1);                    /* A^T X */
    sr_mm(n, n, n, G, X, T2);                     /* G X */
    sr_mm(n, n, n, X, T2, T3);                    /* X G X */
    scale = 2.0 * sr_norm1(n, n, T1) + sr_norm1(n, n, T3) + sr_norm1(n, n, Q);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            C[i * n + j] = T1[i * n + j] + T1[j * n + i] - T3[i * n + j] + Q[i * n + j];
    return scale > 0.0 ? sr_norm1(n, n, C) / scale : sr_norm1(n, n, C);
}

/* Solves F^T D + D F = C for D in place of C (n x n) through the Kronecker form, L: n^4
 * doubles. 0 if singular. */
static int lyapunov(int n, const double *F, double *C, double *L)
{
    const int nn = n * n;
    int i, j, k;
    memset(L, 0, sizeof(double) * (size_t)nn * (size_t)nn);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            for (k = 0; k < n; k++) {
                L[(size_t)(i * n + j) * nn + k * n + j] += F[k * n + i];    /* (F^T D)_ij */
                L[(size_t)(i * n + j) * nn + i * n + k] += F[k * n + j];    /* (D F)_ij */
            }
    return sr_solve(nn, L, 1, C, NULL) == 0;
}

SR_EXPORT int sr_care(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                      double *X, double *work, sr_riccati_info *info)
{
    const int n2 = 2 * n, nn = n * n, NN = n2 * n2;
    double *Z = work, *Zi = Z + NN, *Zc = Zi + NN, *L = Zc + NN, *rhs = L + n2 * n;
    double *Rc = rhs + n2 * n, *Y = Rc + m * m + m, *G = Y + m * n, *T1 = G + nn, *T2 = T1 + nn,
           *T3 = T2 + nn, *Acl = T3 + nn, *C = Acl + nn, *Kr = C + nn;
    double prev = HUGE_VAL, gamma;
    int i, j, k, it, code;
    sr_riccati_info dummy;
    if (!info) info = &dummy;
    info->iterations = 0;
    info->residual = HUGE_VAL;
    info->closed_loop = HUGE_VAL;
    if (!inputs_ok(n, m, A, B, Q, R, NULL, Rc)) return SR_RIC_BAD_INPUT;

    /* G = B R^-1 B^T */
    memcpy(Rc, R, sizeof(double) * (size_t)m * (size_t)m);
    sr_transpose(n, m, B, Y);
    if (sr_solve(m, Rc, n, Y, NULL)) return SR_RIC_BAD_INPUT;
    sr_mm(n, m, n, B, Y, G);
    sr_symmetrize(n, G);

    /* Z = [[A, -G], [-Q, -A^T]] */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            Z[i * n2 + j] = A[i * n + j];
            Z[i * n2 + n + j] = -G[i * n + j];
            Z[(n + i) * n2 + j] = -Q[i * n + j];
            Z[(n + i) * n2 + n + j] = -A[j * n + i];
        }
    /* Newton: Z <- (Z / c + c Z^-1) / 2, c = |det Z|^(1/2n) while far from convergence */
    for (it = 1; it <= SR_RIC_MAX_ITER; it++) {
        double logdet, c, change;
        memcpy(Zc, Z, sizeof(double) * (size_t)NN);
        sr_eye(n2, Zi);
        if (sr_solve(n2, Zc, n2, Zi, &logdet)) {
            info->iterations = it;
            return SR_RIC_SINGULAR;
        }
        c = prev > 1e-2 ? exp(logdet / n2) : 1.0;
        for (i = 0; i < NN; i++) {
            const double z = 0.5 * (Z[i] / c + c * Zi[i]);
            Zc[i] = z;
        }
        change = rel_change(n2, n2, Zc, Z, Zi);
        memcpy(Z, Zc, sizeof(double) * (size_t)NN);
        info->iterations = it;
        if (!sr_all_finite(NN, Z)) return SR_RIC_SINGULAR;
        if (change <= SR_RIC_STEP_TOL || (change < SR_RIC_STAGNATE && change >= prev))
            break;
        prev = change;
    }
    if (it > SR_RIC_MAX_ITER) return SR_RIC_NOT_CONVERGED;

    /* (sign + I) [I; X] = 0:  [Z12; Z22 + I] X = -[Z11 + I; Z21] */
    for (i = 0; i < n2; i++)
        for (j = 0; j < n; j++) {
            L[i * n + j] = Z[i * n2 + n + j] + (i == n + j ? 1.0 : 0.0);
            rhs[i * n + j] = -(Z[i * n2 + j] + (i == j ? 1.0 : 0.0));
        }
    if (sr_lstsq(n2, n, L, n, rhs)) return SR_RIC_NO_STABILIZING;
    memcpy(X, rhs, sizeof(double) * (size_t)nn);
    sr_symmetrize(n, X);
    if (!sr_all_finite(nn, X)) return SR_RIC_NO_STABILIZING;

    /* residual, then Newton (Kleinman) refinement while it shrinks: X += D with
     * (A - G X)^T D + D (A - G X) = -residual (a Kronecker system of n^2 unknowns) */
    info->residual = care_residual(n, A, G, Q, X, C, T1, T2, T3);
    for (k = 0; k < SR_CARE_REFINE && info->residual > 0.0; k++) {
        double r;
        for (i = 0; i < nn; i++) Acl[i] = A[i] - T2[i];
        if (!lyapunov(n, Acl, C, Kr)) break;
        memcpy(T3, X, sizeof(double) * (size_t)nn);
        for (i = 0; i < nn; i++) X[i] -= C[i];
        sr_symmetrize(n, X);
        r = care_residual(n, A, G, Q, X, C, T1, T2, Acl);
        if (!(r < info->residual)) {                   /* no gain: keep the previous X */
            memcpy(X, T3, sizeof(double) * (size_t)nn);
            info->residual = care_residual(n, A, G, Q, X, C, T1, T2, T3);
            break;
        }
        info->residual = r;
    }

    /* closed loop A - G X: Hurwitz iff the Cayley transform (g I - Acl)^-1 (g I + Acl) is Schur */
    for (i = 0; i < nn; i++) Acl[i] = A[i] - T2[i];
    gamma = sr_norm1(n, n, Acl);
    if (!(gamma > 0.0)) return SR_RIC_NO_STABILIZING;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            const double d = i == j ? gamma : 0.0;
            T1[i * n + j] = d - Acl[i * n + j];
            C[i * n + j] = d + Acl[i * n + j];
        }
    if (sr_solve(n, T1, n, C, NULL)) return SR_RIC_NO_STABILIZING;
    info->closed_loop = sr_spectral_radius(n, C, T1);     /* T1, T2 as work */
    if (!(info->closed_loop < 1.0)) return SR_RIC_NO_STABILIZING;
    code = info->residual <= SR_RIC_RESIDUAL_TOL ? SR_RIC_OK : SR_RIC_RESIDUAL;
    return code;
}

SR_EXPORT int sr_dare(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                      const double *S, double *X, double *work, sr_riccati_info *info)
{
    const int nn = n * n;
    double *Rc = work, *Y = Rc + m * m + m;                 /* Y = R^-1 [B^T | S^T], m x 2n */
    double *Ak = Y + 2 * m * n, *Gk = Ak + nn, *Hk = Gk + nn, *W = Hk + nn, *V = W + nn;  /* V n x 2n */
    double *T1 = V + 2 * nn, *T2 = T1 + nn, *T3 = T2 + nn, *Tn = T3 + nn;
    double *XB = Tn + nn + nn;                                /* n x m: A^T X B + S */
    double *Rx = XB + n * m, *F = Rx + m * m;                 /* m x n: the gain */
    double prev = HUGE_VAL, res_scale;
    int i, j, it;
    sr_riccati_info dummy;
    if (!info) info = &dummy;
    info->iterations = 0;
    info->residual = HUGE_VAL;
    info->closed_loop = HUGE_VAL;
    if (!inputs_ok(n, m, A, B, Q, R, S, Rc)) return SR_RIC_BAD_INPUT;

    /* A0 = A - B R^-1 S^T, G0 = B R^-1 B^T, H0 = Q - S R^-1 S^T */
    memcpy(Rc, R, sizeof(double) * (size_t)m * (size_t)m);
    for (i = 0; i < m; i++)
        for (j = 0; j < n; j++) {
            Y[i * 2 * n + j] = B[j * m + i];
            Y[i * 2 * n + n + j] = S ? S[j * m + i] : 0.0;
        }
    if (sr_solve(m, Rc, 2 * n, Y, NULL)) return SR_RIC_BAD_INPUT;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            double g = 0.0, bs = 0.0, ss = 0.0;
            int l;
            for (l = 0; l < m; l++) {
                g += B[i * m + l] * Y[l * 2 * n + j];
                bs += B[i * m + l] * Y[l * 2 * n + n + j];
                ss += (S ? S[i * m + l] : 0.0) * Y[l * 2 * n + n + j];
            }
            Gk[i * n + j] = g;
            Ak[i * n + j] = A[i * n + j] - bs;
            Hk[i * n + j] = Q[i * n + j] - ss;
        }
    sr_symmetrize(n, Gk);
    sr_symmetrize(n, Hk);

    /* doubling: W = I + G H; A' = A W^-1 A, G' = G + A W^-1 G A^T, H' = H + A^T H W^-1 A */
    for (it = 1; it <= SR_RIC_MAX_ITER; it++) {
        double change;
        sr_mm(n, n, n, Gk, Hk, W);
        for (i = 0; i < n; i++) W[i * n + i] += 1.0;
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                V[i * 2 * n + j] = Ak[i * n + j];
                V[i * 2 * n + n + j] = Gk[i * n + j];
            }
        if (sr_solve(n, W, 2 * n, V, NULL)) {
            info->iterations = it;
            return SR_RIC_SINGULAR;
        }
        for (i = 0; i < n; i++)                           /* T1 = W^-1 A, T2 = W^-1 G */
            for (j = 0; j < n; j++) {
                T1[i * n + j] = V[i * 2 * n + j];
                T2[i * n + j] = V[i * 2 * n + n + j];
            }
        sr_mm(n, n, n, Hk, T1, T3);                       /* H W^-1 A */
        sr_mtm(n, n, n, Ak, T3, Tn);                      /* A^T H W^-1 A */
        for (i = 0; i < nn; i++) Tn[i] += Hk[i];
        sr_symmetrize(n, Tn);
        change = rel_change(n, n, Tn, Hk, T3);
        memcpy(Hk, Tn, sizeof(double) * (size_t)nn);
        sr_mm(n, n, n, Ak, T2, T3);                       /* A W^-1 G */
        sr_mmt(n, n, n, T3, Ak, Tn);                      /* A W^-1 G A^T */
        for (i = 0; i < nn; i++) Gk[i] += Tn[i];
        sr_symmetrize(n, Gk);
        sr_mm(n, n, n, Ak, T1, Tn);                       /* A W^-1 A */
        memcpy(Ak, Tn, sizeof(double) * (size_t)nn);
        info->iterations = it;
        if (!sr_all_finite(nn, Hk) || !sr_all_finite(nn, Gk) || !sr_all_finite(nn, Ak))
            return SR_RIC_NOT_CONVERGED;
        if (change <= SR_RIC_STEP_TOL || (change < SR_RIC_STAGNATE && change >= prev))
            break;
        prev = change;
    }
    if (it > SR_RIC_MAX_ITER) return SR_RIC_NOT_CONVERGED;
    memcpy(X, Hk, sizeof(double) * (size_t)nn);

    /* residual A^T X A - (A^T X B + S) F + Q - X, F = (R + B^T X B)^-1 (B^T X A + S^T) */
    sr_mm(n, n, n, X, A, T1);                             /* X A */
    sr_mtm(n, n, n, A, T1, T2);                           /* A^T X A */
    sr_mm(n, n, m, X, B, XB);                             /* X B */
    sr_mtm(m, n, m, B, XB, Rx);                           /* B^T X B */
    for (i = 0; i < m * m; i++) Rx[i] += R[i];
    sr_mtm(n, n, m, A, XB, T3);                           /* A^T X B (n x m, in T3) */
    for (i = 0; i < n * m; i++) XB[i] = T3[i] + (S ? S[i] : 0.0);
    sr_transpose(n, m, XB, F);                            /* B^T X A + S^T */
    if (sr_solve(m, Rx, n, F, NULL)) return SR_RIC_NO_STABILIZING;
    sr_mm(n, m, n, XB, F, T3);                            /* (A^T X B + S) F */
    res_scale = sr_norm1(n, n, T2) + sr_norm1(n, n, T3) + sr_norm1(n, n, Q) + sr_norm1(n, n, X);
    for (i = 0; i < nn; i++) Tn[i] = T2[i] - T3[i] + Q[i] - X[i];
    info->residual = res_scale > 0.0 ? sr_norm1(n, n, Tn) / res_scale : sr_norm1(n, n, Tn);
    /* closed loop A - B F */
    sr_mm(n, m, n, B, F, T1);
    for (i = 0; i < nn; i++) T1[i] = A[i] - T1[i];
    info->closed_loop = sr_spectral_radius(n, T1, T2);    /* T2, T3 as work */
    if (!(info->closed_loop < 1.0)) return SR_RIC_NO_STABILIZING;
    return info->residual <= SR_RIC_RESIDUAL_TOL ? SR_RIC_OK : SR_RIC_RESIDUAL;
}
