/* Small dense linear algebra for the native set-up code (the .c files of fmus/native): row-major double
 * matrices, no allocation, no global state. Included (static functions), so each library stays
 * self-contained; the Cholesky solve and the export macro come from plant/kernel_common.h.
 * Plain C99, libm only; built with -ffp-contract=off (plant/native.py CFLAGS).
 */
#ifndef SR_NATIVE_LINALG_H
#define SR_NATIVE_LINALG_H

#include <math.h>
#include <string.h>

#include "../../plant/kernel_common.h"

/* C = A B, A n x k, B k x m, C n x m (C may not alias A or B). */
static void sr_mm(int n, int k, int m, const double *A, const double *B, double *C)
{
    int i, j, l;
    for (i = 0; i < n; i++) {
        for (j = 0; j < m; j++)
            C[i * m + j] = 0.0;
        for (l = 0; l < k; l++) {
            const double a = A[i * k + l];
            if (a == 0.0) continue;
            for (j = 0; j < m; j++)
                C[i * m + j] += a * B[l * m + j];
        }
    }
}

/* C = A^T B, A k x n, B k x m, C n x m. */
static void sr_mtm(int n, int k, int m, const double *A, const double *B, double *C)
{
    int i, j, l;
    memset(C, 0, sizeof(double) * (size_t)n * (size_t)m);
    for (l = 0; l < k; l++)
        for (i = 0; i < n; i++) {
            const double a = A[l * n + i];
            if (a == 0.0) continue;
            for (j = 0; j < m; j++)
                C[i * m + j] += a * B[l * m + j];
        }
}

/* C = A B^T, A n x k, B m x k, C n x m. */
static void sr_mmt(int n, int k, int m, const double *A, const double *B, double *C)
{
    int i, j, l;
    for (i = 0; i < n; i++)
        for (j = 0; j < m; j++) {
            double s = 0.0;
            for (l = 0; l < k; l++)
                s += A[i * k + l] * B[j * k + l];
            C[i * m + j] = s;
        }
}

static void sr_transpose(int n, int m, const double *A, double *T)
{
    int i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < m; j++)
            T[j * n + i] = A[i * m + j];
}

static void sr_eye(int n, double *A)
{
    int i;
    memset(A, 0, sizeof(double) * (size_t)n * (size_t)n);
    for (i = 0; i < n; i++)
        A[i * n + i] = 1.0;
}

static void sr_symmetrize(int n, double *A)
{
    int i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < i; j++) {
            const double s = 0.5 * (A[i * n + j] + A[j * n + i]);
            A[i * n + j] = s;
            A[j * n + i] = s;
        }
}

/* max column sum |A_ij| of an n x m matrix */
static double sr_norm1(int n, int m, const double *A)
{
    double best = 0.0;
    int i, j;
    for (j = 0; j < m; j++) {
        double s = 0.0;
        for (i = 0; i < n; i++)
            s += fabs(A[i * m + j]);
        if (!(s <= best)) best = s;      /* a NaN propagates */
    }
    return best;
}

static int sr_all_finite(int count, const double *a)
{
    int i;
    for (i = 0; i < count; i++)
        if (!isfinite(a[i])) return 0;
    return 1;
}

/* Solves A X = B in place by Gaussian elimination with partial pivoting (A n x n destroyed,
 * B n x m overwritten by X). Returns 0, or k + 1 if pivot k is zero or not a number.
 * logdet, if not NULL, receives log|det A|. */
static int sr_solve(int n, double *A, int m, double *B, double *logdet)
{
    int i, j, k;
    double ld = 0.0;
    for (k = 0; k < n; k++) {
        int p = k;
        double best = fabs(A[k * n + k]);
        for (i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > best) {
                best = fabs(A[i * n + k]);
                p = i;
            }
        if (!(best > 0.0))
            return k + 1;
        if (p != k) {
            for (j = 0; j < n; j++) {
                const double t = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = t;
            }
            for (j = 0; j < m; j++) {
                const double t = B[k * m + j];
                B[k * m + j] = B[p * m + j];
                B[p * m + j] = t;
            }
        }
        ld += log(best);
        for (i = k + 1; i < n; i++) {
            const double l = A[i * n + k] / A[k * n + k];
            if (l == 0.0) continue;
            A[i * n + k] = l;
            for (j = k + 1; j < n; j++)
                A[i * n + j] -= l * A[k * n + j];
            for (j = 0; j < m; j++)
                B[i * m + j] -= l * B[k * m + j];
        }
    }
    for (i = n - 1; i >= 0; i--)
        for (j = 0; j < m; j++) {
            double s = B[i * m + j];
            for (k = i + 1; k < n; k++)
                s -= A[i * n + k] * B[k * m + j];
            B[i * m + j] = s / A[i * n + i];
        }
    if (logdet) *logdet = ld;
    return 0;
}

/* Least squares min ||A X - B|| by Householder QR: A r x c (r >= c, destroyed), B r x m; the
 * solution X (c x m) is left in the first c rows of B. Returns 0, or k + 1 if column k is
 * (numerically) dependent on the ones before it (|R_kk| <= 1e-14 ||A||_1). */
static int sr_lstsq(int r, int c, double *A, int m, double *B)
{
    int i, j, k;
    const double tiny = 1e-14 * sr_norm1(r, c, A);
    for (k = 0; k < c; k++) {
        double norm = 0.0, alpha, v0, beta;
        for (i = k; i < r; i++)
            norm += A[i * c + k] * A[i * c + k];
        norm = sqrt(norm);
        if (!(norm > tiny))
            return k + 1;
        alpha = A[k * c + k] > 0.0 ? -norm : norm;      /* R_kk */
        v0 = A[k * c + k] - alpha;                      /* v = [v0; A[k+1:, k]] */
        beta = -v0 * alpha;                             /* v^T v / 2 */
        A[k * c + k] = v0;
        for (j = k + 1; j < c; j++) {                   /* (I - v v^T / beta) A[:, j] */
            double s = 0.0;
            for (i = k; i < r; i++) s += A[i * c + k] * A[i * c + j];
            s /= beta;
            for (i = k; i < r; i++) A[i * c + j] -= s * A[i * c + k];
        }
        for (j = 0; j < m; j++) {
            double s = 0.0;
            for (i = k; i < r; i++) s += A[i * c + k] * B[i * m + j];
            s /= beta;
            for (i = k; i < r; i++) B[i * m + j] -= s * A[i * c + k];
        }
        A[k * c + k] = alpha;
    }
    for (k = c - 1; k >= 0; k--)
        for (j = 0; j < m; j++) {
            double s = B[k * m + j];
            for (i = k + 1; i < c; i++)
                s -= A[k * c + i] * B[i * m + j];
            B[k * m + j] = s / A[k * c + k];
        }
    return 0;
}

/* exp(A) for n x n A by scaling and squaring with the diagonal Pade approximant of degree 6,
 * ||A / 2^s||_inf <= 1/2 (Golub and Van Loan, Algorithm 11.3.1: relative error of the
 * approximant below 3.4e-16 there). work: 5 n^2 doubles. Returns 0, or the failing pivot + 1
 * of the Pade denominator, or -1 if A is not finite. */
static int sr_expm(int n, const double *A, double *E, double *work)
{
    static const double c[7] = {1.0, 0.5, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0,
                                1.0 / 665280.0};
    const int nn = n * n;
    double *X = work, *Nm = X + nn, *D = Nm + nn, *As = D + nn, *T = As + nn;
    double norm = 0.0, scale;
    int i, j, k, s = 0, info;
    if (!sr_all_finite(nn, A)) return -1;
    for (i = 0; i < n; i++) {                  /* infinity norm */
        double r = 0.0;
        for (j = 0; j < n; j++) r += fabs(A[i * n + j]);
        if (r > norm) norm = r;
    }
    if (norm > 0.5) s = (int)ceil(log2(norm / 0.5));
    if (s < 0) s = 0;
    scale = ldexp(1.0, -s);
    for (i = 0; i < nn; i++) As[i] = A[i] * scale;
    sr_eye(n, Nm);
    sr_eye(n, D);
    memcpy(X, As, sizeof(double) * (size_t)nn);
    for (k = 1; k <= 6; k++) {
        if (k > 1) {                           /* X = As^k */
            sr_mm(n, n, n, As, X, T);
            memcpy(X, T, sizeof(double) * (size_t)nn);
        }
        for (i = 0; i < nn; i++) {
            Nm[i] += c[k] * X[i];
            D[i] += ((k & 1) ? -c[k] : c[k]) * X[i];
        }
    }
    if ((info = sr_solve(n, D, n, Nm, NULL)) != 0) return info;
    for (k = 0; k < s; k++) {
        sr_mm(n, n, n, Nm, Nm, T);
        memcpy(Nm, T, sizeof(double) * (size_t)nn);
    }
    memcpy(E, Nm, sizeof(double) * (size_t)nn);
    return 0;
}

/* The spectral radius of an n x n matrix, estimated as ||A^p||_1^(1/p) for p = 2^60 by repeated
 * squaring with normalization (the estimate tends to rho(A) as p grows; here its error is a few
 * ulps times the eigenvector condition number). work: 2 n^2 doubles. */
static double sr_spectral_radius(int n, const double *A, double *work)
{
    const int nn = n * n;
    double *P = work, *T = P + nn;
    double logn = 0.0, nrm;                    /* log ||A^p|| / p so far */
    double p = 1.0;
    int k, i;
    memcpy(P, A, sizeof(double) * (size_t)nn);
    for (k = 0; k < 60; k++) {
        nrm = sr_norm1(n, n, P);
        if (!(nrm > 0.0)) return nrm == 0.0 ? 0.0 : nrm;      /* nilpotent, or NaN */
        logn += log(nrm) / p;
        for (i = 0; i < nn; i++) P[i] /= nrm;
        sr_mm(n, n, n, P, P, T);
        memcpy(P, T, sizeof(double) * (size_t)nn);
        p *= 2.0;
    }
    nrm = sr_norm1(n, n, P);
    if (!(nrm > 0.0)) return exp(logn);
    return exp(logn + log(nrm) / p);
}

#endif
