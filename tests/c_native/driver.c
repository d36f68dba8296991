/* Runs each piece of fmus/native once on fixed data (the paper's plant, its fast subsystem at
 * Table 1's q_d, both LQR designs, a CARE and a DARE; the plant FMU's parameter checks, omega_max,
 * the substep count and bounds; the slow and fast controllers' fits and constants, the largest
 * stable hold), every work array malloc'ed at exactly the size its *_work_size function gives,
 * so that memcheck sees any access past it:
 *   cc -std=c99 -O1 -g -ffp-contract=off -I. tests/c_native/driver.c fmus/native/riccati.c \
 *      fmus/native/lqr.c fmus/native/plant_setup.c fmus/native/eigen.c fmus/native/plant_checks.c \
 *      fmus/native/rigid_fit.c fmus/native/slow_setup.c fmus/native/fast_setup.c \
 *      fmus/native/controller_checks.c plant/kernel.c -lm -o driver
 *   valgrind --error-exitcode=1 --leak-check=full ./driver
 * Exit 0 if every call returns 0. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "../../fmus/native/riccati.h"
#include "../../fmus/native/lqr.h"
#include "../../fmus/native/plant_setup.h"
#include "../../fmus/native/eigen.h"
#include "../../fmus/native/plant_checks.h"
#include "../../fmus/native/rigid_fit.h"
#include "../../fmus/native/slow_setup.h"
#include "../../fmus/native/fast_setup.h"
#include "../../fmus/native/controller_checks.h"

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

/* rigid_fit.h's callback: plant/kernel.c's M and c of the sr_plant ctx */
static int mass_cb(void *ctx, const double *x, const double *v, double *M, double *c)
{
    return sr_plant_mass_c((const sr_plant *)ctx, x, v, M, c);
}

/* sr_plant_setup of p into freshly allocated arrays, and the sr_plant over them */
static int setup_plant(const sr_plant_params *p, sr_plant_dims *d, sr_plant_setup_out *o, sr_plant *P)
{
    double *work;
    int code;
    if (sr_plant_sizes(p->n_links, p->modes, d)) return 1;
    o->S = dalloc(d->nb * d->nb); o->m = dalloc(d->nb); o->R = dalloc(d->N * d->N); o->k_diag = dalloc(d->N);
    o->d_diag = dalloc(d->N); o->Tr = dalloc(d->nf * d->nf * d->N * d->N); o->Ti = dalloc(d->nf * d->nf * d->N * d->N);
    o->f_angle = ialloc(d->nf); o->pair_f = ialloc(d->max_pairs); o->pair_g = ialloc(d->max_pairs);
    o->pair_start = ialloc(d->max_pairs + 1); o->ij = ialloc(d->max_nnz); o->nz_r = dalloc(d->max_nnz);
    o->nz_i = dalloc(d->max_nnz);
    work = dalloc(sr_plant_setup_work_size(p->n_links, p->modes));
    code = sr_plant_setup(p, o, work);
    free(work);
    P->N = d->N; P->n1 = d->n1; P->nf = d->nf; P->npairs = o->npairs; P->f_angle = o->f_angle; P->pair_f = o->pair_f;
    P->pair_g = o->pair_g; P->pair_start = o->pair_start; P->ij = o->ij; P->Tr = o->nz_r; P->Ti = o->nz_i; P->R = o->R;
    P->k_diag = o->k_diag; P->d_diag = o->d_diag; P->has_damping = o->has_damping;
    P->work = dalloc(sr_plant_work_size(d->N, d->nf));
    return code;
}

static void free_plant(sr_plant_setup_out *o, sr_plant *P)
{
    free(o->S); free(o->m); free(o->R); free(o->k_diag); free(o->d_diag); free(o->Tr); free(o->Ti); free(o->f_angle);
    free(o->pair_f); free(o->pair_g); free(o->pair_start); free(o->ij); free(o->nz_r); free(o->nz_i); free(P->work);
}

/* The plant FMU's checks and run settings, the controllers' set-up: failures counted */
static int setup_pieces(const sr_plant_params *p, const sr_plant *P, const double *qd)
{
    const int n_links = p->n_links, *modes = p->modes, N = P->N, n1 = P->n1, n = 2 * (N - n1);
    const int nr = sr_plant_fmu_reals(n_links, modes);
    char msg[SR_PLANT_MSG_SIZE], name[64];
    double *values = dalloc(nr), *store = dalloc(sr_plant_fmu_store_size(n_links, modes)), *work, *M, *x, *v, *c;
    double omega = 0.0, db[8], sb[16], eps, inv_eps, inv_eps2, inv_kt[8], consts[7], *A, *B, *K, *Xi, *Q, *R;
    double rho_store[2];
    sr_plant_params q, nominal;
    sr_plant_dims nd;
    sr_plant_setup_out no;
    sr_plant NP;
    sr_riccati_info info;
    int i, k, code, failures = 0, nsub = 0;

    /* the default vector (plant/setup.py plant_fmu_table's starts, at Table 1) */
    k = 0;
    values[k++] = p->l0; values[k++] = p->m0; values[k++] = p->J0; values[k++] = p->k_chi;
    for (i = 0; i < n_links; i++) {
        values[k++] = p->lengths[i]; values[k++] = p->rho[i]; values[k++] = p->EI[i];
        values[k++] = p->hub_mass[i]; values[k++] = p->hub_inertia[i];
    }
    for (i = 0; i < N - n1; i++) values[k++] = p->modal_damping[i];
    values[k++] = SR_DEFLECTION_LIMIT;
    values[k++] = SR_SUBSTEP_FRACTION;
    for (i = 0; i < 2 * N; i++) values[k++] = i < n1 ? qd[i] : 0.0;
    failures += k != nr;
    code = sr_plant_fmu_check(n_links, modes, values, msg, sizeof msg);
    failures += code != 0;
    sr_plant_fmu_params(n_links, modes, values, &q, store);
    failures += sr_plant_params_check(&q, msg, sizeof msg) != 0;
    values[4 + 5] = -1.0;                      /* l2 */
    code = sr_plant_fmu_check(n_links, modes, values, msg, sizeof msg);
    sr_plant_fmu_name(n_links, modes, nr - 1, name, sizeof name);
    printf("plant checks: %d on the defaults, l2 = -1: '%s'; %d Real parameters, the last %s\n", 0, msg, nr, name);
    failures += code != 1;
    values[4 + 5] = p->lengths[1];
    code = sr_plant_fmu_check(n_links, modes, values, msg, 8);           /* truncated, terminated */
    failures += code != 0;

    /* omega_max at x_ref = [q starts, 0], the substep rate, substeps of 1 ms, the bounds */
    M = dalloc(N * N); x = dalloc(N); v = dalloc(N); c = dalloc(N);
    for (i = 0; i < n1; i++) x[i] = qd[i];
    sr_plant_mass_c(P, x, v, M, c);
    work = dalloc(sr_plant_omega_work_size(N));
    code = sr_plant_omega_max(N, M, P->k_diag, &omega, work);
    free(work);
    failures += code != 0;
    failures += sr_plant_rate_check(omega, SR_SUBSTEP_FRACTION, msg, sizeof msg) != 0;
    failures += sr_plant_rate_check(omega, 1e-300, msg, sizeof msg) != 1;
    failures += sr_plant_substeps(1e-3, SR_SUBSTEP_FRACTION / omega, &nsub, msg, sizeof msg) != 0;
    failures += sr_plant_bounds(n_links, modes, SR_DEFLECTION_LIMIT, p->l0, p->lengths, db, sb) != 0;
    printf("omega_max %.15g rad/s, %d substeps per 1 ms, bounds %g %g\n", omega, nsub, db[0], sb[n1]);

    /* the slow controller: the nominal plant's rigid fit, centres, constants */
    sr_nominal_plant(p, 0.9, 1.1, &nominal, rho_store);
    failures += setup_plant(&nominal, &nd, &no, &NP) != 0;
    {
        const int P_ = sr_angle_pairs(n1);
        double *K0 = dalloc(n1 * n1), *Kc = dalloc(P_ * n1 * n1), *Ks = dalloc(P_ * n1 * n1), res = 0.0;
        double *centres = dalloc(5 * 4 * n1), *inv2w2 = dalloc(5 * 4 * n1), *coef;
        work = dalloc(sr_rigid_fit_work_size(n1, N));
        code = sr_rigid_fit(n1, N, mass_cb, &NP, SR_FIT_SEED_RIGID, K0, Kc, Ks, &res, work);
        free(work);
        printf("rigid fit: %d (%s, residual %.2e) K0[0] %.15g\n", code, sr_fit_message(code), res, K0[0]);
        failures += code != 0;
        failures += sr_fuzzy_centres(5, -2.0, 2.0, 4 * n1, 1.0, centres, inv2w2) != 0;
        sr_slow_step_constants(0.01, 0.01, 0.01, 1e-3, consts);
        coef = dalloc((1 + 2 * P_) * (N * n1 + N * n1 * n1));
        work = dalloc(sr_manifold_fit_work_size(n1, N));
        code = sr_manifold_fit(n1, N, mass_cb, (void *)P, SR_FIT_SEED_MANIFOLD, coef, &res, work);
        free(work);
        printf("manifold fit: %d (residual %.2e) coef[0] %.15g; centres %g..%g, consts[0] %.15g\n", code, res,
               coef[0], centres[0], centres[4 * 4 * n1], consts[0]);
        failures += code != 0;
        free(K0); free(Kc); free(Ks); free(centres); free(inv2w2); free(coef);
    }
    free_plant(&no, &NP);

    /* the fast controller: constants, the fast subsystem and gain at q_d, the largest stable hold */
    failures += sr_fast_constants(N, n1, P->k_diag, &eps, &inv_eps, &inv_eps2, inv_kt) != 0;
    A = dalloc(n * n); B = dalloc(n * n1); K = dalloc(n1 * n); Xi = dalloc(n * n); Q = dalloc(n * n); R = dalloc(n1 * n1);
    for (i = 0; i < n; i++) Q[i * n + i] = 1.0;
    for (i = 0; i < n1; i++) R[i * n1 + i] = 1.0;
    work = dalloc(sr_lqr_work_size(N, n1));
    failures += sr_fast_subsystem(N, n1, M, P->k_diag, A, B, &eps, work) != 0;
    failures += sr_lqr_design(N, n1, M, P->k_diag, Q, R, 0, 5e-5, K, Xi, &eps, work, &info) != 0;
    free(work);
    work = dalloc(sr_hold_work_size(n, n1));
    printf("hold radius at 50 us %.15g, largest stable hold %.15g s\n",
           sr_hold_spectral_radius(n, n1, A, B, eps, K, 5e-5, work),
           sr_largest_stable_step(n, n1, A, B, eps, K, 1e-7, 1.0, 1e-3, work));
    free(work);
    free(A); free(B); free(K); free(Xi); free(Q); free(R);
    {   /* the controllers' parameter checks at their defaults (accepted), then a bad R */
        const sr_slow_params sp = {10.0, 20.0, 0.01, 20.0, 0.01, 0.01, 0.01, 5, 1, -2.0, 2.0, 1.0, 0.9, 1.1, 0, 5.5, 2e-3, 1.0};
        sr_fast_params fp = {1.0, 1.0, 0, 1e-3, 0.0, NULL};
        fp.q_design = qd;
        failures += sr_slow_check(&sp, p, msg, sizeof msg) != 0;
        failures += sr_fast_check(&fp, p, msg, sizeof msg) != 0;
        fp.R = 0.0;
        failures += sr_fast_check(&fp, p, msg, sizeof msg) != 1;
        printf("controller checks: R = 0: '%s'\n", msg);
    }
    free(values); free(store); free(M); free(x); free(v); free(c);
    return failures;
}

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
    failures += setup_pieces(&p, &P, qd);
    free(o.S); free(o.m); free(o.R); free(o.k_diag); free(o.d_diag); free(o.Tr); free(o.Ti); free(o.f_angle);
    free(o.pair_f); free(o.pair_g); free(o.pair_start); free(o.ij); free(o.nz_r); free(o.nz_i);
    free(P.work); free(x); free(v); free(M); free(c); free(Q); free(R); free(K); free(Xi);
    return failures ? 1 : 0;
}
