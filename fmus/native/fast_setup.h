/* The fast controller's remaining set-up (controllers/lqr.py FastController) in plain C99 (libc,
 * libm), no allocation, no global state: the constants controllers/compiled.py
 * CompiledFastController packs besides the gain and the slow-manifold fit (rigid_fit.h
 * sr_manifold_fit), and the largest held step the FMU warns against
 * (FastController.hold_spectral_radius, .largest_stable_step). The gain and the fast subsystem
 * (A, B of Eq. 55, eps) come from lqr.h. tests/test_native_controller_setup.py holds them
 * against the Python.
 */
#ifndef SR_NATIVE_FAST_SETUP_H
#define SR_NATIVE_FAST_SETUP_H

#include "../../plant/kernel_common.h"   /* SR_EXPORT */

/* eps = 1 / sqrt(min K_delta), 1 / eps, 1 / eps^2 and 1 / diag(K~) (K~ = eps^2 K_delta) from the
 * stiffness diagonal k_diag (N; the last N - n1 entries are K_delta's). 0, or 1 if an entry of
 * K_delta is not > 0 (or not finite). */
SR_EXPORT int sr_fast_constants(int N, int n1, const double *k_diag, double *eps, double *inv_eps, double *inv_eps2,
                                double *inv_Ktilde);

/* doubles of `work` of the two functions below (n fast states, m inputs) */
SR_EXPORT int sr_hold_work_size(int n, int m);

/* The spectral radius of the fast subsystem (A/eps, B/eps: real time) under the gain K (m x n)
 * held over h seconds: rho(E11 - E12 K), E = expm([[A, B], [0, 0]] h / eps). NaN for a failure
 * (a non-finite exponential). */
SR_EXPORT double sr_hold_spectral_radius(int n, int m, const double *A, const double *B, double eps, const double *K,
                                         double h, double *work);

/* The largest hold with sr_hold_spectral_radius < 1: FastController.largest_stable_step's scan
 * (numpy.geomspace(h_min, h_max, int(10 log10(h_max / h_min)) + 1), then bisection by geometric
 * means to hi / lo <= 1 + rtol); h_max if every grid point is stable, 0 if h_min is not. */
SR_EXPORT double sr_largest_stable_step(int n, int m, const double *A, const double *B, double eps, const double *K,
                                        double h_min, double h_max, double rtol, double *work);

#endif
