/* Symmetric eigenvalues for the native set-up code: the cyclic Jacobi method on a symmetric
 * matrix, and the generalized symmetric-definite problem K v = lambda M v (M positive definite)
 * reduced to it by the Cholesky factor of M (C = L^-1 K L^-T), as scipy.linalg.eigh(K, M)
 * does. Plain C99 (libc, libm), no allocation, no global state; row-major matrices.
 */
#ifndef SR_NATIVE_EIGEN_H
#define SR_NATIVE_EIGEN_H

#include "../../plant/kernel_common.h"   /* SR_EXPORT */

enum {
    SR_EIG_OK = 0,
    SR_EIG_BAD_INPUT = 1,          /* n < 1 or a non-finite entry */
    SR_EIG_NOT_DEFINITE = 2,       /* M not (numerically) positive definite: no Cholesky factor */
    SR_EIG_NOT_CONVERGED = 3       /* Jacobi sweeps exhausted (never seen: a few sweeps suffice) */
};

/* doubles of `work` sr_sym_eigvals (n) and sr_gen_sym_eigvals (n) need */
SR_EXPORT int sr_sym_eig_work_size(int n);
SR_EXPORT int sr_gen_sym_eig_work_size(int n);

/* The eigenvalues of the symmetric n x n A (its lower triangle is used), ascending, into lam. */
SR_EXPORT int sr_sym_eigvals(int n, const double *A, double *lam, double *work);

/* The eigenvalues of K v = lambda M v (K symmetric, M symmetric positive definite; lower
 * triangles used), ascending, into lam. */
SR_EXPORT int sr_gen_sym_eigvals(int n, const double *K, const double *M, double *lam, double *work);

#endif
