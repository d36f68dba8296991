/* Native model of the `FastController` FMU (fmus/fast_controller_fmu.py over controllers/lqr.py):
 * LQR vibration control of the fast subsystem (Eqs. 14, 55-58). The output is
 * controllers/kernel.c's sr_fast_output (the kernel the pythonfmu FMU calls with
 * compiled_kernels) on constants built here in C: controller_checks.c validates the parameters
 * with the Python messages (sr_fast_check), plant_setup.c and plant/kernel.c give the plant's
 * mass matrix and stiffness, rigid_fit.c the slow-manifold fit (SlowManifoldModel), lqr.c the
 * gain (continuous or discrete design at q_design, and at the measured q when rescheduled),
 * fast_setup.c 1/eps, 1/eps^2, 1/diag(K~) and the largest held step. The plant's modal damping
 * (not a parameter of this FMU) is PlantParameters' default, as in the pythonfmu FMU.
 *
 * State: [K (n1 x 2 nd), has_next, next reschedule time, reschedules, step limit] (the pythonfmu
 * FMU's _gain_K, _gain_next (inf: has_next 0), _gain_count, _step_limit). The too-large-step
 * warning is once per instance and step size (steps within a relative STEP_TOLERANCE of one
 * warned about are the same): the warned sizes are the instance's, not its state's, as in the
 * pythonfmu FMU (kept in a block of `work` that setup does not rebuild; at most MAX_WARNED).
 * compiled_kernels is accepted and has no effect (this FMU is the compiled kernel).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "../common/model.h"
#include "config/FastController_config.h"
#include "controllers/kernel.c"
#include "plant/kernel.c"
#include "fmus/native/controller_checks.h"
#include "fmus/native/fast_setup.h"
#include "fmus/native/lqr.h"
#include "fmus/native/plant_setup.h"
#include "fmus/native/rigid_fit.h"

#define NL PLANT_N_LINKS
#define NX PLANT_N
#define NQ (NL + 1)
#define ND (NX - NQ)
#define NF (2 * ND)                  /* fast states */
#define NK (NQ * NF)                 /* gain entries */
#define MAX_WARNED 64

static const int MODES[NL] = PLANT_MODES;
static const double DAMPING[ND + 1] = PLANT_DAMPING;
static const char *const DESIGN[2] = {"continuous", "discrete"};

/* state layout */
#define S_K 0
#define S_HAS_NEXT NK
#define S_NEXT (NK + 1)
#define S_COUNT (NK + 2)
#define S_LIMIT (NK + 3)
#define N_STATE (NK + 4)

typedef struct {
    double *mem;                 /* from the host: the set-up's arrays */
    int *imem;
    double *warned;              /* from the host, kept across set-ups: [count, sizes (MAX_WARNED)] */
    sr_plant P;                  /* the plant's M and c (for rescheduling) */
    sr_fast C;                   /* the kernel's controller (K: the state's) */
    double *M, *c, *x, *zero, *A, *B, *Xi, *Q, *R, *lqr_work;
    double K0[NK];               /* the design at q_design */
    double step_limit, reschedule_interval, sample_period;
    int design;
} Work;

static void free_setup(Work *w, const sr_memory *mem)
{
    if (w->mem) mem->free(w->mem);
    if (w->imem) mem->free(w->imem);
    w->mem = NULL;
    w->imem = NULL;
}

static void release(void *work, const sr_memory *mem)
{
    Work *w = (Work *)work;
    free_setup(w, mem);
    if (w->warned) mem->free(w->warned);
    w->warned = NULL;
}

static int mass(void *ctx, const double *x, const double *v, double *M, double *c)
{
    return sr_plant_mass_c((const sr_plant *)ctx, x, v, M, c);
}

/* The gain K (NQ x NF) at configuration q into K; 0, or nonzero with the reason. A and B keep
 * the fast subsystem, eps its scale. */
static int design_at(const Work *w, const double *q, double *K, double *eps, sr_msg *msg)
{
    sr_riccati_info info;
    int k, code;
    for (k = 0; k < NX; k++) w->x[k] = k < NQ ? q[k] : 0.0;
    sr_plant_mass_c(&w->P, w->x, w->zero, w->M, w->c);
    code = sr_fast_subsystem(NX, NQ, w->M, w->P.k_diag, w->A, w->B, eps, w->lqr_work);
    if (code == 0)
        code = w->design == 0 ? sr_lqr_continuous(NF, NQ, w->A, w->B, w->Q, w->R, K, w->Xi, w->lqr_work, &info)
                              : sr_lqr_discrete(NF, NQ, w->A, w->B, w->Q, w->R, w->sample_period, *eps, K, w->Xi,
                                                w->lqr_work, &info);
    if (code) return sr_fail(msg, "%s LQR design failed: %s", DESIGN[w->design], sr_riccati_message(code));
    return 0;
}

static int setup(const double *v, void *work, const sr_memory *mem, sr_msg *msg)
{
    Work *w = (Work *)work;
    sr_fast_params f;
    sr_plant_params plant;
    sr_plant_dims d;
    sr_plant_setup_out o;
    double lengths[NL], rho[NL], EI[NL], hub_mass[NL], hub_inertia[NL], q_design[NQ], eps, eps_fs;
    double *p, *setup_work, *fit_work, *hold_work;
    int *ip, k, code;
    const int P = sr_angle_pairs(NQ), ncoef = NX * NQ + NX * NQ * NQ;
    size_t nn = (size_t)NX * NX, nt, n_d, n_i;
    free_setup(w, mem);
    f.Q = v[VR_Q], f.R = v[VR_R], f.design = (int)v[VR_design];
    f.sample_period = v[VR_sample_period], f.reschedule_interval = v[VR_reschedule_interval];
    for (k = 0; k < NQ; k++) q_design[k] = v[SR_VRS_q_design[k]];
    f.q_design = q_design;
    for (k = 0; k < NL; k++) {
        lengths[k] = v[SR_VRS_l[k + 1]];      /* (SR_VRS_l[0] is l0) */
        rho[k] = v[SR_VRS_rho[k]];
        EI[k] = v[SR_VRS_EI[k]];
        hub_mass[k] = v[SR_VRS_hub_mass[k]];
        hub_inertia[k] = v[SR_VRS_hub_inertia[k]];
    }
    plant.n_links = NL, plant.modes = MODES;
    plant.l0 = v[VR_l0], plant.m0 = v[VR_m0], plant.J0 = v[VR_J0], plant.k_chi = v[VR_k_chi];
    plant.lengths = lengths, plant.rho = rho, plant.EI = EI, plant.hub_mass = hub_mass;
    plant.hub_inertia = hub_inertia, plant.modal_damping = DAMPING;
    if (sr_fast_check(&f, &plant, msg->text, msg->size)) return 1;
    if (sr_plant_sizes(NL, MODES, &d) || d.N != NX) return sr_fail(msg, "native fast controller: bad structure");
    nt = (size_t)d.nf * d.nf * nn;
    n_d = (size_t)sr_plant_setup_work_size(NL, MODES) + (size_t)sr_manifold_fit_work_size(NQ, NX) +
          (size_t)sr_plant_work_size(NX, d.nf) + (size_t)d.nb * d.nb + d.nb + nn + 2 * (size_t)NX + 2 * nt +
          2 * (size_t)d.max_nnz +                                         /* the plant */
          nn + 3 * (size_t)NX + 3 * (size_t)NF * NF + (size_t)NF * NQ + (size_t)NQ * NQ +
          (size_t)sr_lqr_work_size(NX, NQ) + (size_t)sr_hold_work_size(NF, NQ) +    /* the designs */
          (size_t)P * NQ + (size_t)(1 + 2 * P) * ncoef + ND + (size_t)sr_fast_work_size(NQ, NX, P);
    n_i = (size_t)d.nf + 3 * (size_t)d.max_pairs + 1 + d.max_nnz;
    w->mem = (double *)mem->alloc(n_d, sizeof(double));
    w->imem = (int *)mem->alloc(n_i, sizeof(int));
    if (!w->warned) w->warned = (double *)mem->alloc(1 + MAX_WARNED, sizeof(double));
    if (!w->mem || !w->imem || !w->warned) {
        release(work, mem);
        return sr_fail(msg, "native fast controller: out of memory");
    }
    memset(&o, 0, sizeof o);
    p = w->mem;
    setup_work = p, p += sr_plant_setup_work_size(NL, MODES);
    fit_work = p, p += sr_manifold_fit_work_size(NQ, NX);
    w->P.work = p, p += sr_plant_work_size(NX, d.nf);
    o.S = p, p += (size_t)d.nb * d.nb;
    o.m = p, p += d.nb;
    o.R = p, p += nn;
    o.k_diag = p, p += NX;
    o.d_diag = p, p += NX;
    o.Tr = p, p += nt;
    o.Ti = p, p += nt;
    o.nz_r = p, p += d.max_nnz;
    o.nz_i = p, p += d.max_nnz;
    w->M = p, p += nn;
    w->c = p, p += NX;
    w->x = p, p += NX;
    w->zero = p, p += NX;
    w->A = p, p += (size_t)NF * NF;
    w->Xi = p, p += (size_t)NF * NF;
    w->Q = p, p += (size_t)NF * NF;
    w->B = p, p += (size_t)NF * NQ;
    w->R = p, p += (size_t)NQ * NQ;
    w->lqr_work = p, p += sr_lqr_work_size(NX, NQ);
    hold_work = p, p += sr_hold_work_size(NF, NQ);
    w->C.S = p, p += (size_t)P * NQ;
    w->C.coef = p, p += (size_t)(1 + 2 * P) * ncoef;
    w->C.inv_Ktilde = p, p += ND;
    w->C.work = p;
    ip = w->imem;
    o.f_angle = ip, ip += d.nf;
    o.pair_f = ip, ip += d.max_pairs;
    o.pair_g = ip, ip += d.max_pairs;
    o.pair_start = ip, ip += d.max_pairs + 1;
    o.ij = ip;
    code = sr_plant_setup(&plant, &o, setup_work);
    if (code) {
        free_setup(w, mem);
        return sr_fail(msg, "plant set-up failed (%s)", code == 2 ? "a non-finite tensor entry" : "structure");
    }
    w->P.N = NX, w->P.n1 = NQ, w->P.nf = d.nf, w->P.npairs = o.npairs;
    w->P.f_angle = o.f_angle, w->P.pair_f = o.pair_f, w->P.pair_g = o.pair_g, w->P.pair_start = o.pair_start;
    w->P.ij = o.ij, w->P.Tr = o.nz_r, w->P.Ti = o.nz_i, w->P.R = o.R, w->P.k_diag = o.k_diag;
    w->P.d_diag = o.d_diag, w->P.has_damping = o.has_damping;
    for (k = 0; k < NX; k++) w->zero[k] = 0.0;
    /* the slow manifold (SlowManifoldModel) and the kernel's constants */
    w->C.n1 = NQ, w->C.N = NX, w->C.P = P;
    sr_angle_design(NQ, SR_FIT_SEED_MANIFOLD, (double *)w->C.S, NULL);
    if ((code = sr_manifold_fit(NQ, NX, mass, &w->P, SR_FIT_SEED_MANIFOLD, (double *)w->C.coef, NULL, fit_work))) {
        free_setup(w, mem);
        return sr_fail(msg, "slow-manifold model: %s", sr_fit_message(code));
    }
    if (sr_fast_constants(NX, NQ, o.k_diag, &eps, &w->C.inv_eps, &w->C.inv_eps2, (double *)w->C.inv_Ktilde)) {
        free_setup(w, mem);
        return sr_fail(msg, "native fast controller: a modal stiffness not > 0");
    }
    /* the design at q_design (Q I, R I) and the largest held step of its fast subsystem */
    for (k = 0; k < NF * NF; k++) w->Q[k] = k % (NF + 1) == 0 ? f.Q : 0.0;
    for (k = 0; k < NQ * NQ; k++) w->R[k] = k % (NQ + 1) == 0 ? f.R : 0.0;
    w->design = f.design, w->sample_period = f.sample_period, w->reschedule_interval = f.reschedule_interval;
    if (design_at(w, q_design, w->K0, &eps_fs, msg)) {
        free_setup(w, mem);
        return 1;
    }
    w->step_limit = sr_largest_stable_step(NF, NQ, w->A, w->B, eps_fs, w->K0, 1e-7, 1.0, 1e-3, hold_work);
    w->C.K = NULL;
    return 0;
}

static void reset(const double *v, const void *work, double *state)
{
    const Work *w = (const Work *)work;
    (void)v;
    memcpy(state + S_K, w->K0, sizeof w->K0);
    state[S_HAS_NEXT] = w->reschedule_interval > 0 ? 1.0 : 0.0;
    state[S_NEXT] = w->reschedule_interval > 0 ? w->reschedule_interval : 0.0;
    state[S_COUNT] = 0.0;
    state[S_LIMIT] = w->step_limit;
}

static void inputs(const double *v, double *u)
{
    int i, k = 0;
    for (i = 0; i < SR_N_VARS; i++)        /* [x, x', tau_c] in value-reference order */
        if (SR_VARS[i].causality == SR_INPUT) u[k++] = v[i];
}

static void outputs(double *v, const void *work, const double *state, double t)
{
    const Work *w = (const Work *)work;
    sr_fast C = w->C;
    double u[2 * NX + NQ], tau[NQ];
    int i;
    (void)t;
    inputs(v, u);
    C.K = state + S_K;
    if (sr_fast_output(&C, u, tau))       /* M_ss not positive definite: the wrapper's non-finite output */
        for (i = 0; i < NQ; i++) tau[i] = NAN;
    for (i = 0; i < NQ; i++) v[SR_VRS_tau_f[i]] = tau[i];
}

static int step(const double *v, const void *work, double *state, double t, double h, const sr_log *log,
                sr_msg *msg)
{
    const Work *w = (const Work *)work;
    double *warned = w->warned, u[2 * NX + NQ], eps;
    int k, seen = 0;
    if (h > state[S_LIMIT]) {
        for (k = 0; k < (int)warned[0] && !seen; k++)
            seen = fabs(h - warned[1 + k]) <= STEP_TOLERANCE * warned[1 + k];
        if (!seen && (int)warned[0] < MAX_WARNED) {
            char text[1024];
            warned[1 + (int)warned[0]] = h;
            warned[0] += 1.0;
            snprintf(text, sizeof text,
                     "communication step %g s at t=%g is beyond %.3g s, the largest step the %s LQR's fast subsystem "
                     "tolerates when its output is held over a step: expect divergence or torque chatter (use a "
                     "shorter step, or design=1 with sample_period=%g)", h, t, state[S_LIMIT], DESIGN[w->design], h);
            log->warn(log->instance, text);
        }
    }
    /* gain scheduling at communication points, with the q measured there (maybe_reschedule) */
    if (state[S_HAS_NEXT] != 0.0 && !(t + h + 1e-12 < state[S_NEXT])) {
        const double T = w->reschedule_interval;
        double K[NK];
        inputs(v, u);
        if (design_at(w, u, K, &eps, msg)) return 1;
        memcpy(state + S_K, K, sizeof K);
        state[S_COUNT] += 1.0;
        state[S_NEXT] = (floor((t + h) / T + 1e-9) + 1) * T;
    }
    return 0;
}

const sr_model SR_MODEL = {SR_IDENTIFIER, SR_GUID, SR_N_VARS, SR_VARS, 1, N_STATE, sizeof(Work),
                           setup, reset, outputs, step, release, NULL};
