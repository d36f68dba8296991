/* The slow controller's set-up (slow_setup.h). */
#include <math.h>

#include "slow_setup.h"

SR_EXPORT int sr_nominal_plant(const sr_plant_params *true_, double mass_factor, double inertia_factor,
                               sr_plant_params *nominal, double *rho_store)
{
    int i;
    *nominal = *true_;
    nominal->m0 = true_->m0 * mass_factor;
    nominal->J0 = true_->J0 * inertia_factor;
    for (i = 0; i < true_->n_links; i++) rho_store[i] = true_->rho[i] * mass_factor;
    nominal->rho = rho_store;
    return 0;
}

SR_EXPORT int sr_fuzzy_centres(int n_rules, double lo, double hi, int dim, double width, double *centres,
                               double *inv2w2)
{
    const double iw = 0.5 / (width * width);
    int k, j;
    if (n_rules < 1 || dim < 1) return 1;
    for (k = 0; k < n_rules; k++) {
        double c;
        if (n_rules == 1)
            c = (lo + hi) / 2;
        else if (k == n_rules - 1)
            c = hi;                                 /* numpy.linspace: the endpoint exactly */
        else {
            const double delta = hi - lo, div = (double)(n_rules - 1), step = delta / div;
            c = step == 0.0 ? ((double)k / div) * delta + lo : (double)k * step + lo;
        }
        for (j = 0; j < dim; j++) {
            centres[k * dim + j] = c;
            inv2w2[k * dim + j] = iw;
        }
    }
    return 0;
}

/* controllers/dsc.py _int_exp: without cancellation or overflow (a, b >= 0) */
static double int_exp(double a, double b, double h)
{
    const double d = fabs(a - b) * h;
    const double phi1 = d < 1e-8 ? 1.0 - 0.5 * d : -expm1(-d) / d;
    return exp(-(a < b ? a : b) * h) * h * phi1;
}

SR_EXPORT int sr_slow_step_constants(double eta2, double lambda1, double lambda2, double h, double *consts)
{
    const double r = 1.0 / eta2;
    consts[0] = exp(-r * h);
    consts[1] = exp(-lambda1 * h);
    consts[2] = int_exp(lambda1, 0.0, h);
    consts[3] = int_exp(lambda1, r, h);
    consts[4] = exp(-lambda2 * h);
    consts[5] = int_exp(lambda2, 0.0, h);
    consts[6] = int_exp(lambda2, r, h);
    return 0;
}
