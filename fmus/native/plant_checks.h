/* The plant's parameter checks and run settings in plain C99 (libc, libm), no allocation, no
 * global state: what plant/parameters.py (PlantParameters, MAGNITUDE_LIMIT), plant/setup.py
 * (PlantSetup, plant_build: the bounds, MAX_SUBSTEP_RATE) and plant/integrator.py
 * (PlantIntegrator: omega_max, h_max, the substep count and MAX_SUBSTEPS) compute, with the
 * messages the pythonfmu FMUs log (the FMU parameter's name, Python's repr of the value).
 * Messages are written into a caller's buffer (truncated to its size, always terminated);
 * SR_PLANT_MSG_SIZE always suffices. tests/test_native_plant_checks.py holds every function
 * against the Python models.
 */
#ifndef SR_NATIVE_PLANT_CHECKS_H
#define SR_NATIVE_PLANT_CHECKS_H

#include <stddef.h>

#include "plant_setup.h"      /* sr_plant_params, SR_EXPORT */

#define SR_PLANT_MSG_SIZE 512
#define SR_MAGNITUDE_LIMIT 1e12          /* plant/parameters.py MAGNITUDE_LIMIT */
#define SR_DEFLECTION_LIMIT 0.5          /* plant/setup.py DEFLECTION_LIMIT (the default) */
#define SR_DIVERGENCE_LIMIT 1e6          /* plant/setup.py DIVERGENCE_LIMIT */
#define SR_MAX_SUBSTEP_RATE 1e7          /* plant/setup.py MAX_SUBSTEP_RATE */
#define SR_SUBSTEP_FRACTION 0.035        /* plant/integrator.py SUBSTEP_FRACTION (the default) */
#define SR_FREQUENCY_MARGIN 1.25         /* plant/integrator.py FREQUENCY_MARGIN */
#define SR_MAX_SUBSTEPS 2147483647       /* plant/integrator.py MAX_SUBSTEPS */

/* The plant FMU's Real parameters, in plant/setup.py plant_fmu_table order:
 *   l0 m0 J0 k_chi, per link i: l_i rho_i EI_i hub_mass_i hub_inertia_i, zeta_<c> per flexible
 *   coordinate c, deflection_limit, substep_fraction, <c>_start per coordinate, d<c>_start;
 * (the table's last entry, the Boolean compiled_kernels, is not among them).
 * Their count (0 for a bad structure), and the FMU name of entry k (0, or 1 if k is out of range). */
SR_EXPORT int sr_plant_fmu_reals(int n_links, const int *modes);
SR_EXPORT int sr_plant_fmu_name(int n_links, const int *modes, int k, char *buf, size_t size);
/* The name of coordinate k of x (docs/conventions.md: q0..qn, xi<i>_<j>, chi); 0 or 1. */
SR_EXPORT int sr_plant_coordinate_name(int n_links, const int *modes, int k, char *buf, size_t size);

/* PlantParameters.__post_init__'s checks, in its order (finite, > 0, >= 0, the magnitude
 * limits): 0, or 1 with the message of the first failure in the FMU's terms
 * ("l1=-1.0: must be > 0"). For a controller's copy of the plant (its uncarried fields at
 * their defaults, which pass). */
SR_EXPORT int sr_plant_params_check(const sr_plant_params *p, char *msg, size_t size);

/* fmus/base.py's first check, every Real parameter finite in table order, over the plant
 * parameters an FMU carries (plant/parameters.py plant_table's order: l0 m0 J0 k_chi, per link
 * l rho EI hub_mass hub_inertia, the zetas), `fields` a mask of SR_PLANT_F_* bits: 0, or 1 with
 * "<name>=<repr>: must be finite". */
#define SR_PLANT_F_L0 (1u << 0)
#define SR_PLANT_F_M0 (1u << 1)
#define SR_PLANT_F_J0 (1u << 2)
#define SR_PLANT_F_K_CHI (1u << 3)
#define SR_PLANT_F_LENGTHS (1u << 4)
#define SR_PLANT_F_RHO (1u << 5)
#define SR_PLANT_F_EI (1u << 6)
#define SR_PLANT_F_HUB_MASS (1u << 7)
#define SR_PLANT_F_HUB_INERTIA (1u << 8)
#define SR_PLANT_F_DAMPING (1u << 9)
#define SR_PLANT_F_ALL 0x3ffu
SR_EXPORT int sr_plant_table_finite(const sr_plant_params *p, unsigned fields, char *msg, size_t size);

/* The plant FMU's checks of its Real parameter vector `values` (sr_plant_fmu_reals of them):
 * every value finite in table order (fmus/base.py, before anything else), then
 * sr_plant_params_check, then PlantSetup's (substep_fraction in (0, 1], deflection_limit > 0).
 * 0, or 1 with the first failure's message. The substep rate needs the model: sr_plant_rate_check. */
SR_EXPORT int sr_plant_fmu_check(int n_links, const int *modes, const double *values, char *msg, size_t size);

/* The sr_plant_params of a checked vector: its arrays in `store` (sr_plant_fmu_store_size doubles). */
SR_EXPORT int sr_plant_fmu_store_size(int n_links, const int *modes);
SR_EXPORT int sr_plant_fmu_params(int n_links, const int *modes, const double *values, sr_plant_params *p,
                                  double *store);

/* omega_max of PlantIntegrator: FREQUENCY_MARGIN x max(top undamped natural frequency, 1) with
 * the frequencies from K v = w^2 M v, K = diag(k_diag), M the mass matrix (N x N) at
 * x_ref = [the q starts, 0 ...] (plant/setup.py). work: sr_plant_omega_work_size(N) doubles.
 * 0, or an eigen.h code (SR_EIG_NOT_DEFINITE: M not positive definite). */
SR_EXPORT int sr_plant_omega_work_size(int N);
SR_EXPORT int sr_plant_omega_max(int N, const double *M, const double *k_diag, double *omega_max, double *work);

/* plant_build's refusal: 0 if omega_max / substep_fraction <= MAX_SUBSTEP_RATE, else 1 with
 * its message naming substep_fraction. h_max of the integrator is substep_fraction / omega_max. */
SR_EXPORT int sr_plant_rate_check(double omega_max, double substep_fraction, char *msg, size_t size);

/* PlantIntegrator.substeps: n = max(1, ceil(h / h_max - 1e-9)); 0, or 1 with the message when n
 * exceeds MAX_SUBSTEPS (n is then left unchanged). */
SR_EXPORT int sr_plant_substeps(double h, double h_max, int *n, char *msg, size_t size);

/* plant_build's bounds: deflection_bound (N - n_links - 1: per flexible coordinate,
 * deflection_limit x its link's length, x l0 for chi) and state_bound (2 N: DIVERGENCE_LIMIT,
 * the flexible positions min(deflection bound, DIVERGENCE_LIMIT)). 0, or 1 for a bad structure. */
SR_EXPORT int sr_plant_bounds(int n_links, const int *modes, double deflection_limit, double l0,
                              const double *lengths, double *deflection_bound, double *state_bound);

/* repr(v) of a Python float (pyfmt.h), exported for the tests. */
SR_EXPORT int sr_py_repr(double v, char *buf, size_t size);
SR_EXPORT int sr_py_g(double v, int prec, char *buf, size_t size);

#endif
