/* What the FMI 2.0 and FMI 3.0 wrappers (fmi2/fmi2Functions.c, fmi3/fmi3Functions.c) share: one
 * instance of a model (model.h) with the behaviour of the pythonfmu FMUs' base class
 * (fmus/base.py), written once here:
 * - the state machine (instantiated, initialization mode, step mode, terminated) and its
 *   refusals, naming the variable and the phase, in the standard's terms (sr_api);
 * - the messages: "<instance>: <text>" to the host's logger (the wrapper's `emit`);
 * - the parameter checks (Real parameters finite, then the model's setup) when initialization
 *   ends and on a state's parameters, the input checks, the direct-feedthrough outputs;
 * - the FMU state and its serialization: one fixed little-endian layout (core.c), the
 *   in-memory state is the serialized bytes; every field is checked before anything changes.
 * A wrapper translates its standard's types into these calls (value references are unsigned
 * int, values doubles) and returns their status, whose codes are both standards' (OK 0 ..
 * Fatal 4). Plain C99; no global state.
 */
#ifndef SR_CORE_H
#define SR_CORE_H

#include <stddef.h>

#include "model.h"

enum { SR_OK, SR_WARNING, SR_DISCARD, SR_ERROR, SR_FATAL };    /* fmi2Status, fmi3Status */
enum { SR_INSTANTIATED, SR_INITIALIZATION_MODE, SR_STEP_MODE, SR_TERMINATED, SR_N_PHASES };

#define SR_MSG_SIZE 2048

typedef struct sr_instance sr_instance;

/* The names of the standard, for the messages. */
typedef struct {
    const char *prefix;         /* "fmi2": the calls are <prefix>DoStep, <prefix>Terminate, ... */
    const char *standard;       /* "FMI 2.0" */
    const char *state_word;     /* "FMUstate" (FMI 2.0), "FMUState" (FMI 3.0) */
    const char *types[3];       /* the names of SR_REAL, SR_INTEGER, SR_BOOLEAN */
} sr_api;

/* The wrapper's: one message to the host (text "<instance>: <message>"). */
typedef void (*sr_emit)(const sr_instance *c, int status, const char *category, const char *text);

struct sr_instance {
    const sr_model *m;
    const sr_api *api;
    void *(*alloc)(size_t nobj, size_t size);  /* zeroed */
    void (*release)(void *obj);
    sr_emit emit;
    void *host;                 /* the wrapper's (its callbacks, the host's environment) */
    char *name;
    int phase, initialized, failed;
    int dirty, preview_valid, preview_broken, nonfinite;
    int lazy_stale;             /* the model's lazy outputs not computed since its last `outputs` */
    double time;
    double *v, *good, *state;
    size_t n_state;             /* doubles in state */
    void *work;
    char failure[SR_MSG_SIZE];
};

extern const char *const SR_PHASE[SR_N_PHASES];

/* life cycle: NULL when out of memory (nothing allocated then) */
sr_instance *sr_instantiate(const sr_model *m, const sr_api *api, const char *name, void *(*alloc)(size_t, size_t),
                            void (*release)(void *), sr_emit emit, void *host);
void sr_free_instance(sr_instance *c);
void sr_reset(sr_instance *c);

/* messages: status Warning, Discard, Error or Fatal, "<instance>: " prefixed */
void sr_send(const sr_instance *c, int status, const char *text);
void sr_logf(const sr_instance *c, int status, const char *format, ...);
int sr_refuse(const sr_instance *c, const char *format, ...);    /* logged as an error: SR_ERROR */

/* phases: SR_OK, or refused ("<call> refused in <phase>: allowed only <after> (FMI x.0)") */
int sr_require(const sr_instance *c, const char *call, int phase, const char *after);
int sr_start_time(sr_instance *c, const char *call, double start);
int sr_exit_initialization(sr_instance *c);
int sr_do_step(sr_instance *c, double t, double h);

/* get and set: vr checked (in range, of the type: SR_REAL, SR_INTEGER, SR_BOOLEAN), every value
 * checked before any is set; `value(values, i)` the i-th value as a double, `store(values, i, x)` */
int sr_set(sr_instance *c, const char *call, const unsigned int vr[], size_t nvr, int type, const void *values,
           double (*value)(const void *values, size_t i));
int sr_get(sr_instance *c, const char *call, const unsigned int vr[], size_t nvr, int type, void *values,
           void (*store)(void *values, size_t i, double x));
int sr_not_typed(const sr_instance *c, const unsigned int vr[], size_t nvr, const char *type);

/* the FMU state (an opaque pointer of the wrapper's standard) */
int sr_get_state(sr_instance *c, const char *call, void **state);
int sr_set_state(sr_instance *c, const char *call, const void *state);
int sr_free_state(sr_instance *c, const char *call, void **state);
int sr_serialized_size(const sr_instance *c, const char *call, const void *state, size_t *size);
int sr_serialize(const sr_instance *c, const char *call, const void *state, unsigned char *out, size_t size);
int sr_deserialize(sr_instance *c, const char *call, const unsigned char *bytes, size_t size, void **state);

#endif
