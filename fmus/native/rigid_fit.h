/* The controllers' trigonometric fits of the plant at delta = 0 (controllers/rigid.py), in
 * plain C99 (libc, libm), no allocation, no global state:
 *
 * - sr_angle_design: the pair matrix S (phi = S q, the absolute-angle differences
 *   theta_b - theta_a, 0 <= a < b <= n) and sample configurations (relative_angle_design);
 * - sr_rigid_fit: M_ss(q) = K0 + sum_p [Kc_p cos(phi_p) + Ks_p sin(phi_p)] (FastRigidModel:
 *   the slow controller's nominal model, Eq. 15);
 * - sr_manifold_fit: M[:, :n+1](q) and the velocity-product coefficients C(q) of
 *   c(q, q', 0, 0) = [q'^T C_i(q) q']_i on the same basis (SlowManifoldModel: the fast
 *   controller's slow manifold, Eq. 14), as the coefficient matrix controllers/kernel.c reads.
 *
 * The plant is reached through a callback, mass(ctx, x, v, M, c): M(x) (N x N, row-major) and
 * c(x, v) (N) of Eq. 8, returning 0 (plant/kernel.c's sr_plant_mass_c has this form for its
 * sr_plant). The fits are exact (the basis spans the functions); the least squares is by
 * Householder QR on 4 samples per unknown plus 4, and the fit residual is checked as in
 * controllers/rigid.py (1e-10 of max|M_ss|; 1e-9 of each part's largest entry).
 * The samples are this file's own (splitmix64 of the seed, uniform on [-pi, pi)), not numpy's:
 * an exact fit does not depend on them beyond rounding.
 */
#ifndef SR_NATIVE_RIGID_FIT_H
#define SR_NATIVE_RIGID_FIT_H

#include "../../plant/kernel_common.h"   /* SR_EXPORT */

typedef int (*sr_mass_fn)(void *ctx, const double *x, const double *v, double *M, double *c);

enum {
    SR_FIT_OK = 0,
    SR_FIT_BAD_INPUT = 1,        /* n1 < 1, N < n1 */
    SR_FIT_SINGULAR = 2,         /* the design matrix has dependent columns (never with these samples) */
    SR_FIT_RESIDUAL = 3,         /* the basis does not fit (residual above the bound) */
    SR_FIT_PLANT = 4             /* the callback failed, or gave a non-finite value */
};

/* the seeds controllers/rigid.py gives its fits (here they seed this file's own samples) */
#define SR_FIT_SEED_RIGID 12345ULL
#define SR_FIT_SEED_MANIFOLD 54321ULL

/* P = n1 (n1 - 1) / 2 pairs, and 4 (2 P + 1) + 4 samples */
SR_EXPORT int sr_angle_pairs(int n1);
SR_EXPORT int sr_angle_samples(int n1);
/* S (P x n1), Q (samples x n1; may be NULL). 0 or SR_FIT_BAD_INPUT. */
SR_EXPORT int sr_angle_design(int n1, unsigned long long seed, double *S, double *Q);

/* doubles of `work` */
SR_EXPORT int sr_rigid_fit_work_size(int n1, int N);
SR_EXPORT int sr_manifold_fit_work_size(int n1, int N);

/* K0 (n1 x n1), Kc and Ks (P x n1^2 each), the relative residual (may be NULL). */
SR_EXPORT int sr_rigid_fit(int n1, int N, sr_mass_fn mass, void *ctx, unsigned long long seed, double *K0,
                           double *Kc, double *Ks, double *residual, double *work);

/* coef ((1 + 2 P) x (N n1 + N n1^2)): row 0 the constant term, rows 1..P the cosines, P+1..2P
 * the sines; columns M[:, :n1] row-major, then C (N, n1, n1) row-major. residual may be NULL. */
SR_EXPORT int sr_manifold_fit(int n1, int N, sr_mass_fn mass, void *ctx, unsigned long long seed, double *coef,
                              double *residual, double *work);

SR_EXPORT const char *sr_fit_message(int code);

#endif
