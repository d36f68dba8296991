/* Native model of the `SpaceRobotPlant` FMU (fmus/plant_fmu.py over plant/setup.py and
 * plant/integrator.py): the planar free-floating space robot, Eq. 8, integrated over each
 * communication step by plant/kernel.c's sr_plant_step (the kernel the pythonfmu FMU calls:
 * RK4 substeps and the state bounds in one call).
 *
 * Set-up from the parameters (fmus/native/): plant_checks.c validates them with the Python
 * messages (sr_plant_fmu_check, then the substep rate), plant_setup.c builds the tensors the
 * kernel needs (sr_plant_setup, as plant/model.py and plant/compiled.py), eigen.c gives
 * omega_max at the start configuration (sr_plant_omega_max, as PlantIntegrator), and the
 * bounds (sr_plant_bounds, as plant_build). Its arrays (their sizes follow from the structure,
 * PLANT_MODES, fixed when the FMU is built) come from the host's memory callbacks, once per
 * instance (or per restored state's check), freed by `release`.
 *
 * State: y = [x; x'] (docs/conventions.md order). Outputs: y, and the energy and angular
 * momentum of sr_plant_invariants (computed only when read: `lazy`, model.h). doStep: the
 * failures of fmus/plant_fmu.py (StepFailure texts: the Cholesky failure, the divergence limit,
 * the small-deflection bound) and
 * PlantIntegrator.substeps' refusal (as fmus/base.py reports a ValueError). compiled_kernels is
 * accepted and has no effect (this FMU is the compiled kernel).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "../common/model.h"
#include "config/SpaceRobotPlant_config.h"
#include "plant/kernel.c"
#include "fmus/native/plant_checks.h"
#include "fmus/native/pyfmt.h"

#define NL PLANT_N_LINKS
#define NX PLANT_N
#define NQ (NL + 1)
#define NFLEX (NX - NQ)
#define NREAL (4 + 5 * NL + NFLEX + 2 + 2 * NX)      /* sr_plant_fmu_reals (checked in setup) */
#define START (4 + 5 * NL + NFLEX + 2)               /* first <c>_start among them */

static const int MODES[NL] = PLANT_MODES;

typedef struct {
    double *mem;                 /* from the host: every double array below */
    int *imem;                   /* from the host: every int array of P */
    int mapped;                  /* real_vr and out_vr filled */
    unsigned real_vr[NREAL];     /* the Real parameters in plant_fmu_table order */
    unsigned out_vr[2 * NX];      /* the state outputs: x, then x' */
    sr_plant P;                  /* the kernel's model (points into mem, imem) */
    double *bound, *scratch, *deflection_bound;
    double h_max;
} Work;

static int find(const char *name, int causality)
{
    int i;
    for (i = 0; i < SR_N_VARS; i++)
        if (SR_VARS[i].causality == causality && strcmp(SR_VARS[i].name, name) == 0) return i;
    return -1;
}

/* The value references of the parameters and state outputs, by their names (plant_checks). */
static int map_names(Work *w, sr_msg *msg)
{
    char name[64], dname[66];
    int k, vr;
    if (sr_plant_fmu_reals(NL, MODES) != NREAL)
        return sr_fail(msg, "native plant: %d Real parameters, this build has %d", sr_plant_fmu_reals(NL, MODES), NREAL);
    for (k = 0; k < NREAL; k++) {
        sr_plant_fmu_name(NL, MODES, k, name, sizeof name);
        if ((vr = find(name, SR_PARAMETER)) < 0) return sr_fail(msg, "native plant: no parameter %s", name);
        w->real_vr[k] = (unsigned)vr;
    }
    for (k = 0; k < NX; k++) {
        sr_plant_coordinate_name(NL, MODES, k, name, sizeof name);
        snprintf(dname, sizeof dname, "d%s", name);
        if ((vr = find(name, SR_OUTPUT)) < 0) return sr_fail(msg, "native plant: no output %s", name);
        w->out_vr[k] = (unsigned)vr;
        if ((vr = find(dname, SR_OUTPUT)) < 0) return sr_fail(msg, "native plant: no output %s", dname);
        w->out_vr[NX + k] = (unsigned)vr;
    }
    w->mapped = 1;
    return 0;
}

/* the double and int arrays of the set-up, in one block each */
typedef struct {
    double *store, *setup_work, *kernel_work, *omega_work, *M, *c, *x_ref, *zero;
    sr_plant_setup_out o;
} Arrays;

static void arrays(const sr_plant_dims *d, double *mem, int *imem, Arrays *a)
{
    const size_t nn = (size_t)NX * NX, t = (size_t)d->nf * d->nf * nn;
    double *p = mem;
    int *q = imem;
#define TAKE(dst, count) ((dst) = p, p += (count))
#define TAKEI(dst, count) ((dst) = q, q += (count))
    memset(a, 0, sizeof *a);
    TAKE(a->store, sr_plant_fmu_store_size(NL, MODES));
    TAKE(a->setup_work, sr_plant_setup_work_size(NL, MODES));
    TAKE(a->kernel_work, sr_plant_work_size(NX, d->nf));
    TAKE(a->omega_work, sr_plant_omega_work_size(NX));
    TAKE(a->M, nn);
    TAKE(a->c, NX);
    TAKE(a->x_ref, NX);
    TAKE(a->zero, NX);
    TAKE(a->o.S, (size_t)d->nb * d->nb);
    TAKE(a->o.m, d->nb);
    TAKE(a->o.R, nn);
    TAKE(a->o.k_diag, NX);
    TAKE(a->o.d_diag, NX);
    TAKE(a->o.Tr, t);
    TAKE(a->o.Ti, t);
    TAKE(a->o.nz_r, d->max_nnz);
    TAKE(a->o.nz_i, d->max_nnz);
    p += 5 * NX;                                   /* bound (2 NX), scratch (2 NX), deflection bound */
    TAKEI(a->o.f_angle, d->nf);
    TAKEI(a->o.pair_f, d->max_pairs);
    TAKEI(a->o.pair_g, d->max_pairs);
    TAKEI(a->o.pair_start, d->max_pairs + 1);
    TAKEI(a->o.ij, d->max_nnz);
#undef TAKE
#undef TAKEI
}

static size_t n_doubles(const sr_plant_dims *d)
{
    const size_t nn = (size_t)NX * NX;
    return (size_t)sr_plant_fmu_store_size(NL, MODES) + (size_t)sr_plant_setup_work_size(NL, MODES) +
           (size_t)sr_plant_work_size(NX, d->nf) + (size_t)sr_plant_omega_work_size(NX) + nn + 3 * (size_t)NX +
           (size_t)d->nb * d->nb + d->nb + nn + 2 * (size_t)NX + 2 * (size_t)d->nf * d->nf * nn +
           2 * (size_t)d->max_nnz + 5 * (size_t)NX;
}

static size_t n_ints(const sr_plant_dims *d) { return (size_t)d->nf + 3 * (size_t)d->max_pairs + 1 + d->max_nnz; }

static void release(void *work, const sr_memory *mem)
{
    Work *w = (Work *)work;
    if (w->mem) mem->free(w->mem);
    if (w->imem) mem->free(w->imem);
    w->mem = NULL;
    w->imem = NULL;
}

static int setup(const double *v, void *work, const sr_memory *mem, sr_msg *msg)
{
    Work *w = (Work *)work;
    double values[NREAL], omega_max;
    sr_plant_dims d;
    sr_plant_params p;
    Arrays a;
    int k, code;
    if (!w->mapped && map_names(w, msg)) return 1;
    for (k = 0; k < NREAL; k++) values[k] = v[w->real_vr[k]];
    if (sr_plant_fmu_check(NL, MODES, values, msg->text, msg->size)) return 1;
    if (sr_plant_sizes(NL, MODES, &d) || d.N != NX) return sr_fail(msg, "native plant: bad structure");
    if (!w->mem) {
        w->mem = (double *)mem->alloc(n_doubles(&d), sizeof(double));
        w->imem = (int *)mem->alloc(n_ints(&d), sizeof(int));
        if (!w->mem || !w->imem) {
            release(work, mem);
            return sr_fail(msg, "native plant: out of memory");
        }
    }
    arrays(&d, w->mem, w->imem, &a);
    w->bound = a.o.nz_i + d.max_nnz;
    w->scratch = w->bound + 2 * NX;
    w->deflection_bound = w->scratch + 2 * NX;
    sr_plant_fmu_params(NL, MODES, values, &p, a.store);
    code = sr_plant_setup(&p, &a.o, a.setup_work);
    if (code) return sr_fail(msg, "plant set-up failed (%s)", code == 2 ? "a non-finite tensor entry" : "structure");
    w->P.N = NX;
    w->P.n1 = NQ;
    w->P.nf = d.nf;
    w->P.npairs = a.o.npairs;
    w->P.f_angle = a.o.f_angle;
    w->P.pair_f = a.o.pair_f;
    w->P.pair_g = a.o.pair_g;
    w->P.pair_start = a.o.pair_start;
    w->P.ij = a.o.ij;
    w->P.Tr = a.o.nz_r;
    w->P.Ti = a.o.nz_i;
    w->P.R = a.o.R;
    w->P.k_diag = a.o.k_diag;
    w->P.d_diag = a.o.d_diag;
    w->P.has_damping = a.o.has_damping;
    w->P.work = a.kernel_work;
    /* omega_max at x_ref = [the q starts, 0 ...] (plant_build), M from the kernel */
    for (k = 0; k < NX; k++) {
        a.x_ref[k] = k < NQ ? values[START + k] : 0.0;
        a.zero[k] = 0.0;
    }
    sr_plant_mass_c(&w->P, a.x_ref, a.zero, a.M, a.c);
    if (sr_plant_omega_max(NX, a.M, a.o.k_diag, &omega_max, a.omega_work))
        return sr_fail(msg, "mass matrix at the start configuration not positive definite");
    if (sr_plant_rate_check(omega_max, values[START - 1], msg->text, msg->size)) return 1;
    w->h_max = values[START - 1] / omega_max;
    sr_plant_bounds(NL, MODES, values[START - 2], p.l0, p.lengths, w->deflection_bound, w->bound);
    return 0;
}

static void reset(const double *v, const void *work, double *state)
{
    const Work *w = (const Work *)work;
    int k;
    for (k = 0; k < 2 * NX; k++) state[k] = v[w->real_vr[START + k]];
}

static void outputs(double *v, const void *work, const double *state, double t)
{
    const Work *w = (const Work *)work;
    int k;
    (void)t;
    for (k = 0; k < 2 * NX; k++) v[w->out_vr[k]] = state[k];
}

/* The invariants, computed only when read (as the pythonfmu FMU's getters do): a mass matrix
 * and M v, a quarter of an RK4 substep, saved on every step nobody reads them. */
static int lazy(unsigned int vr) { return vr == VR_energy || vr == VR_angular_momentum; }

static void invariants(double *v, const void *work, const double *state)
{
    const Work *w = (const Work *)work;
    double inv[2];
    sr_plant_invariants(&w->P, state, inv);
    v[VR_energy] = inv[0];
    v[VR_angular_momentum] = inv[1];
}

/* fmus/base.py _input_summary: "tau0=1.23, tau1=..." (.3g, at most 6) */
static void input_summary(const double *v, char *buf, size_t size)
{
    size_t k = 0;
    int i;
    char g[64];
    buf[0] = '\0';
    for (i = 0; i < SR_N_tau && i < 6 && k < size; i++) {
        sr_fmt_g(g, sizeof g, v[SR_VRS_tau[i]], 3);
        k += snprintf(buf + k, size - k, "%s%s=%s", i ? ", " : "", SR_VARS[SR_VRS_tau[i]].name, g);
    }
    if (SR_N_tau > 6 && k < size) snprintf(buf + k, size - k, ", ...");
}

/* SpaceRobotPlant._diverged_within */
static int diverged_within(const double *v, sr_msg *msg, double t, double h, const char *why)
{
    char rt[32], rth[32], rh[32], torques[512];
    input_summary(v, torques, sizeof torques);
    return sr_fail(msg, "plant state diverged between t=%s and t=%s (%s) under the torques %s (communication step %s "
                   "too large for the closed loop, or torques beyond any actuator?)", sr_repr(t, rt),
                   sr_repr(t + h, rth), why, torques, sr_repr(h, rh));
}

/* SpaceRobotPlant._check_state on the new state y: 0, or 1 with the message */
static int check_state(const Work *w, const double *y, double t, double h, sr_msg *msg)
{
    char a[64], b[64], c[64];
    int i, j = -1;
    double worst = 0.0;
    for (i = 0; i < 2 * NX; i++)
        if (!(fabs(y[i]) < SR_DIVERGENCE_LIMIT))
            return sr_fail(msg, "plant state diverged: %s=%s at t=%s (communication step %s too large for the closed "
                           "loop?)", SR_VARS[w->out_vr[i]].name, (sr_fmt_repr(a, sizeof a, y[i]), a), sr_repr(t + h, b),
                           sr_repr(h, c));
    for (i = 0; i < NFLEX; i++)
        if (fabs(y[NQ + i]) > w->deflection_bound[i]) break;
    if (i == NFLEX) return 0;
    for (i = 0; i < NFLEX; i++) {          /* numpy argmax of |y| / bound: the first largest */
        const double r = fabs(y[NQ + i]) / w->deflection_bound[i];
        if (j < 0 || r > worst) j = i, worst = r;
    }
    {
        char rh[32];
        sr_fmt_g(a, sizeof a, y[NQ + j], 4);
        sr_fmt_g(b, sizeof b, t + h, 9);
        sr_fmt_g(c, sizeof c, w->deflection_bound[j], 3);
        return sr_fail(msg, "%s=%s m at t=%s: beyond the small-deflection bound %s m (deflection_limit x length); the "
                       "closed loop has diverged (communication step %s too large?)", SR_VARS[w->out_vr[NQ + j]].name,
                       a, b, c, sr_repr(h, rh));
    }
}

static int step(const double *v, const void *work, double *state, double t, double h, const sr_log *log,
                sr_msg *msg)
{
    const Work *w = (const Work *)work;
    double tau[NQ];
    char text[512], why[128], rt[32];
    int i, n, info;
    (void)log;
    for (i = 0; i < NQ; i++) tau[i] = v[SR_VRS_tau[i]];
    if (sr_plant_substeps(h, w->h_max, &n, text, sizeof text))     /* fmus/base.py on a ValueError */
        return sr_fail(msg, "ValueError: %s at t=%s", text, sr_repr(t, rt));
    info = sr_plant_step(&w->P, state, tau, h, n, w->bound, w->scratch);
    if (info == 0) return 0;
    if (info > 0) {
        snprintf(why, sizeof why, "mass matrix not positive definite (Cholesky pivot %d)", info - 1);
        return diverged_within(v, msg, t, h, why);
    }
    if (check_state(w, w->scratch, t, h, msg)) return 1;
    snprintf(why, sizeof why, "state %d at its bound", -info - 1);     /* (only at equality) */
    return diverged_within(v, msg, t, h, why);
}

const sr_model SR_MODEL = {SR_IDENTIFIER, SR_GUID, SR_N_VARS, SR_VARS, 0, 2 * NX, sizeof(Work),
                           setup, reset, outputs, step, release, NULL, lazy, invariants};
