/* The contract between the generic FMI wrappers (fmi2/fmi2Functions.c, fmi3/fmi3Functions.c, both
 * on common/core.c) and one model file (fmus/native/models/<model>.c), in the manner of the
 * Modelica Reference-FMUs.
 *
 * The wrapper owns every variable's value: `v`, one double per value reference (the value
 * references are 0..n_vars-1; Integer and Boolean values are held exactly as doubles), plus
 * the model's state (`state`, n_state doubles or state_size(v), saved in an FMU state) and its derived data
 * (`work`, work_size bytes, rebuilt by `setup` from the parameters, never saved). A model file
 * defines one `const sr_model SR_MODEL` from its generated configuration header
 * (<model>_config.h, made by fmus/native_build.py from the pythonfmu FMU's model description:
 * the variable table and the value-reference names). Plain C99; no global state.
 */
#ifndef SR_MODEL_H
#define SR_MODEL_H

#include <stddef.h>

#if defined(__GNUC__)
#define SR_UNUSED __attribute__((unused))   /* generated tables a model may not read */
#else
#define SR_UNUSED
#endif

enum { SR_REAL, SR_INTEGER, SR_BOOLEAN };
enum { SR_PARAMETER, SR_INPUT, SR_OUTPUT };

typedef struct {
    const char *name;
    int type;           /* SR_REAL, SR_INTEGER, SR_BOOLEAN */
    int causality;      /* SR_PARAMETER (fixed), SR_INPUT (continuous), SR_OUTPUT (continuous) */
    double start;       /* parameters and inputs; 0 for outputs */
} sr_var;

/* Messages: a hook writes the reason of a refusal into an sr_msg (`sr_fail`: what the Python
 * model raises, without the instance name); `sr_log.warn` sends a warning through the host's
 * logger (the wrapper prefixes the instance name). */
typedef struct {
    char *text;
    size_t size;
} sr_msg;

typedef struct {
    void *instance;
    void (*warn)(void *instance, const char *text);
} sr_log;

/* Memory for a model's derived data beyond `work` (sizes known only from the parameters): the
 * host's callbacks in FMI 2.0 (fmi2CallbackFunctions allocateMemory, zeroed, and freeMemory), calloc
 * and free in FMI 3.0. */
typedef struct {
    void *(*alloc)(size_t nobj, size_t size);
    void (*free)(void *obj);
} sr_memory;

typedef struct {
    const char *identifier;     /* modelIdentifier */
    const char *guid;
    size_t n_vars;
    const sr_var *vars;         /* by value reference */
    int feedthrough;            /* outputs depend directly on inputs (computed on read) */
    size_t n_state;             /* doubles of state saved in an FMU state */
    size_t work_size;           /* bytes of derived data */
    /* Validate the parameters in v and build `work`; 0, or nonzero with the reason in msg
     * ("b_l1=1.0: must be < 0 (...)"). Called when initialization ends (after the wrapper found
     * every Real parameter finite), for outputs read before (any values), and on a state's
     * parameters before it is restored (not when they are the initialized instance's own,
     * bitwise: its work is theirs already). `work` starts zeroed and may hold what an earlier call
     * allocated through `mem` (reuse or free it); the wrapper calls `release` (if not NULL) before
     * it frees a `work`. */
    int (*setup)(const double *v, void *work, const sr_memory *mem, sr_msg *msg);
    /* The state at its initial value. */
    void (*reset)(const double *v, const void *work, double *state);
    /* Outputs into v from the inputs (and t, the current communication point). */
    void (*outputs)(double *v, const void *work, const double *state, double t);
    /* One communication step from t over h (inputs finite, h > 0 finite); 0, or nonzero with
     * the reason in msg. Outputs are recomputed by the wrapper afterwards. */
    int (*step)(const double *v, const void *work, double *state, double t, double h, const sr_log *log,
                sr_msg *msg);
    /* Free what setup allocated in `work` through `mem` (NULL: nothing is allocated). */
    void (*release)(void *work, const sr_memory *mem);
    /* Doubles of state for the parameters in v, when that depends on them (NULL: n_state, fixed):
     * any parameter values, valid or not; the wrapper sizes the state before `reset` and saves it
     * with its size, checked against this function of the saved parameters on restore. */
    size_t (*state_size)(const double *v);
    /* Outputs computed only when read (NULL: none; models without direct feedthrough): `lazy(vr)`
     * is nonzero for the outputs that `lazy_outputs` computes into v from the state (the plant's
     * energy and angular momentum). After each `outputs` the wrapper calls `lazy_outputs` once,
     * at the first get that reads one of them or before an FMU state is saved; never otherwise. */
    int (*lazy)(unsigned int vr);
    void (*lazy_outputs)(double *v, const void *work, const double *state);
} sr_model;

extern const sr_model SR_MODEL;

/* Shared by the models: the message formatting of the Python models. */
int sr_fail(sr_msg *msg, const char *format, ...);
/* repr(float) of Python: the shortest text that reads back as the same double ("1.0", "1e-05",
 * "nan", "inf"); buf of at least 32 chars. */
const char *sr_repr(double x, char *buf);

#endif
