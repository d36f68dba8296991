/* The controllers' parameter checks (controller_checks.h). */
#include <math.h>
#include <stdio.h>

#include "controller_checks.h"
#include "pyfmt.h"

static int fail(char *msg, size_t size, const char *name, double v, const char *reason)
{
    char r[64];
    sr_fmt_repr(r, sizeof r, v);
    if (msg && size) snprintf(msg, size, "%s=%s: %s", name, r, reason);
    return 1;
}

SR_EXPORT int sr_slow_check(const sr_slow_params *s, const sr_plant_params *plant, char *msg, size_t size)
{
    /* the Real parameters in slow_table order, then its positive() fields in __post_init__'s order */
    const char *const real_names[15] = {"c1", "c2", "eta2", "beta1", "beta2", "lambda1", "lambda2",
                                        "fuzzy_centre_min", "fuzzy_centre_max", "fuzzy_width",
                                        "nominal_mass_factor", "nominal_inertia_factor", "robust_gain",
                                        "robust_width", "robust_rate_weight"};
    const double reals[15] = {s->c1, s->c2, s->eta2, s->beta1, s->beta2, s->lambda1, s->lambda2, s->fuzzy_centre_min,
                              s->fuzzy_centre_max, s->fuzzy_width, s->nominal_mass_factor, s->nominal_inertia_factor,
                              s->robust_gain, s->robust_width, s->robust_rate_weight};
    /* c1 c2 eta2 beta1 lambda1 lambda2 factors robust_gain robust_width robust_rate_weight */
    static const int positive[11] = {0, 1, 2, 3, 5, 6, 10, 11, 12, 13, 14};
    int k;
    if (msg && size) msg[0] = '\0';
    for (k = 0; k < 15; k++)
        if (!isfinite(reals[k])) return fail(msg, size, real_names[k], reals[k], "must be finite");
    if (sr_plant_table_finite(plant, SR_SLOW_PLANT_FIELDS, msg, size)) return 1;
    if (sr_plant_params_check(plant, msg, size)) return 1;
    for (k = 0; k < 11; k++)
        if (!(reals[positive[k]] > 0))
            return fail(msg, size, real_names[positive[k]], reals[positive[k]], "must be finite and > 0");
    if (s->n_rules < 1) {
        if (msg && size) snprintf(msg, size, "n_rules=%d: must be an integer >= 1 (Table 1: 5)", s->n_rules);
        return 1;
    }
    if (!(s->beta2 > 0)) return fail(msg, size, "beta2", s->beta2, "must be finite and > 0");
    if (!(s->fuzzy_width > 0)) return fail(msg, size, "fuzzy_width", s->fuzzy_width, "must be finite and > 0");
    return 0;
}

/* controllers/lqr.py _weight for a scalar weight w: w I has the eigenvalue w */
static int weight(const char *name, double w, int definite, char *msg, size_t size)
{
    const double tol = 1e-12 * (fabs(w) > 1.0 ? fabs(w) : 1.0);
    char g[64];
    if (definite ? w <= tol : w < -tol) {
        sr_fmt_g(g, sizeof g, w, 3);
        if (msg && size)
            snprintf(msg, size, "%s: must be positive %s (min eigenvalue %s)", name, definite ? "definite" : "semi-definite",
                     g);
        return 1;
    }
    return 0;
}

SR_EXPORT int sr_fast_check(const sr_fast_params *f, const sr_plant_params *plant, char *msg, size_t size)
{
    const char *const real_names[4] = {"Q", "R", "sample_period", "reschedule_interval"};
    const double reals[4] = {f->Q, f->R, f->sample_period, f->reschedule_interval};
    char name[32];
    int k;
    if (msg && size) msg[0] = '\0';
    for (k = 0; k < 4; k++)
        if (!isfinite(reals[k])) return fail(msg, size, real_names[k], reals[k], "must be finite");
    for (k = 0; k <= plant->n_links; k++)
        if (!isfinite(f->q_design[k])) {
            snprintf(name, sizeof name, "q_design%d", k);
            return fail(msg, size, name, f->q_design[k], "must be finite");
        }
    if (sr_plant_table_finite(plant, SR_FAST_PLANT_FIELDS, msg, size)) return 1;
    if (f->design != 0 && f->design != 1) {
        if (msg && size) snprintf(msg, size, "design=%d: must be 0 (continuous) or 1 (discrete)", f->design);
        return 1;
    }
    if (sr_plant_params_check(plant, msg, size)) return 1;
    if (weight("Q", f->Q, 0, msg, size) || weight("R", f->R, 1, msg, size)) return 1;
    if (!(f->sample_period > 0)) return fail(msg, size, "sample_period", f->sample_period, "must be finite and > 0");
    if (!(f->reschedule_interval >= 0))
        return fail(msg, size, "reschedule_interval", f->reschedule_interval, "must be finite and >= 0");
    return 0;
}
