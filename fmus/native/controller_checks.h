/* The controllers' parameter checks in plain C99 (libc, libm), no allocation, no global state,
 * with the messages the pythonfmu FMUs log (docs/robustness.md "Invalid parameters per FMU";
 * the FMU parameter's name, Python's repr of the value), in the order those FMUs meet them:
 * every Real parameter finite in table order (fmus/base.py), then (FastController) the `design`
 * choice (ParameterTable.fields), then the plant copy (PlantParameters.nested_in:
 * sr_plant_params_check), then the controller's own fields (controllers/dsc.py
 * SlowControllerParameters, controllers/lqr.py FastControllerParameters with a scalar Q and R, as
 * the FMU sets them). 0, or 1 with the first failure's message (SR_PLANT_MSG_SIZE suffices).
 * `plant` is the controller's copy of the plant: its table's plant parameters, the others at
 * their defaults (plant/parameters.py PlantParameters). tests/test_native_controller_checks.py.
 */
#ifndef SR_NATIVE_CONTROLLER_CHECKS_H
#define SR_NATIVE_CONTROLLER_CHECKS_H

#include "plant_checks.h"

typedef struct {               /* the SlowController FMU's parameters (controllers/dsc.py slow_table) */
    double c1, c2, eta2, beta1, beta2, lambda1, lambda2;
    int n_rules, use_approximator;
    double fuzzy_centre_min, fuzzy_centre_max, fuzzy_width, nominal_mass_factor, nominal_inertia_factor;
    int robust_term;           /* the robust anti-dead-zone term (not in the paper) */
    double robust_gain, robust_width, robust_rate_weight;
} sr_slow_params;

typedef struct {               /* the FastController FMU's parameters (controllers/lqr.py fast_table) */
    double Q, R;
    int design;                /* 0 continuous, 1 discrete */
    double sample_period, reschedule_interval;
    const double *q_design;    /* n_links + 1 */
} sr_fast_params;

/* the plant fields each controller's table carries (SR_PLANT_F_* of plant_checks.h) */
#define SR_SLOW_PLANT_FIELDS (SR_PLANT_F_L0 | SR_PLANT_F_M0 | SR_PLANT_F_J0 | SR_PLANT_F_LENGTHS | SR_PLANT_F_RHO | \
                              SR_PLANT_F_HUB_MASS | SR_PLANT_F_HUB_INERTIA)
#define SR_FAST_PLANT_FIELDS (SR_PLANT_F_ALL & ~SR_PLANT_F_DAMPING)

SR_EXPORT int sr_slow_check(const sr_slow_params *s, const sr_plant_params *plant, char *msg, size_t size);
SR_EXPORT int sr_fast_check(const sr_fast_params *f, const sr_plant_params *plant, char *msg, size_t size);

#endif
