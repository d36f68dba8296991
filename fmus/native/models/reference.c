/* Native model of the `Reference` FMU: the desired trajectory q_d(t), q_d'(t), q_d''(t)
 * (controllers/reference.py Reference.at; FMU fmus/reference_fmu.py). No inputs, no state:
 * the outputs are functions of the current communication point.
 * Parameters q_desired<i>, q_start<i>, profile (0 constant, 1 quintic), duration; the messages
 * those of ReferenceParameters, in its order (the profile code first, ParameterTable.fields). */
#include <math.h>

#include "../common/model.h"
#include "config/Reference_config.h"

#define N1 SR_N_q_desired

static int setup(const double *v, void *work, const sr_memory *mem, sr_msg *msg)
{
    char r[32];
    int i;
    (void)mem;
    (void)work;
    if (!(v[VR_profile] >= 0 && v[VR_profile] < SR_N_CHOICES_profile))
        return sr_fail(msg, "profile=%.0f: must be %s", v[VR_profile], SR_CHOICES_profile);
    for (i = 0; i < N1; i++)
        if (!isfinite(v[SR_VRS_q_desired[i]]))
            return sr_fail(msg, "q_desired%d=%s: must be finite", i, sr_repr(v[SR_VRS_q_desired[i]], r));
    for (i = 0; i < N1; i++)
        if (!isfinite(v[SR_VRS_q_start[i]]))
            return sr_fail(msg, "q_start%d=%s: must be finite", i, sr_repr(v[SR_VRS_q_start[i]], r));
    if (!(isfinite(v[VR_duration]) && v[VR_duration] > 0))
        return sr_fail(msg, "duration=%s: must be finite and > 0", sr_repr(v[VR_duration], r));
    return 0;
}

static void reset(const double *v, const void *work, double *state)
{
    (void)v;
    (void)work;
    (void)state;
}

/* Reference.at(t), term by term as the numpy reference (pow as Python's float **). */
static void outputs(double *v, const void *work, const double *state, double t)
{
    int i;
    (void)work;
    (void)state;
    if (v[VR_profile] == 0) {            /* constant set-point */
        for (i = 0; i < N1; i++) {
            v[SR_VRS_qd[i]] = v[SR_VRS_q_desired[i]];
            v[SR_VRS_dqd[i]] = 0.0;
            v[SR_VRS_ddqd[i]] = 0.0;
        }
        return;
    } else {
        const double T = v[VR_duration];
        double s = t / T, pos, vel, acc;
        if (s < 0.0) s = 0.0;
        if (s > 1.0) s = 1.0;
        pos = 10 * pow(s, 3) - 15 * pow(s, 4) + 6 * pow(s, 5);
        vel = (30 * pow(s, 2) - 60 * pow(s, 3) + 30 * pow(s, 4)) / T;
        acc = (60 * s - 180 * pow(s, 2) + 120 * pow(s, 3)) / pow(T, 2);
        for (i = 0; i < N1; i++) {
            const double q0 = v[SR_VRS_q_start[i]], d = v[SR_VRS_q_desired[i]] - q0;
            v[SR_VRS_qd[i]] = q0 + d * pos;
            v[SR_VRS_dqd[i]] = d * vel;
            v[SR_VRS_ddqd[i]] = d * acc;
        }
    }
}

const sr_model SR_MODEL = {SR_IDENTIFIER, SR_GUID, SR_N_VARS, SR_VARS, 0, 0, 0, setup, reset, outputs, NULL, NULL};
