/* Algebraic Riccati equations for small dense systems (the fast controller's LQR designs,
 * controllers/lqr.py): plain C99, libc and libm only, no allocation, no global state.
 *
 *   CARE  A^T X + X A - X B R^-1 B^T X + Q = 0                      (scipy solve_continuous_are)
 *   DARE  X = A^T X A - (A^T X B + S)(R + B^T X B)^-1 (B^T X A + S^T) + Q
 *                                                                     (scipy solve_discrete_are, s=S)
 * A n x n, B n x m, Q n x n symmetric, R m x m symmetric positive definite, S n x m or NULL;
 * all row-major. X (n x n) receives the symmetric stabilizing solution.
 *
 * CARE: the matrix sign function of the Hamiltonian [[A, -G], [-Q, -A^T]] (G = B R^-1 B^T) by
 * Newton's iteration with determinant scaling; X from the stable invariant subspace (the null
 * space of sign + I) by Householder least squares. DARE: the structure-preserving doubling
 * algorithm (SDA) on (A - B R^-1 S^T, B R^-1 B^T, Q - S R^-1 S^T). Both: the solution is
 * checked by its residual and by the closed loop (A - G X Hurwitz; the DARE's
 * A - B (R + B^T X B)^-1 (B^T X A + S^T) Schur stable), each refusal with its own code.
 */
#ifndef SR_NATIVE_RICCATI_H
#define SR_NATIVE_RICCATI_H

#include "../../plant/kernel_common.h"   /* SR_EXPORT */

enum {
    SR_RIC_OK = 0,
    SR_RIC_BAD_INPUT = 1,        /* sizes < 1, a non-finite entry, or R not positive definite */
    SR_RIC_SINGULAR = 2,         /* a singular matrix in the iteration (imaginary-axis / unit-circle
                                    eigenvalues of the Hamiltonian / symplectic pencil) */
    SR_RIC_NOT_CONVERGED = 3,    /* no convergence within the iteration limit */
    SR_RIC_NO_STABILIZING = 4,   /* converged, but the closed loop is not stable (or the stable
                                    subspace has no graph [I; X]) */
    SR_RIC_RESIDUAL = 5          /* converged, but the relative residual exceeds SR_RIC_RESIDUAL_TOL */
};

/* The relative residual (||residual||_1 over the sum of the 1-norms of its terms) an accepted
 * solution may have: ~1e-15 on well-conditioned problems, 1e-14 on the scenarios' designs, 7e-8
 * (scipy's 3e-8) on a random 11-state single-input system with cond(X) = 4e9
 * (tests/test_native_riccati.py); an unusable solution gives O(1). */
#define SR_RIC_RESIDUAL_TOL 1e-6

typedef struct {
    int iterations;              /* Newton (CARE) or doubling (DARE) steps */
    double residual;             /* relative residual of X */
    double closed_loop;          /* CARE: largest real part of eig(A - G X) is < 0 iff this Cayley
                                    spectral radius is < 1; DARE: spectral radius of the closed loop */
} sr_riccati_info;

/* doubles of `work` the solvers need */
SR_EXPORT int sr_care_work_size(int n, int m);
SR_EXPORT int sr_dare_work_size(int n, int m);
/* SR_RIC_OK or a failure code; info (may be NULL) says how it went. */
SR_EXPORT int sr_care(int n, int m, const double *A, const double *B, const double *Q, const double *R,
            double *X, double *work, sr_riccati_info *info);
SR_EXPORT int sr_dare(int n, int m, const double *A, const double *B, const double *Q, const double *R,
            const double *S, double *X, double *work, sr_riccati_info *info);
/* one line naming a code */
SR_EXPORT const char *sr_riccati_message(int code);

#endif
