/* Symmetric eigenvalues: cyclic Jacobi, and K v = lambda M v by Cholesky reduction (eigen.h).
 *
 * Jacobi (Golub and Van Loan, Algorithm 8.5.3, with Rutishauser's stable rotation formulas):
 * sweeps over every (p, q), p < q, annihilating A_pq, until a whole sweep finds every A_pq
 * negligible: against both diagonal entries it couples (|A_pq| <= 1e-18 sqrt|A_pp A_qq|), or
 * against the matrix (|A_pq| <= 1e-20 ||A||_F, or below 1e-300); negligible entries are set to
 * zero. The eigenvalues then carry an absolute error of a few ulps of ||A||. Convergence is
 * quadratic: a handful of sweeps for the plant's sizes.
 */
#include <math.h>
#include <string.h>

#include "eigen.h"

#define SR_EIG_MAX_SWEEPS 100

SR_EXPORT int sr_sym_eig_work_size(int n) { return n > 0 ? n * n : 0; }
SR_EXPORT int sr_gen_sym_eig_work_size(int n) { return n > 0 ? 2 * n * n : 0; }

static void sort_ascending(int n, double *lam)
{
    int i, j;
    for (i = 1; i < n; i++) {              /* insertion sort: n is small */
        const double v = lam[i];
        for (j = i - 1; j >= 0 && lam[j] > v; j--)
            lam[j + 1] = lam[j];
        lam[j + 1] = v;
    }
}

/* Jacobi on A (n x n, full symmetric, destroyed); eigenvalues into lam (unsorted). */
static int jacobi(int n, double *A, double *lam)
{
    int sweep, p, q, k;
    double norm = 0.0, floor_;
    for (k = 0; k < n * n; k++) norm += A[k] * A[k];
    floor_ = 1e-20 * sqrt(norm);                  /* absolute negligibility (Frobenius norm) */
    for (sweep = 0; sweep < SR_EIG_MAX_SWEEPS; sweep++) {
        int rotated = 0;
        for (p = 0; p < n - 1; p++)
            for (q = p + 1; q < n; q++) {
                const double apq = A[p * n + q], app = A[p * n + p], aqq = A[q * n + q];
                double theta, t, c, s, tau;
                if (apq == 0.0) continue;
                if (fabs(apq) <= 1e-18 * sqrt(fabs(app) * fabs(aqq)) || fabs(apq) <= floor_ || fabs(apq) < 1e-300) {
                    A[p * n + q] = A[q * n + p] = 0.0;      /* negligible: as good as zero */
                    continue;
                }
                rotated = 1;
                theta = (aqq - app) / (2.0 * apq);
                t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(1.0 + theta * theta));
                if (!isfinite(theta * theta)) t = 0.5 / theta;           /* |theta| huge */
                c = 1.0 / sqrt(1.0 + t * t);
                s = t * c;
                tau = s / (1.0 + c);
                A[p * n + p] = app - t * apq;
                A[q * n + q] = aqq + t * apq;
                A[p * n + q] = A[q * n + p] = 0.0;
                for (k = 0; k < n; k++) {
                    double akp, akq;
                    if (k == p || k == q) continue;
                    akp = A[k * n + p];
                    akq = A[k * n + q];
                    A[k * n + p] = A[p * n + k] = akp - s * (akq + tau * akp);
                    A[k * n + q] = A[q * n + k] = akq + s * (akp - tau * akq);
                }
            }
        if (!rotated) {
            for (k = 0; k < n; k++) lam[k] = A[k * n + k];
            return SR_EIG_OK;
        }
    }
    return SR_EIG_NOT_CONVERGED;
}

SR_EXPORT int sr_sym_eigvals(int n, const double *A, double *lam, double *work)
{
    int i, j, code;
    if (n < 1) return SR_EIG_BAD_INPUT;
    for (i = 0; i < n; i++)
        for (j = 0; j <= i; j++) {
            const double a = A[i * n + j];
            if (!isfinite(a)) return SR_EIG_BAD_INPUT;
            work[i * n + j] = work[j * n + i] = a;
        }
    if ((code = jacobi(n, work, lam)) != SR_EIG_OK) return code;
    sort_ascending(n, lam);
    return SR_EIG_OK;
}

SR_EXPORT int sr_gen_sym_eigvals(int n, const double *K, const double *M, double *lam, double *work)
{
    double *L = work, *C = work + n * n;
    int i, j, k, code;
    if (n < 1) return SR_EIG_BAD_INPUT;
    for (i = 0; i < n; i++)
        for (j = 0; j <= i; j++)
            if (!isfinite(K[i * n + j]) || !isfinite(M[i * n + j])) return SR_EIG_BAD_INPUT;
    /* M = L L^T (lower triangle of L; the upper part is left zero) */
    memset(L, 0, sizeof(double) * (size_t)n * (size_t)n);
    for (j = 0; j < n; j++) {
        double s = M[j * n + j];
        for (k = 0; k < j; k++) s -= L[j * n + k] * L[j * n + k];
        if (!(s > 0.0)) return SR_EIG_NOT_DEFINITE;
        s = sqrt(s);
        L[j * n + j] = s;
        for (i = j + 1; i < n; i++) {
            double t = M[i * n + j];
            for (k = 0; k < j; k++) t -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = t / s;
        }
    }
    /* Y = L^-1 K (column by column, forward substitution), into C */
    for (j = 0; j < n; j++)
        for (i = 0; i < n; i++) {
            double t = i >= j ? K[i * n + j] : K[j * n + i];      /* the lower triangle of K */
            for (k = 0; k < i; k++) t -= L[i * n + k] * C[k * n + j];
            C[i * n + j] = t / L[i * n + i];
        }
    /* C = L^-1 Y^T = L^-1 K L^-T (K symmetric): transpose Y in place, then forward
     * substitution again, column by column */
    for (i = 0; i < n; i++)
        for (j = i + 1; j < n; j++) {
            const double t = C[i * n + j];
            C[i * n + j] = C[j * n + i];
            C[j * n + i] = t;
        }
    for (j = 0; j < n; j++)              /* C = L^-1 C (column by column) */
        for (i = 0; i < n; i++) {
            double t = C[i * n + j];
            for (k = 0; k < i; k++) t -= L[i * n + k] * C[k * n + j];
            C[i * n + j] = t / L[i * n + i];
        }
    for (i = 0; i < n; i++)              /* symmetric up to rounding: the mean of both halves */
        for (j = 0; j < i; j++) {
            const double s = 0.5 * (C[i * n + j] + C[j * n + i]);
            C[i * n + j] = C[j * n + i] = s;
        }
    for (i = 0; i < n * n; i++)
        if (!isfinite(C[i])) return SR_EIG_BAD_INPUT;       /* M nearly singular: overflow */
    if ((code = jacobi(n, C, lam)) != SR_EIG_OK) return code;
    sort_ascending(n, lam);
    return SR_EIG_OK;
}
