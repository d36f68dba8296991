/* Native model of the `DeadZoneActuator` FMU: the joint actuators' dead zone (Eqs. 19-22;
 * controllers/dead_zone.py, FMU fmus/dead_zone_fmu.py). The output is controllers/kernel.c's
 * sr_dead_zone_output (the same kernel the pythonfmu FMU calls), direct feedthrough of
 * tau_c<i>, tau_f<i>. State: the chatter watch of fmus/dead_zone_fmu.py (CHATTER_STEPS and
 * CHATTER_MIN generated from it). compiled_kernels is accepted and has no effect (this FMU is
 * the compiled kernel). Messages: DeadZoneParameters', in its order. */
#include <math.h>
#include <stdio.h>

#include "../common/model.h"
#include "config/DeadZoneActuator_config.h"
#include "controllers/kernel.c"

#define N1 SR_N_tau
#define NJ SR_N_b_l

typedef struct {
    double b_l[NJ], b_r[NJ], m_l[NJ], m_r[NJ];
    int arrangement;
} Work;

/* state: last torque [N1], last change [N1], reversals [N1], warned */
#define LAST 0
#define CHANGE N1
#define REVERSALS (2 * N1)
#define WARNED (3 * N1)

static int setup(const double *v, void *work, const sr_memory *mem, sr_msg *msg)
{
    static const char *const FIELD[4] = {"b_l", "b_r", "m_l", "m_r"};
    const unsigned *const VRS[4] = {SR_VRS_b_l, SR_VRS_b_r, SR_VRS_m_l, SR_VRS_m_r};
    static const char *const REASON[4] = {"must be < 0 (left width, Eq. 21)", "must be > 0 (right width, Eq. 21)",
                                          "must be > 0 (slope, Eq. 21)", "must be > 0 (slope, Eq. 21)"};
    Work *w = (Work *)work;
    double *dst[4];
    char r[32];
    int f, j;
    (void)mem;
    dst[0] = w->b_l, dst[1] = w->b_r, dst[2] = w->m_l, dst[3] = w->m_r;
    if (!(v[VR_arrangement] >= 0 && v[VR_arrangement] < SR_N_CHOICES_arrangement))
        return sr_fail(msg, "arrangement=%.0f: must be %s", v[VR_arrangement], SR_CHOICES_arrangement);
    for (f = 0; f < 4; f++)
        for (j = 0; j < NJ; j++)
            if (!isfinite(v[VRS[f][j]]))
                return sr_fail(msg, "%s%d=%s: must be finite", FIELD[f], j + 1, sr_repr(v[VRS[f][j]], r));
    for (f = 0; f < 4; f++)
        for (j = 0; j < NJ; j++) {
            const double x = v[VRS[f][j]];
            if (!(f == 0 ? x < 0 : x > 0))
                return sr_fail(msg, "%s%d=%s: %s", FIELD[f], j + 1, sr_repr(x, r), REASON[f]);
            dst[f][j] = x;
        }
    w->arrangement = (int)v[VR_arrangement];
    return 0;
}

static void reset(const double *v, const void *work, double *state)
{
    int i;
    (void)v;
    (void)work;
    for (i = 0; i <= WARNED; i++) state[i] = 0.0;
}

static void outputs(double *v, const void *work, const double *state, double t)
{
    const Work *w = (const Work *)work;
    sr_dead_zone dz;
    double u[2 * N1], tau[N1];
    int i;
    (void)state;
    (void)t;
    dz.n1 = N1;
    dz.b_l = w->b_l, dz.b_r = w->b_r, dz.m_l = w->m_l, dz.m_r = w->m_r;
    dz.arrangement = w->arrangement;
    for (i = 0; i < N1; i++) {
        u[i] = v[SR_VRS_tau_c[i]];
        u[N1 + i] = v[SR_VRS_tau_f[i]];
    }
    sr_dead_zone_output(&dz, u, tau);
    for (i = 0; i < N1; i++) v[SR_VRS_tau[i]] = tau[i];
}

/* The chatter watch (fmus/dead_zone_fmu.py DeadZoneActuator._step) on the last outputs. */
static int step(const double *v, const void *work, double *state, double t, double h, const sr_log *log,
                sr_msg *msg)
{
    char text[1024];
    int i;
    (void)work;
    (void)msg;
    if (state[WARNED] != 0.0) return 0;
    for (i = 0; i < N1; i++) {
        const double x = v[SR_VRS_tau[i]], d = x - state[LAST + i];
        state[REVERSALS + i] = (d * state[CHANGE + i] < 0.0 && fabs(d) > CHATTER_MIN) ? state[REVERSALS + i] + 1 : 0;
        state[CHANGE + i] = d;
        state[LAST + i] = x;
        if (state[REVERSALS + i] >= CHATTER_STEPS) {
            snprintf(text, sizeof text,
                     "%s flips every communication step (%.0f steps in a row, last change %.3g N m, t=%g): the "
                     "sampled loop is unstable at step %g s, a step beyond its stable limit (spacerobot stable-step); "
                     "its results are not the loop's", SR_VARS[SR_VRS_tau[i]].name, state[REVERSALS + i], d, t, h);
            log->warn(log->instance, text);
            state[WARNED] = 1.0;
            return 0;
        }
    }
    return 0;
}

const sr_model SR_MODEL = {SR_IDENTIFIER, SR_GUID, SR_N_VARS, SR_VARS, 1, 3 * N1 + 1, sizeof(Work),
                           setup, reset, outputs, step, NULL};
