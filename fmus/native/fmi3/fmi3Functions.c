/* The generic FMI 3.0 co-simulation wrapper of the native FMUs (one per model, linked with one
 * model file, fmus/native/models/<model>.c, through the hooks of common/model.h): the same
 * model files and the same shared instance (common/core.c: state machine, messages, parameter
 * checks, FMU state in the FMI 2.0 FMUs' layout) as the FMI 2.0 wrapper.
 *
 * Here: the FMI 3.0 types (Float64, Int32, Boolean variables, scalars only: nValues must equal
 * nValueReferences), fmi3InstantiateCoSimulation's checks, memory by calloc/free (FMI 3.0 has
 * no memory callbacks), the logger (instanceEnvironment, status, category, message: not a
 * format), fmi3DoStep's out arguments (no events, no early return), and the calls FMI 3.0 has
 * that these FMUs do not support (Model Exchange, Scheduled Execution, event mode, clocks,
 * configuration mode, derivatives, other types): refused by an error log. No global state.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "../common/core.h"

static const sr_api API = {"fmi3", "FMI 3.0", "FMUState", {"Float64", "Int32", "Boolean"}};

typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
} Host;

static void emit(const sr_instance *c, int status, const char *category, const char *text)
{
    const Host *host = (const Host *)c->host;
    if (host->log) host->log(host->environment, (fmi3Status)status, category, text);
}

static void *zeroed(size_t nobj, size_t size) { return calloc(nobj, size); }

#define INSTANCE(instance)                                \
    sr_instance *c = (sr_instance *)(instance);           \
    if (!c) return fmi3Error

#define UNSUPPORTED(instance, ...)                        \
    do {                                                  \
        INSTANCE(instance);                               \
        return (fmi3Status)sr_refuse(c, __VA_ARGS__);     \
    } while (0)

/* ------------------------------------------------------------------ life cycle */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    (void)loggingOn;
    (void)nCategories;
    (void)categories;   /* warnings and errors are always sent; there are no other messages */
    return instance ? fmi3OK : fmi3Error;
}

static void instantiate_error(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log, const char *name,
                              const char *call, const char *text)
{
    char message[2 * SR_MSG_SIZE + 256];
    if (!log) return;
    snprintf(message, sizeof message, "%s: %s: %s", name, call, text);
    log(environment, fmi3Error, "logStatusError", message);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    static const char call[] = "fmi3InstantiateCoSimulation";
    const sr_model *m = &SR_MODEL;
    char text[SR_MSG_SIZE];
    Host *host;
    sr_instance *c;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)earlyReturnAllowed;     /* (never returns early) */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!instanceName) instanceName = "?";
    if (!instantiationToken || strcmp(instantiationToken, m->guid) != 0) {
        snprintf(text, sizeof text, "instantiationToken %s does not match this FMU's %s",
                 instantiationToken ? instantiationToken : "(null)", m->guid);
        instantiate_error(instanceEnvironment, logMessage, instanceName, call, text);
        return NULL;
    }
    if (eventModeUsed) {
        instantiate_error(instanceEnvironment, logMessage, instanceName, call,
                          "eventModeUsed=true, but this FMU has no event mode (hasEventMode is false)");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        instantiate_error(instanceEnvironment, logMessage, instanceName, call,
                          "intermediate variables requested, but providesIntermediateUpdate is false");
        return NULL;
    }
    host = (Host *)calloc(1, sizeof(Host));
    if (!host) {
        instantiate_error(instanceEnvironment, logMessage, instanceName, call, "out of memory");
        return NULL;
    }
    host->environment = instanceEnvironment;
    host->log = logMessage;
    c = sr_instantiate(m, &API, instanceName, zeroed, free, emit, host);
    if (!c) {
        free(host);
        instantiate_error(instanceEnvironment, logMessage, instanceName, call, "out of memory");
    }
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    instantiate_error(instanceEnvironment, logMessage, instanceName ? instanceName : "?",
                      "fmi3InstantiateModelExchange", "only co-simulation is supported");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    instantiate_error(instanceEnvironment, logMessage, instanceName ? instanceName : "?",
                      "fmi3InstantiateScheduledExecution", "only co-simulation is supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    sr_instance *c = (sr_instance *)instance;
    void *host;
    if (!c) return;
    host = c->host;
    sr_free_instance(c);
    free(host);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    INSTANCE(instance);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (sr_require(c, "fmi3EnterInitializationMode", SR_INSTANTIATED, "after fmi3InstantiateCoSimulation"))
        return fmi3Error;
    if (sr_start_time(c, "fmi3EnterInitializationMode", startTime)) return fmi3Error;
    c->phase = SR_INITIALIZATION_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    INSTANCE(instance);
    if (sr_require(c, "fmi3ExitInitializationMode", SR_INITIALIZATION_MODE, "after fmi3EnterInitializationMode"))
        return fmi3Error;
    return (fmi3Status)sr_exit_initialization(c);      /* to step mode: eventModeUsed is false */
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    UNSUPPORTED(instance, "fmi3EnterEventMode: hasEventMode is false");
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    INSTANCE(instance);
    c->phase = SR_TERMINATED;   /* lenient, as fmus/base.py: hosts terminate every instance */
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    INSTANCE(instance);
    sr_reset(c);
    return fmi3OK;
}

/* ------------------------------------------------------------------ get and set */
static double float64_at(const void *values, size_t i) { return ((const fmi3Float64 *)values)[i]; }
static double int32_at(const void *values, size_t i) { return (double)((const fmi3Int32 *)values)[i]; }
static double boolean_at(const void *values, size_t i) { return ((const fmi3Boolean *)values)[i] ? 1.0 : 0.0; }
static void store_float64(void *values, size_t i, double x) { ((fmi3Float64 *)values)[i] = x; }
static void store_int32(void *values, size_t i, double x) { ((fmi3Int32 *)values)[i] = (fmi3Int32)x; }
static void store_boolean(void *values, size_t i, double x) { ((fmi3Boolean *)values)[i] = x != 0.0; }

/* every variable is a scalar: one value per value reference */
static int bad_count(const sr_instance *c, const char *call, size_t nvr, size_t nValues)
{
    if (nValues == nvr) return 0;
    sr_refuse(c, "%s: nValues=%lu for %lu value references (every variable is a scalar)", call,
              (unsigned long)nValues, (unsigned long)nvr);
    return 1;
}

#define SETTER(NAME, CTYPE, TYPE, AT)                                                                  \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             const CTYPE values[], size_t nValues)                                      \
    {                                                                                                   \
        INSTANCE(instance);                                                                             \
        if (bad_count(c, "fmi3Set" #NAME, nvr, nValues)) return fmi3Error;                              \
        return (fmi3Status)sr_set(c, "fmi3Set" #NAME, (const unsigned int *)vr, nvr, TYPE, values, AT); \
    }

#define GETTER(NAME, CTYPE, TYPE, STORE)                                                               \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             CTYPE values[], size_t nValues)                                            \
    {                                                                                                   \
        INSTANCE(instance);                                                                             \
        if (bad_count(c, "fmi3Get" #NAME, nvr, nValues)) return fmi3Error;                              \
        return (fmi3Status)sr_get(c, "fmi3Get" #NAME, (const unsigned int *)vr, nvr, TYPE, values, STORE); \
    }

/* the types these FMUs have no variables of */
#define NOT_TYPED(NAME, VALUES)                                                                        \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             VALUES values[], size_t nValues)                                           \
    {                                                                                                   \
        INSTANCE(instance);                                                                             \
        (void)values;                                                                                   \
        (void)nValues;                                                                                  \
        return (fmi3Status)sr_not_typed(c, (const unsigned int *)vr, nvr, #NAME);                       \
    }                                                                                                   \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             const VALUES values[], size_t nValues)                                     \
    {                                                                                                   \
        INSTANCE(instance);                                                                             \
        (void)values;                                                                                   \
        (void)nValues;                                                                                  \
        return (fmi3Status)sr_not_typed(c, (const unsigned int *)vr, nvr, #NAME);                       \
    }

SETTER(Int32, fmi3Int32, SR_INTEGER, int32_at)
SETTER(Boolean, fmi3Boolean, SR_BOOLEAN, boolean_at)
GETTER(Int32, fmi3Int32, SR_INTEGER, store_int32)
GETTER(Boolean, fmi3Boolean, SR_BOOLEAN, store_boolean)

/* Float64: the model's Real variables, and FMI 3.0's independent variable `time` at the value
 * reference after them (TIME_VR; fmus/native_build.py fmi3_model_description): read only */
#define TIME_VR ((fmi3ValueReference)SR_MODEL.n_vars)

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    size_t i;
    INSTANCE(instance);
    if (bad_count(c, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    for (i = 0; vr && i < nvr; i++)
        if (vr[i] == TIME_VR)
            return (fmi3Status)sr_refuse(c, "time not set: it is the independent variable (only parameters and "
                                            "inputs can be set)");
    return (fmi3Status)sr_set(c, "fmi3SetFloat64", (const unsigned int *)vr, nvr, SR_REAL, values, float64_at);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues)
{
    size_t i;
    int status = SR_OK;
    INSTANCE(instance);
    if (bad_count(c, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    for (i = 0; vr && i < nvr && vr[i] != TIME_VR; i++) {}
    if (!vr || i == nvr)            /* (the hot path: no time) */
        return (fmi3Status)sr_get(c, "fmi3GetFloat64", (const unsigned int *)vr, nvr, SR_REAL, values, store_float64);
    if (!values) return (fmi3Status)sr_refuse(c, "fmi3GetFloat64: the value array is NULL with nvr=%lu", (unsigned long)nvr);
    for (i = 0; i < nvr && status == SR_OK; i++) {
        if (vr[i] == TIME_VR)
            values[i] = c->time;
        else
            status = sr_get(c, "fmi3GetFloat64", (const unsigned int *)vr + i, 1, SR_REAL, values + i, store_float64);
    }
    return (fmi3Status)status;
}

NOT_TYPED(Float32, fmi3Float32)
NOT_TYPED(Int8, fmi3Int8)
NOT_TYPED(UInt8, fmi3UInt8)
NOT_TYPED(Int16, fmi3Int16)
NOT_TYPED(UInt16, fmi3UInt16)
NOT_TYPED(UInt32, fmi3UInt32)
NOT_TYPED(Int64, fmi3Int64)
NOT_TYPED(UInt64, fmi3UInt64)
NOT_TYPED(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues)
{
    INSTANCE(instance);
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return (fmi3Status)sr_not_typed(c, (const unsigned int *)vr, nvr, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    INSTANCE(instance);
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return (fmi3Status)sr_not_typed(c, (const unsigned int *)vr, nvr, "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{
    INSTANCE(instance);
    (void)values;
    return (fmi3Status)sr_not_typed(c, (const unsigned int *)vr, nvr, "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{
    INSTANCE(instance);
    (void)values;
    return (fmi3Status)sr_not_typed(c, (const unsigned int *)vr, nvr, "Clock");
}

/* ------------------------------------------------------------------ doStep */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    int status;
    INSTANCE(instance);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return (fmi3Status)sr_refuse(c, "fmi3DoStep: an out argument (eventHandlingNeeded, terminateSimulation, "
                                        "earlyReturn, lastSuccessfulTime) is NULL");
    status = sr_do_step(c, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = status == SR_OK ? c->time : currentCommunicationPoint;
    return (fmi3Status)status;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    UNSUPPORTED(instance, "fmi3EnterStepMode: hasEventMode is false (the FMU is in step mode after "
                          "fmi3ExitInitializationMode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    UNSUPPORTED(instance, "fmi3GetOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    UNSUPPORTED(instance, "fmi3ActivateModelPartition: only co-simulation is supported");
}

/* ------------------------------------------------------------------ not supported */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    UNSUPPORTED(instance, "fmi3GetNumberOfVariableDependencies: providesPerElementDependencies is false "
                          "(the model description's ModelStructure has the dependencies)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    UNSUPPORTED(instance, "fmi3GetVariableDependencies: providesPerElementDependencies is false "
                          "(the model description's ModelStructure has the dependencies)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED(instance, "fmi3GetDirectionalDerivative: providesDirectionalDerivatives is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED(instance, "fmi3GetAdjointDerivative: providesAdjointDerivatives is false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    UNSUPPORTED(instance, "fmi3EnterConfigurationMode: no structural parameters in the FMI 3.0 sense");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    UNSUPPORTED(instance, "fmi3ExitConfigurationMode: no structural parameters in the FMI 3.0 sense");
}

#define NO_CLOCKS(instance, call) UNSUPPORTED(instance, call ": this FMU has no clocks")

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    NO_CLOCKS(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    NO_CLOCKS(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    NO_CLOCKS(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    NO_CLOCKS(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{
    (void)vr; (void)nvr; (void)intervals;
    NO_CLOCKS(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    NO_CLOCKS(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    NO_CLOCKS(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    NO_CLOCKS(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    UNSUPPORTED(instance, "fmi3EvaluateDiscreteStates: hasEventMode is false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    UNSUPPORTED(instance, "fmi3UpdateDiscreteStates: hasEventMode is false");
}

#define ME_ONLY(instance, call) UNSUPPORTED(instance, call ": Model Exchange only (this FMU is co-simulation)")

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { ME_ONLY(instance, "fmi3EnterContinuousTimeMode"); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    ME_ONLY(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    ME_ONLY(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t n)
{
    (void)continuousStates; (void)n;
    ME_ONLY(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t n)
{
    (void)derivatives; (void)n;
    ME_ONLY(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t n)
{
    (void)eventIndicators; (void)n;
    ME_ONLY(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t n)
{
    (void)continuousStates; (void)n;
    ME_ONLY(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t n)
{
    (void)nominals; (void)n;
    ME_ONLY(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    ME_ONLY(instance, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    ME_ONLY(instance, "fmi3GetNumberOfContinuousStates");
}

/* ------------------------------------------------------------------ FMU state (common/core.c) */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    INSTANCE(instance);
    return (fmi3Status)sr_get_state(c, "fmi3GetFMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    INSTANCE(instance);
    return (fmi3Status)sr_set_state(c, "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    INSTANCE(instance);
    return (fmi3Status)sr_free_state(c, "fmi3FreeFMUState", FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    INSTANCE(instance);
    return (fmi3Status)sr_serialized_size(c, "fmi3SerializedFMUStateSize", FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{
    INSTANCE(instance);
    return (fmi3Status)sr_serialize(c, "fmi3SerializeFMUState", FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    INSTANCE(instance);
    return (fmi3Status)sr_deserialize(c, "fmi3DeserializeFMUState", serializedState, size, FMUState);
}
