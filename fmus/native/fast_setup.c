/* The fast controller's remaining set-up (fast_setup.h). */
#include <math.h>
#include <string.h>

#include "fast_setup.h"
#include "linalg.h"

SR_EXPORT int sr_fast_constants(int N, int n1, const double *k_diag, double *eps, double *inv_eps, double *inv_eps2,
                                double *inv_Ktilde)
{
    double kmin = INFINITY, e, e2;
    int i;
    if (n1 < 1 || N <= n1) return 1;
    for (i = n1; i < N; i++) {
        if (!(k_diag[i] > 0.0) || !isfinite(k_diag[i])) return 1;
        if (k_diag[i] < kmin) kmin = k_diag[i];
    }
    e = 1.0 / sqrt(kmin);                /* plant/singular_perturbation.py RigidModel.eps */
    e2 = pow(e, 2.0);                    /* Python's eps**2 */
    *eps = e;
    *inv_eps = 1.0 / e;
    *inv_eps2 = 1.0 / e2;
    for (i = n1; i < N; i++) inv_Ktilde[i - n1] = 1.0 / (e2 * k_diag[i]);
    return 0;
}

SR_EXPORT int sr_hold_work_size(int n, int m)
{
    const int s = n + m;
    return 2 * s * s + 5 * s * s + n * n + 2 * n * n;
}

SR_EXPORT double sr_hold_spectral_radius(int n, int m, const double *A, const double *B, double eps, const double *K,
                                         double h, double *work)
{
    const int s = n + m;
    double *F = work, *E = F + s * s, *ew = E + s * s, *Phi = ew + 5 * s * s, *rw = Phi + n * n;
    int i, j, k;
    memset(F, 0, sizeof(double) * (size_t)s * (size_t)s);
    for (i = 0; i < n; i++) {            /* F h with F = [[A / eps, B / eps], [0, 0]] */
        for (j = 0; j < n; j++) F[i * s + j] = (A[i * n + j] / eps) * h;
        for (j = 0; j < m; j++) F[i * s + n + j] = (B[i * m + j] / eps) * h;
    }
    if (sr_expm(s, F, E, ew) != 0) return NAN;
    for (i = 0; i < n; i++)              /* E11 - E12 K */
        for (j = 0; j < n; j++) {
            double t = E[i * s + j];
            for (k = 0; k < m; k++) t -= E[i * s + n + k] * K[k * n + j];
            Phi[i * n + j] = t;
        }
    if (!sr_all_finite(n * n, Phi)) return NAN;
    return sr_spectral_radius(n, Phi, rw);
}

SR_EXPORT double sr_largest_stable_step(int n, int m, const double *A, const double *B, double eps, const double *K,
                                        double h_min, double h_max, double rtol, double *work)
{
    /* numpy.geomspace: 10 ** linspace(log10 h_min, log10 h_max, num), the ends exactly */
    const int num = (int)(10.0 * log10(h_max / h_min)) + 1;
    const double a = log10(h_min), b = log10(h_max), delta = b - a, div = (double)(num - 1);
    const double step = num > 1 ? delta / div : 0.0;
    double lo = 0.0, hi;
    int k, have_lo = 0;
    for (k = 0; k < num; k++) {
        double h;
        if (k == 0) h = h_min;
        else if (k == num - 1) h = h_max;
        else h = pow(10.0, step == 0.0 ? ((double)k / div) * delta + a : (double)k * step + a);
        if (sr_hold_spectral_radius(n, m, A, B, eps, K, h, work) < 1.0) {
            lo = h;
            have_lo = 1;
            continue;
        }
        if (!have_lo) return 0.0;
        hi = h;
        while (hi / lo > 1 + rtol) {
            const double mid = sqrt(lo * hi);
            if (sr_hold_spectral_radius(n, m, A, B, eps, K, mid, work) < 1.0)
                lo = mid;
            else
                hi = mid;
        }
        return lo;
    }
    return h_max;
}
