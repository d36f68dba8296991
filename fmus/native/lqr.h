/* The fast controller's LQR designs as controllers/lqr.py makes them (FastController.gain_at),
 * in plain C99 (libc, libm), no allocation, no global state:
 *
 * - sr_fast_subsystem: A and B of Eq. 55 at one configuration q (plant/singular_perturbation.py
 *   RigidModel.fast_subsystem) from the mass matrix M(q, delta = 0) and the stiffness diagonal;
 * - sr_lqr_continuous: the paper's design (Eqs. 56-58), K = R^-1 B^T Xi (lqr.continuous_lqr);
 * - sr_lqr_discrete: the sampled-data design for a zero-order hold over Ts seconds of real time
 *   (lqr.zoh_cost by Van Loan's exponential, lqr.discrete_lqr);
 * - sr_lqr_design: the chain of the three for M at q (design 0 continuous, 1 discrete).
 * Row-major matrices; every function returns 0 or a code of riccati.h (SR_RIC_*), with
 * SR_RIC_BAD_INPUT for a mass matrix that cannot be inverted, a non-positive stiffness or
 * sample period.
 */
#ifndef SR_NATIVE_LQR_H
#define SR_NATIVE_LQR_H

#include "../../plant/kernel_common.h"   /* SR_EXPORT */
#include "riccati.h"

/* doubles of `work`: N coordinates, n1 rigid ones (n = 2 (N - n1) fast states, m = n1 inputs) */
SR_EXPORT int sr_lqr_work_size(int N, int n1);

/* A (n x n), B (n x n1) of Eq. 55 and eps (eps^2 = 1 / min diag K_delta) from M (N x N, at q
 * with delta = 0) and k_diag (N; its last N - n1 entries are K_delta's diagonal). */
SR_EXPORT int sr_fast_subsystem(int N, int n1, const double *M, const double *k_diag, double *A, double *B,
                                double *eps, double *work);

/* K (m x n), Xi (n x n) of the continuous design on (A, B, Q, R). */
SR_EXPORT int sr_lqr_continuous(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                                double *K, double *Xi, double *work, sr_riccati_info *info);

/* K (m x n), Xi (n x n) of the discrete design for the sample period Ts (s) on (A, B) in the
 * fast time of Eq. 55 (eps = 1: already in real time). */
SR_EXPORT int sr_lqr_discrete(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                              double Ts, double eps, double *K, double *Xi, double *work, sr_riccati_info *info);

/* The whole design at M: design 0 continuous, 1 discrete (Ts, eps from sr_fast_subsystem). */
SR_EXPORT int sr_lqr_design(int N, int n1, const double *M, const double *k_diag, const double *Q, const double *R,
                            int design, double Ts, double *K, double *Xi, double *eps, double *work,
                            sr_riccati_info *info);

#endif
