/* Runs each piece of fmus/native once on fixed data (the paper's plant, its fast subsystem at
 * Table 1's q_d, both LQR designs, a CARE and a DARE), every work array malloc'ed at exactly
 * the size its *_work_size function gives, so that memcheck sees any access past it:
 *   cc -std=c99 -O1 -g -ffp-contract=off -I. tests/c_native/driver.c fmus/native/riccati.c \
 *      fmus/native/lqr.c fmus/native/plant_setup.c plant/kernel.c -lm -o driver
 *   valgrind --error-exitcode=1 --leak-check=full ./driver
 * Exit 0 if every call returns 0. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "../../fmus/native/riccati.h"
#include "../../fmus/native/lqr.h"
#include "../../fmus/native/plant_setup.h"

typedef struct {             /* plant/kernel.c's sr_plant (plant/compiled.py _SrPlant) */
    int N, n1, nf, npairs;
    const int *f_angle, *pair_f, *pair_g, *pair_start, *ij;
    const double *Tr, *Ti, *R, *k_diag, *d_diag;
    int has_damping;
    double *work;
} sr_plant;
int sr_plant_work_size(int N, int nf);
int sr_plant_mass_c(const sr_plant *P, const double *x, const double *v, double *M, double *c);

static double *dalloc(int n) { return (double *)calloc((size_t)n, sizeof(double)); }
static int *ialloc(int n) { return (int *)calloc((size_t)n, sizeof(int)); }

int main(void)
{
    const int modes[2] = {2, 2};
    const double lengths[2] = {1.5, 1.0}, rho[2] = {3.5, 1.1}, EI[2] = {50.0, 50.0}, zero2[2] = {0.0, 0.0};
    const double damping[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
    const double pi = 3.14159265358979323846, qd[3] = {-pi / 4, pi / 2, pi / 3};
    sr_plant_params p = {2, modes, 1.5, 40.0, 34.17, 500.0, lengths, rho, EI, zero2, zero2, damping};
    sr_plant_dims d;
    sr_plant_setup_out o;
    sr_plant P;
    sr_riccati_info info;
    double *work, *x, *v, *M, *c, *Q, *R, *K, *Xi, eps;
    int N, n1, n, i, code, failures = 0;

    if (sr_plant_sizes(2, modes, &d)) return 2;
    N = d.N; n1 = d.n1; n = 2 * (N - n1);
    o.S = dalloc(d.nb * d.nb); o.m = dalloc(d.nb); o.R = dalloc(N * N); o.k_diag = dalloc(N); o.d_diag = dalloc(N);
    o.Tr = dalloc(d.nf * d.nf * N * N); o.Ti = dalloc(d.nf * d.nf * N * N); o.f_angle = ialloc(d.nf);
    o.pair_f = ialloc(d.max_pairs); o.pair_g = ialloc(d.max_pairs); o.pair_start = ialloc(d.max_pairs + 1);
    o.ij = ialloc(d.max_nnz); o.nz_r = dalloc(d.max_nnz); o.nz_i = dalloc(d.max_nnz);
    work = dalloc(sr_plant_setup_work_size(2, modes));
    code = sr_plant_setup(&p, &o, work);
    free(work);
    printf("plant_setup: %d (N %d, nf %d, %d pairs, %d nonzeros, total mass %.6f)\n", code, N, d.nf, o.npairs,
           o.nnz, o.total_mass);
    failures += code != 0;

    P.N = N; P.n1 = n1; P.nf = d.nf; P.npairs = o.npairs; P.f_angle = o.f_angle; P.pair_f = o.pair_f;
    P.pair_g = o.pair_g; P.pair_start = o.pair_start; P.ij = o.ij; P.Tr = o.nz_r; P.Ti = o.nz_i; P.R = o.R;
    P.k_diag = o.k_diag; P.d_diag = o.d_diag; P.has_damping = o.has_damping; P.work = dalloc(sr_plant_work_size(N, d.nf));
    x = dalloc(N); v = dalloc(N); M = dalloc(N * N); c = dalloc(N);
    for (i = 0; i < n1; i++) x[i] = qd[i];
    sr_plant_mass_c(&P, x, v, M, c);

    Q = dalloc(n * n); R = dalloc(n1 * n1); K = dalloc(n1 * n); Xi = dalloc(n * n);
    for (i = 0; i < n; i++) Q[i * n + i] = 1.0;
    for (i = 0; i < n1; i++) R[i * n1 + i] = 1.0;
    work = dalloc(sr_lqr_work_size(N, n1));
    code = sr_lqr_design(N, n1, M, o.k_diag, Q, R, 0, 5e-5, K, Xi, &eps, work, &info);
    printf("lqr continuous: %d (%s; %d iterations, residual %.2e) K[0] %.15g eps %.15g\n", code,
           sr_riccati_message(code), info.iterations, info.residual, K[0], eps);
    failures += code != 0;
    for (i = 0; i < n1; i++) R[i * n1 + i] = 30.0;
    code = sr_lqr_design(N, n1, M, o.k_diag, Q, R, 1, 1e-3, K, Xi, &eps, work, &info);
    printf("lqr discrete 1 ms: %d (%s; %d iterations, residual %.2e) K[0] %.15g\n", code,
           sr_riccati_message(code), info.iterations, info.residual, K[0]);
    failures += code != 0;
    free(work);

    {   /* a bare CARE and DARE (with a cross term) of a small system, work at exact size */
        const double A[9] = {0.1, 1.0, 0.0, 0.0, -0.2, 1.0, -1.0, 0.3, 0.5}, B[6] = {0.0, 1.0, 1.0, 0.0, 0.5, 1.0};
        const double Q3[9] = {2.0, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 1.0}, R2[4] = {1.0, 0.2, 0.2, 2.0};
        const double S[6] = {0.01, 0.0, 0.0, 0.02, 0.0, 0.0};
        double X[9];
        double *w = dalloc(sr_care_work_size(3, 2));
        code = sr_care(3, 2, A, B, Q3, R2, X, w, &info);
        printf("care: %d (%d iterations, residual %.2e) X[0] %.15g\n", code, info.iterations, info.residual, X[0]);
        failures += code != 0;
        free(w);
        w = dalloc(sr_dare_work_size(3, 2));
        code = sr_dare(3, 2, A, B, Q3, R2, S, X, w, &info);
        printf("dare: %d (%d iterations, residual %.2e) X[0] %.15g\n", code, info.iterations, info.residual, X[0]);
        failures += code != 0;
        free(w);
    }
    free(o.S); free(o.m); free(o.R); free(o.k_diag); free(o.d_diag); free(o.Tr); free(o.Ti); free(o.f_angle);
    free(o.pair_f); free(o.pair_g); free(o.pair_start); free(o.ij); free(o.nz_r); free(o.nz_i);
    free(P.work); free(x); free(v); free(M); free(c); free(Q); free(R); free(K); free(Xi);
    return failures ? 1 : 0;
}
