/* A minimal FMI 2.0 co-simulation host in C (no Python in it): proves that our pythonfmu
 * FMUs run in a host process that is not Python (docs/hosts.md).
 *
 *   host FMU_DIR MODEL_ID GUID N_STEPS STEP PARAMS INPUTS OUTPUTS [state]
 *
 * With "state" (the native FMUs, fmus/native/): fmi2GetFMUstate at step N_STEPS/2, then after
 * the run fmi2SetFMUstate back to it and the second half replayed, then the state serialized,
 * deserialized into a new one, set and replayed again; both replays must equal the first run
 * bitwise (exit 1 naming the step otherwise); the states freed with fmi2FreeFMUstate.
 *
 * FMU_DIR   the extracted FMU (binaries/linux64/MODEL_ID.so, resources/; cross-compiled for
 *           Windows, tests/c_host_win/: binaries/win64/MODEL_ID.dll)
 * PARAMS    "vr=value,vr=value" Real parameters set in initialization mode ("" for none); an
 *           item "ivr=value" is an Integer parameter (fmi2SetInteger)
 * INPUTS    "vr=value,..." Real inputs set before every doStep (held)
 * OUTPUTS   "vr,vr,..." Real outputs printed at every communication point
 *
 * Prints one line per communication point: "t v1 v2 ..." (%.17g, so the doubles round-trip),
 * log messages to stderr. Exit status 0, or 1 naming the FMI function and status that failed
 * (after which it frees the instance: for fmi2Error/fmi2Fatal only fmi2FreeInstance is called).
 *
 * The FMU library leaves the Python C API undefined: it must already be in the global symbol
 * scope. Either run with LD_PRELOAD=libpython3.X.so, or set FMI_HOST_LIBPYTHON to its path and
 * this host dlopens it with RTLD_GLOBAL first. PYTHONHOME and PYTHONPATH tell the embedded
 * interpreter where the standard library and numpy/scipy are.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define MAX_VARS 64

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    return (s >= 0 && s <= 5) ? names[s] : "?";
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char text[4096];
    va_list args;
    (void)env;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);   /* FMI: message is a format */
    va_end(args);
    fprintf(stderr, "[%s] %s (%s): %s\n", status_name(status), instance ? instance : "?",
            category ? category : "", text);
}

/* "vr=value,vr=value" or "vr,vr" into arrays; returns the count */
static size_t parse_list(const char *spec, fmi2ValueReference *vr, fmi2Real *val)
{
    size_t n = 0;
    const char *p = spec;
    while (p && *p && n < MAX_VARS) {
        char *end;
        vr[n] = (fmi2ValueReference)strtoul(p, &end, 10);
        if (val) {
            if (*end != '=') {
                fprintf(stderr, "bad list item near '%s' (expected vr=value)\n", p);
                exit(2);
            }
            val[n] = strtod(end + 1, &end);
        }
        n++;
        p = (*end == ',') ? end + 1 : NULL;
    }
    return n;
}

#define LOAD(name)                                                                  \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                             \
    if (!name) {                                                                    \
        fprintf(stderr, "error: %s not found in %s: %s\n", #name, path, dlerror()); \
        return 1;                                                                   \
    }

#define LOAD_INTO(name)                                                             \
    name = (name##TYPE *)dlsym(lib, #name);                                         \
    if (!name) {                                                                    \
        fprintf(stderr, "error: %s not found in %s: %s\n", #name, path, dlerror()); \
        return 1;                                                                   \
    }

#define CHECK(call, what, t)                                                            \
    do {                                                                                \
        fmi2Status st_ = (call);                                                        \
        if (st_ > fmi2Warning) {                                                        \
            fprintf(stderr, "error: %s returned %s at t=%.9g\n", what, status_name(st_), \
                    (double)(t));                                                       \
            if (st_ == fmi2Discard) fmi2Terminate(c);                                   \
            fmi2FreeInstance(c);                                                        \
            free(rows);                                                                 \
            return 1;                                                                   \
        }                                                                               \
    } while (0)

int main(int argc, char **argv)
{
    if (argc != 9 && !(argc == 10 && strcmp(argv[9], "state") == 0)) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID GUID N_STEPS STEP PARAMS INPUTS OUTPUTS [state]\n", argv[0]);
        return 2;
    }
    int with_state = argc == 10;
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    long n_steps = strtol(argv[4], NULL, 10);
    double h = strtod(argv[5], NULL);
    fmi2ValueReference p_vr[MAX_VARS], in_vr[MAX_VARS], out_vr[MAX_VARS];
    fmi2Real p_val[MAX_VARS], in_val[MAX_VARS], out_val[MAX_VARS];
    /* the Integer items ("ivr=value") of PARAMS apart from the Real ones */
    char real_spec[4096] = "", int_spec[4096] = "";
    for (const char *p = argv[6]; p && *p;) {
        const char *end = strchr(p, ',');
        size_t len = end ? (size_t)(end - p) : strlen(p);
        char *dst = *p == 'i' ? int_spec : real_spec;
        const char *item = *p == 'i' ? p + 1 : p;
        size_t used = strlen(dst), n = len - (size_t)(item - p);
        if (used + n + 2 < sizeof real_spec) {
            if (used) strcat(dst, ",");
            strncat(dst, item, n);
        }
        p = end ? end + 1 : NULL;
    }
    size_t n_p = parse_list(real_spec, p_vr, p_val);
    fmi2ValueReference i_vr[MAX_VARS];
    fmi2Real i_real[MAX_VARS];
    fmi2Integer i_val[MAX_VARS];
    size_t n_i = parse_list(int_spec, i_vr, i_real);
    for (size_t i = 0; i < n_i; i++) i_val[i] = (fmi2Integer)i_real[i];
    size_t n_in = parse_list(argv[7], in_vr, in_val);
    size_t n_out = parse_list(argv[8], out_vr, NULL);

    const char *libpython = getenv("FMI_HOST_LIBPYTHON");
    if (libpython && *libpython && !dlopen(libpython, RTLD_NOW | RTLD_GLOBAL)) {
        fprintf(stderr, "error: cannot load %s: %s\n", libpython, dlerror());
        return 1;
    }
    char path[4096], resources[4096];
#ifdef _WIN32     /* cross-compiled, run under Wine: tests/c_host_win/ */
    snprintf(path, sizeof path, "%s/binaries/win64/%s.dll", dir, model);
#else
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
#endif
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "error: cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    LOAD(fmi2Instantiate)
    LOAD(fmi2SetDebugLogging)
    LOAD(fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode)
    LOAD(fmi2SetReal)
    LOAD(fmi2SetInteger)
    LOAD(fmi2GetReal)
    LOAD(fmi2DoStep)
    LOAD(fmi2Terminate)
    LOAD(fmi2FreeInstance)
    fmi2GetFMUstateTYPE *fmi2GetFMUstate = NULL;
    fmi2SetFMUstateTYPE *fmi2SetFMUstate = NULL;
    fmi2FreeFMUstateTYPE *fmi2FreeFMUstate = NULL;
    fmi2SerializedFMUstateSizeTYPE *fmi2SerializedFMUstateSize = NULL;
    fmi2SerializeFMUstateTYPE *fmi2SerializeFMUstate = NULL;
    fmi2DeSerializeFMUstateTYPE *fmi2DeSerializeFMUstate = NULL;
    if (with_state) {
        LOAD_INTO(fmi2GetFMUstate)
        LOAD_INTO(fmi2SetFMUstate)
        LOAD_INTO(fmi2FreeFMUstate)
        LOAD_INTO(fmi2SerializedFMUstateSize)
        LOAD_INTO(fmi2SerializeFMUstate)
        LOAD_INTO(fmi2DeSerializeFMUstate)
    }

    double *rows = NULL;                        /* the run's outputs, for the replays ("state") */
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks,
                                      fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "error: fmi2Instantiate failed\n");
        return 1;
    }
    /* pythonfmu forwards log messages only with debug logging on, for these categories */
    const fmi2String categories[] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                     "logStatusFatal"};
    CHECK(fmi2SetDebugLogging(c, fmi2True, 4, categories), "fmi2SetDebugLogging", 0.0);
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment", 0.0);
    CHECK(fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode", 0.0);
    if (n_p) CHECK(fmi2SetReal(c, p_vr, n_p, p_val), "fmi2SetReal (parameters)", 0.0);
    if (n_i) CHECK(fmi2SetInteger(c, i_vr, n_i, i_val), "fmi2SetInteger (parameters)", 0.0);
    CHECK(fmi2ExitInitializationMode(c), "fmi2ExitInitializationMode", 0.0);

    long half = n_steps / 2;
    fmi2FMUstate saved = NULL;
    rows = with_state ? (double *)calloc((size_t)(n_steps + 1) * (n_out ? n_out : 1), sizeof(double)) : NULL;
    if (with_state && !rows) {
        fprintf(stderr, "error: out of memory\n");
        fmi2FreeInstance(c);
        return 1;
    }
    /* pass 0: the run (printed); passes 1 and 2: the second half replayed from the saved state,
     * then from its serialized copy */
    for (int pass = 0; pass < (with_state ? 3 : 1); pass++) {
        if (pass > 0) {
            if (pass == 2) {
                size_t size = 0;
                CHECK(fmi2SerializedFMUstateSize(c, saved, &size), "fmi2SerializedFMUstateSize", half * h);
                fmi2Byte *bytes = (fmi2Byte *)malloc(size ? size : 1);
                fmi2FMUstate copy = NULL;
                fmi2Status st = bytes ? fmi2SerializeFMUstate(c, saved, bytes, size) : fmi2Error;
                if (st == fmi2OK) st = fmi2DeSerializeFMUstate(c, bytes, size, &copy);
                free(bytes);
                CHECK(st, "fmi2SerializeFMUstate/fmi2DeSerializeFMUstate", half * h);
                CHECK(fmi2FreeFMUstate(c, &saved), "fmi2FreeFMUstate", half * h);
                saved = copy;
                fprintf(stderr, "state: %lu bytes serialized\n", (unsigned long)size);
            }
            CHECK(fmi2SetFMUstate(c, saved), "fmi2SetFMUstate", half * h);
        }
        for (long k = pass ? half : 0;; k++) {
            double t = k * h;                       /* from the step count, never accumulated */
            if (k < n_steps && n_in) CHECK(fmi2SetReal(c, in_vr, n_in, in_val), "fmi2SetReal", t);
            if (with_state && pass == 0 && k == half)
                CHECK(fmi2GetFMUstate(c, &saved), "fmi2GetFMUstate", t);
            CHECK(fmi2GetReal(c, out_vr, n_out, out_val), "fmi2GetReal", t);
            if (pass == 0) {
                printf("%.17g", t);
                for (size_t i = 0; i < n_out; i++) printf(" %.17g", out_val[i]);
                printf("\n");
                if (rows) memcpy(rows + k * n_out, out_val, n_out * sizeof(double));
            } else if (memcmp(rows + k * n_out, out_val, n_out * sizeof(double)) != 0) {
                fprintf(stderr, "error: replay %d from the saved state differs at t=%.17g\n", pass, t);
                fmi2FreeFMUstate(c, &saved);
                fmi2FreeInstance(c);
                free(rows);
                return 1;
            }
            if (k == n_steps) break;
            CHECK(fmi2DoStep(c, t, h, fmi2True), "fmi2DoStep", t);
        }
    }
    if (with_state) {
        fprintf(stderr, "state: both replays equal the run bitwise from t=%.17g\n", half * h);
        CHECK(fmi2FreeFMUstate(c, &saved), "fmi2FreeFMUstate", n_steps * h);
        free(rows);
    }
    fflush(stdout);
    CHECK(fmi2Terminate(c), "fmi2Terminate", n_steps * h);
    fmi2FreeInstance(c);
    return 0;
}
