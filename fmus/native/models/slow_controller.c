/* Native model of the `SlowController` FMU (fmus/slow_controller_fmu.py over controllers/dsc.py):
 * anti-dead-zone adaptive fuzzy dynamic surface control (Eqs. 24-36). Output and update are
 * controllers/kernel.c's sr_slow_output and sr_slow_step (the kernel the pythonfmu FMU calls with
 * compiled_kernels), on constants built here in C as controllers/compiled.py packs them:
 * controller_checks.c validates the parameters with the Python messages (sr_slow_check),
 * slow_setup.c gives the nominal plant, the fuzzy centres and the exact-update constants,
 * plant_setup.c and plant/kernel.c the nominal plant's mass matrix, rigid_fit.c its fit
 * (FastRigidModel). The plant fields this FMU does not carry (EI, k_chi, modal damping) are
 * PlantParameters' defaults (PLANT_EI, PLANT_K_CHI, PLANT_DAMPING, generated), as in the
 * pythonfmu FMU; they do not enter the rigid model.
 *
 * State: [started, v2d (n1), W_hat (n_rules x n1), mu_hat (n1)]: its size follows n_rules
 * (state_size). v2d(0) = v2~(0) from the inputs at the first communication point (latched by the
 * first doStep; outputs read before it use the same initial state from the inputs then set, as
 * the pythonfmu FMU's outputs do). compiled_kernels is accepted and has no effect (this FMU is
 * the compiled kernel). robust_term, robust_gain, robust_width, robust_rate_weight: the robust
 * anti-dead-zone term (not in the paper; controllers/dsc.py), in sr_slow_output.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "../common/model.h"
#include "config/SlowController_config.h"
#include "controllers/kernel.c"
#include "plant/kernel.c"
#include "fmus/native/controller_checks.h"
#include "fmus/native/plant_setup.h"
#include "fmus/native/rigid_fit.h"
#include "fmus/native/slow_setup.h"

#define NL PLANT_N_LINKS
#define NX PLANT_N
#define NQ (NL + 1)

static const int MODES[NL] = PLANT_MODES;
static const double EI[NL] = PLANT_EI;
static const double DAMPING[NX - NQ + 1] = PLANT_DAMPING;

typedef struct {
    double *mem;                 /* from the host: every array below */
    sr_slow C;                   /* the kernel's controller (points into mem) */
    double *scratch;             /* n_state - 1 */
} Work;

static int n_rules_of(const double *v)
{
    const double g = v[VR_n_rules];
    return g >= 1 && g <= 1e6 ? (int)g : 1;     /* (any other value is refused by setup) */
}

static size_t state_size(const double *v) { return 1 + (size_t)NQ * (size_t)(n_rules_of(v) + 2); }

static void release(void *work, const sr_memory *mem)
{
    Work *w = (Work *)work;
    if (w->mem) mem->free(w->mem);
    w->mem = NULL;
}

static int mass(void *ctx, const double *x, const double *v, double *M, double *c)
{
    return sr_plant_mass_c((const sr_plant *)ctx, x, v, M, c);
}

/* The nominal plant's rigid fit into S, K0, Kc, Ks (temporary arrays from the host). */
static int rigid_model(const sr_plant_params *nominal, double *S, double *K0, double *Kc, double *Ks,
                       const sr_memory *mem, sr_msg *msg)
{
    sr_plant_dims d;
    sr_plant_setup_out o;
    sr_plant P;
    double *t, *setup_work, *fit_work;
    int *it, code;
    size_t nn = (size_t)NX * NX, nt, n_d, n_i;
    if (sr_plant_sizes(NL, MODES, &d) || d.N != NX) return sr_fail(msg, "native slow controller: bad structure");
    nt = (size_t)d.nf * d.nf * nn;
    n_d = (size_t)sr_plant_setup_work_size(NL, MODES) + (size_t)sr_rigid_fit_work_size(NQ, NX) +
          (size_t)sr_plant_work_size(NX, d.nf) + (size_t)d.nb * d.nb + d.nb + nn + 2 * (size_t)NX + 2 * nt +
          2 * (size_t)d.max_nnz;
    n_i = (size_t)d.nf + 3 * (size_t)d.max_pairs + 1 + d.max_nnz;
    t = (double *)mem->alloc(n_d, sizeof(double));
    it = (int *)mem->alloc(n_i, sizeof(int));
    if (!t || !it) {
        if (t) mem->free(t);
        if (it) mem->free(it);
        return sr_fail(msg, "native slow controller: out of memory");
    }
    memset(&o, 0, sizeof o);
    setup_work = t;
    fit_work = setup_work + sr_plant_setup_work_size(NL, MODES);
    P.work = fit_work + sr_rigid_fit_work_size(NQ, NX);
    o.S = P.work + sr_plant_work_size(NX, d.nf);
    o.m = o.S + (size_t)d.nb * d.nb;
    o.R = o.m + d.nb;
    o.k_diag = o.R + nn;
    o.d_diag = o.k_diag + NX;
    o.Tr = o.d_diag + NX;
    o.Ti = o.Tr + nt;
    o.nz_r = o.Ti + nt;
    o.nz_i = o.nz_r + d.max_nnz;
    o.f_angle = it;
    o.pair_f = o.f_angle + d.nf;
    o.pair_g = o.pair_f + d.max_pairs;
    o.pair_start = o.pair_g + d.max_pairs;
    o.ij = o.pair_start + d.max_pairs + 1;
    code = sr_plant_setup(nominal, &o, setup_work);
    if (code == 0) {
        P.N = NX;
        P.n1 = NQ;
        P.nf = d.nf;
        P.npairs = o.npairs;
        P.f_angle = o.f_angle;
        P.pair_f = o.pair_f;
        P.pair_g = o.pair_g;
        P.pair_start = o.pair_start;
        P.ij = o.ij;
        P.Tr = o.nz_r;
        P.Ti = o.nz_i;
        P.R = o.R;
        P.k_diag = o.k_diag;
        P.d_diag = o.d_diag;
        P.has_damping = o.has_damping;
        sr_angle_design(NQ, SR_FIT_SEED_RIGID, S, NULL);
        code = sr_rigid_fit(NQ, NX, mass, &P, SR_FIT_SEED_RIGID, K0, Kc, Ks, NULL, fit_work);
        if (code) sr_fail(msg, "nominal rigid model: %s", sr_fit_message(code));
    } else
        sr_fail(msg, "nominal plant set-up failed (%s)", code == 2 ? "a non-finite tensor entry" : "structure");
    mem->free(t);
    mem->free(it);
    return code != 0;
}

static int setup(const double *v, void *work, const sr_memory *mem, sr_msg *msg)
{
    Work *w = (Work *)work;
    sr_slow_params s;
    sr_plant_params plant, nominal;
    double lengths[NL], rho[NL], hub_mass[NL], hub_inertia[NL], rho_nominal[NL];
    double *p;
    int k, gamma, P = sr_angle_pairs(NQ), dim = 4 * NQ;
    size_t n;
    release(work, mem);
    s.c1 = v[VR_c1], s.c2 = v[VR_c2], s.eta2 = v[VR_eta2], s.beta1 = v[VR_beta1], s.beta2 = v[VR_beta2];
    s.lambda1 = v[VR_lambda1], s.lambda2 = v[VR_lambda2];
    s.n_rules = (int)v[VR_n_rules], s.use_approximator = v[VR_use_approximator] != 0.0;
    s.fuzzy_centre_min = v[VR_fuzzy_centre_min], s.fuzzy_centre_max = v[VR_fuzzy_centre_max];
    s.fuzzy_width = v[VR_fuzzy_width];
    s.nominal_mass_factor = v[VR_nominal_mass_factor], s.nominal_inertia_factor = v[VR_nominal_inertia_factor];
    s.robust_term = v[VR_robust_term] != 0.0, s.robust_gain = v[VR_robust_gain], s.robust_width = v[VR_robust_width];
    s.robust_rate_weight = v[VR_robust_rate_weight];
    for (k = 0; k < NL; k++) {
        lengths[k] = v[SR_VRS_l[k + 1]];      /* (SR_VRS_l[0] is l0) */
        rho[k] = v[SR_VRS_rho[k]];
        hub_mass[k] = v[SR_VRS_hub_mass[k]];
        hub_inertia[k] = v[SR_VRS_hub_inertia[k]];
    }
    plant.n_links = NL, plant.modes = MODES;
    plant.l0 = v[VR_l0], plant.m0 = v[VR_m0], plant.J0 = v[VR_J0], plant.k_chi = PLANT_K_CHI;
    plant.lengths = lengths, plant.rho = rho, plant.EI = EI, plant.hub_mass = hub_mass;
    plant.hub_inertia = hub_inertia, plant.modal_damping = DAMPING;
    if (sr_slow_check(&s, &plant, msg->text, msg->size)) return 1;
    if (s.n_rules > 1000000) return sr_fail(msg, "n_rules=%d: more than this native FMU holds (10^6)", s.n_rules);
    gamma = s.n_rules;
    n = (size_t)P * NQ + (size_t)NQ * NQ + 2 * (size_t)P * NQ * NQ + 2 * (size_t)gamma * dim + NQ +
        (size_t)sr_slow_work_size(NQ, P, gamma) + (size_t)NQ * (gamma + 2);
    if (!(w->mem = (double *)mem->alloc(n, sizeof(double)))) return sr_fail(msg, "native slow controller: out of memory");
    p = w->mem;
    w->C.n1 = NQ, w->C.P = P;
    w->C.S = p, p += (size_t)P * NQ;
    w->C.K0 = p, p += (size_t)NQ * NQ;
    w->C.Kc = p, p += (size_t)P * NQ * NQ;
    w->C.Ks = p, p += (size_t)P * NQ * NQ;
    w->C.gamma = gamma, w->C.dim = dim;
    w->C.centres = p, p += (size_t)gamma * dim;
    w->C.inv2w2 = p, p += (size_t)gamma * dim;
    w->C.beta2 = p, p += NQ;
    w->C.work = p, p += sr_slow_work_size(NQ, P, gamma);
    w->scratch = p;
    w->C.c1 = s.c1, w->C.c2 = s.c2, w->C.eta2 = s.eta2, w->C.beta1 = s.beta1;
    w->C.lambda1 = s.lambda1, w->C.lambda2 = s.lambda2, w->C.use_approximator = s.use_approximator;
    w->C.robust_term = s.robust_term, w->C.robust_gain = s.robust_gain, w->C.robust_width = s.robust_width;
    w->C.robust_rate_weight = s.robust_rate_weight;
    for (k = 0; k < NQ; k++) ((double *)w->C.beta2)[k] = s.beta2;
    sr_nominal_plant(&plant, s.nominal_mass_factor, s.nominal_inertia_factor, &nominal, rho_nominal);
    if (rigid_model(&nominal, (double *)w->C.S, (double *)w->C.K0, (double *)w->C.Kc, (double *)w->C.Ks, mem, msg)) {
        release(work, mem);
        return 1;
    }
    sr_fuzzy_centres(gamma, s.fuzzy_centre_min, s.fuzzy_centre_max, dim, s.fuzzy_width, (double *)w->C.centres,
                     (double *)w->C.inv2w2);
    return 0;
}

static void reset(const double *v, const void *work, double *state)
{
    size_t i, n = state_size(v);
    (void)work;
    for (i = 0; i < n; i++) state[i] = 0.0;
}

static void inputs(const double *v, double *u)
{
    int i;
    for (i = 0; i < NQ; i++) {
        u[i] = v[SR_VRS_q[i]];
        u[NQ + i] = v[SR_VRS_dq[i]];
        u[2 * NQ + i] = v[SR_VRS_qd[i]];
        u[3 * NQ + i] = v[SR_VRS_dqd[i]];
    }
}

/* SlowController.initial_state: v2d = dqd - c1 (q - qd), W = 0, mu = 0 */
static void initial_state(const Work *w, const double *u, double *x, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++) x[i] = 0.0;
    for (i = 0; i < NQ; i++) x[i] = u[3 * NQ + i] - w->C.c1 * (u[i] - u[2 * NQ + i]);
}

static void outputs(double *v, const void *work, const double *state, double t)
{
    const Work *w = (const Work *)work;
    const size_t n = (size_t)NQ * (w->C.gamma + 2);
    double u[4 * NQ], tau[NQ];
    int i;
    (void)t;
    inputs(v, u);
    if (state[0] == 0.0) {              /* not started: the initial state of these inputs */
        initial_state(w, u, w->scratch, n);
        sr_slow_output(&w->C, w->scratch, u, tau);
    } else
        sr_slow_output(&w->C, state + 1, u, tau);
    for (i = 0; i < NQ; i++) v[SR_VRS_tau_c[i]] = tau[i];
}

static int step(const double *v, const void *work, double *state, double t, double h, const sr_log *log,
                sr_msg *msg)
{
    const Work *w = (const Work *)work;
    const int g = w->C.gamma;
    double u[4 * NQ], consts[7];
    char r[32], rt[32];
    int bad, i, k;
    (void)log;
    inputs(v, u);
    if (state[0] == 0.0) {
        initial_state(w, u, state + 1, (size_t)NQ * (g + 2));
        state[0] = 1.0;
    }
    sr_slow_step_constants(w->C.eta2, w->C.lambda1, w->C.lambda2, h, consts);
    bad = sr_slow_step(&w->C, state + 1, u, consts, w->scratch) - 1;
    if (bad >= 0) {               /* the state stays at its last finite value */
        const char *what = bad < NQ ? "v2d" : (bad < NQ + g * NQ ? "W_hat" : "mu_hat");
        char summary[256];
        const unsigned *const family[4] = {SR_VRS_q, SR_VRS_dq, SR_VRS_qd, SR_VRS_dqd};
        for (k = 0, i = 0; i < 6 && i < 4 * NQ; i++)        /* fmus/base.py _input_summary */
            k += snprintf(summary + k, sizeof summary - k, "%s%s=%.3g", i ? ", " : "",
                          SR_VARS[family[i / NQ][i % NQ]].name, u[i]);
        if (4 * NQ > 6) snprintf(summary + k, sizeof summary - k, ", ...");
        return sr_fail(msg, "controller state %s (entry %d) = %s at t=%s: not finite (inputs %s)", what, bad,
                       sr_repr(w->scratch[bad], r), sr_repr(t + h, rt), summary);
    }
    return 0;
}

const sr_model SR_MODEL = {SR_IDENTIFIER, SR_GUID, SR_N_VARS, SR_VARS, 1, 0, sizeof(Work),
                           setup, reset, outputs, step, release, state_size};
