/* The slow controller's set-up (controllers/dsc.py SlowController, controllers/fuzzy.py
 * FuzzyBasis) in plain C99 (libc, libm), no allocation, no global state: the constants that
 * controllers/compiled.py CompiledSlowController packs for controllers/kernel.c's sr_slow,
 * except the rigid model's fit (rigid_fit.h sr_rigid_fit on the nominal plant of
 * sr_nominal_plant). tests/test_native_controller_setup.py holds them against the Python.
 */
#ifndef SR_NATIVE_SLOW_SETUP_H
#define SR_NATIVE_SLOW_SETUP_H

#include "plant_setup.h"      /* sr_plant_params, SR_EXPORT */

/* nominal_plant_parameters: `nominal` is `true_` with m0 and rho scaled by mass_factor and J0 by
 * inertia_factor; its rho points into rho_store (n_links doubles), the rest into `true_`'s arrays. */
SR_EXPORT int sr_nominal_plant(const sr_plant_params *true_, double mass_factor, double inertia_factor,
                               sr_plant_params *nominal, double *rho_store);

/* evenly_spaced_centres (numpy.linspace(lo, hi, n_rules), or the midpoint for one rule) broadcast
 * over dim inputs, and FuzzyBasis's 0.5 / width^2: centres and inv2w2 (n_rules x dim each).
 * 0, or 1 for n_rules < 1 or dim < 1. */
SR_EXPORT int sr_fuzzy_centres(int n_rules, double lo, double hi, int dim, double width, double *centres,
                               double *inv2w2);

/* SlowController._step_constants(h): exp(-h / eta2), exp(-lambda1 h), I(lambda1, 0), I(lambda1, 1/eta2),
 * exp(-lambda2 h), I(lambda2, 0), I(lambda2, 1/eta2), I(a, b) = int_0^h e^(-a (h - s)) e^(-b s) ds. */
SR_EXPORT int sr_slow_step_constants(double eta2, double lambda1, double lambda2, double h, double *consts);

#endif
