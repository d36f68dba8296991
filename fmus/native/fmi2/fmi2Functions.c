/* The generic FMI 2.0 co-simulation wrapper of the native FMUs (one per model, linked with one
 * model file, fmus/native/models/<model>.c, through the hooks of common/model.h).
 *
 * The FMI 2.0 types and calls on the shared instance of common/core.c, which holds the
 * behaviour (the state machine, the messages, the parameter checks, the FMU state; the same as
 * the FMI 3.0 wrapper's). Here: the host's callbacks (its memory functions and logger, whose
 * message is a printf format: % escaped), fmi2Instantiate's checks, and the calls FMI 2.0 has
 * that the FMU does not support (refused by an error log). No global state.
 */
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "../common/core.h"

static const sr_api API = {"fmi2", "FMI 2.0", "FMUstate", {"Real", "Integer", "Boolean"}};

static void emit(const sr_instance *c, int status, const char *category, const char *text)
{
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)c->host;
    char escaped[2 * SR_MSG_SIZE + 512];
    size_t k = 0;
    const char *s;
    if (!cb->logger) return;
    for (s = text; *s && k < sizeof escaped - 2; s++) {   /* the message is a format: % escaped */
        if (*s == '%') escaped[k++] = '%';
        escaped[k++] = *s;
    }
    escaped[k] = 0;
    cb->logger(cb->componentEnvironment, c->name, (fmi2Status)status, category, escaped);
}

#define INSTANCE(comp)                                    \
    sr_instance *c = (sr_instance *)(comp);               \
    if (!c) return fmi2Error

/* ------------------------------------------------------------------ life cycle */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    const sr_model *m = &SR_MODEL;
    fmi2CallbackFunctions *cb;
    sr_instance *c;
    (void)fmuResourceLocation;
    (void)visible;
    (void)loggingOn;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName) instanceName = "?";
#define INSTANTIATE_FAIL(...)                                                                         \
    do {                                                                                              \
        if (functions->logger) functions->logger(functions->componentEnvironment, instanceName, fmi2Error, \
                                                 "logStatusError", __VA_ARGS__);                      \
        return NULL;                                                                                  \
    } while (0)
    if (fmuType != fmi2CoSimulation) INSTANTIATE_FAIL("%s: fmi2Instantiate: only co-simulation (fmi2CoSimulation) is supported", instanceName);
    if (!fmuGUID || strcmp(fmuGUID, m->guid) != 0)
        INSTANTIATE_FAIL("%s: fmi2Instantiate: GUID %s does not match this FMU's %s", instanceName,
                         fmuGUID ? fmuGUID : "(null)", m->guid);
    cb = (fmi2CallbackFunctions *)functions->allocateMemory(1, sizeof(fmi2CallbackFunctions));
    if (!cb) INSTANTIATE_FAIL("%s: fmi2Instantiate: out of memory", instanceName);
    *cb = *functions;
    c = sr_instantiate(m, &API, instanceName, functions->allocateMemory, functions->freeMemory, emit, cb);
    if (!c) {
        functions->freeMemory(cb);
        INSTANTIATE_FAIL("%s: fmi2Instantiate: out of memory", instanceName);
    }
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    sr_instance *c = (sr_instance *)comp;
    fmi2CallbackFunctions *cb;
    fmi2CallbackFreeMemory release;
    if (!c) return;
    cb = (fmi2CallbackFunctions *)c->host;
    release = cb->freeMemory;
    sr_free_instance(c);
    release(cb);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)loggingOn;
    (void)nCategories;
    (void)categories;   /* warnings and errors are always sent; there are no other messages */
    return comp ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INSTANCE(comp);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (sr_require(c, "fmi2SetupExperiment", SR_INSTANTIATED, "after fmi2Instantiate")) return fmi2Error;
    return (fmi2Status)sr_start_time(c, "fmi2SetupExperiment", startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    INSTANCE(comp);
    if (sr_require(c, "fmi2EnterInitializationMode", SR_INSTANTIATED, "after fmi2Instantiate")) return fmi2Error;
    c->phase = SR_INITIALIZATION_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    INSTANCE(comp);
    if (sr_require(c, "fmi2ExitInitializationMode", SR_INITIALIZATION_MODE, "after fmi2EnterInitializationMode"))
        return fmi2Error;
    return (fmi2Status)sr_exit_initialization(c);
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    INSTANCE(comp);
    c->phase = SR_TERMINATED;   /* lenient, as fmus/base.py: hosts terminate every instance */
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    INSTANCE(comp);
    sr_reset(c);
    return fmi2OK;
}

/* ------------------------------------------------------------------ get and set */
static double real_at(const void *values, size_t i) { return ((const fmi2Real *)values)[i]; }
static double integer_at(const void *values, size_t i) { return (double)((const fmi2Integer *)values)[i]; }
static double boolean_at(const void *values, size_t i) { return ((const fmi2Boolean *)values)[i] ? 1.0 : 0.0; }
static void store_real(void *values, size_t i, double x) { ((fmi2Real *)values)[i] = x; }
static void store_integer(void *values, size_t i, double x) { ((fmi2Integer *)values)[i] = (fmi2Integer)x; }
static void store_boolean(void *values, size_t i, double x) { ((fmi2Boolean *)values)[i] = x != 0.0 ? fmi2True : fmi2False; }

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    INSTANCE(comp);
    return (fmi2Status)sr_set(c, "fmi2SetReal", vr, nvr, SR_REAL, value, real_at);
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    INSTANCE(comp);
    return (fmi2Status)sr_set(c, "fmi2SetInteger", vr, nvr, SR_INTEGER, value, integer_at);
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    INSTANCE(comp);
    return (fmi2Status)sr_set(c, "fmi2SetBoolean", vr, nvr, SR_BOOLEAN, value, boolean_at);
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    INSTANCE(comp);
    (void)value;
    return (fmi2Status)sr_not_typed(c, vr, nvr, "String");
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    INSTANCE(comp);
    return (fmi2Status)sr_get(c, "fmi2GetReal", vr, nvr, SR_REAL, value, store_real);
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    INSTANCE(comp);
    return (fmi2Status)sr_get(c, "fmi2GetInteger", vr, nvr, SR_INTEGER, value, store_integer);
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    INSTANCE(comp);
    return (fmi2Status)sr_get(c, "fmi2GetBoolean", vr, nvr, SR_BOOLEAN, value, store_boolean);
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    INSTANCE(comp);
    (void)value;
    return (fmi2Status)sr_not_typed(c, vr, nvr, "String");
}

/* ------------------------------------------------------------------ doStep */
fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    INSTANCE(comp);
    (void)noSetFMUStatePriorToCurrentPoint;
    return (fmi2Status)sr_do_step(c, t, h);
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    INSTANCE(comp);
    return (fmi2Status)sr_refuse(c, "fmi2CancelStep: doStep never returns fmi2Pending here");
}

static fmi2Status no_status(fmi2Component comp, const char *call)
{
    INSTANCE(comp);
    return (fmi2Status)sr_refuse(c, "%s: no asynchronous step (doStep never returns fmi2Pending)", call);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return no_status(c, "fmi2GetStringStatus");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    INSTANCE(comp);
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)sr_refuse(c, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    INSTANCE(comp);
    (void)vr; (void)nvr; (void)order; (void)value;
    return (fmi2Status)sr_refuse(c, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    INSTANCE(comp);
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return (fmi2Status)sr_refuse(c, "fmi2GetDirectionalDerivative: providesDirectionalDerivative is false");
}

/* ------------------------------------------------------------------ FMU state (common/core.c) */
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    INSTANCE(comp);
    return (fmi2Status)sr_get_state(c, "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    INSTANCE(comp);
    return (fmi2Status)sr_set_state(c, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    INSTANCE(comp);
    return (fmi2Status)sr_free_state(c, "fmi2FreeFMUstate", FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    INSTANCE(comp);
    return (fmi2Status)sr_serialized_size(c, "fmi2SerializedFMUstateSize", FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    INSTANCE(comp);
    return (fmi2Status)sr_serialize(c, "fmi2SerializeFMUstate", FMUstate, (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    INSTANCE(comp);
    return (fmi2Status)sr_deserialize(c, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState, size,
                                      FMUstate);
}
