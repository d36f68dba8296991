/* A minimal FMI 3.0 co-simulation host in C: tests/c_host/host.c's run for the native FMI 3.0
 * FMUs (build/fmus/fmi3), on Linux (binaries/x86_64-linux/MODEL_ID.so) and, cross-compiled with
 * mingw-w64 and the dlopen shim beside this file, under Wine (binaries/x86_64-windows/MODEL_ID.dll;
 * tests/test_windows_binaries.py).
 *
 *   host3 FMU_DIR MODEL_ID TOKEN N_STEPS STEP PARAMS INPUTS OUTPUTS state
 *
 * PARAMS    "vr=value,..." Float64 parameters set in initialization mode ("" for none); an item
 *           "ivr=value" is an Int32 parameter (fmi3SetInt32)
 * INPUTS    "vr=value,..." Float64 inputs set before every doStep (held)
 * OUTPUTS   "vr,vr,..." Float64 outputs printed at every communication point
 *
 * As host.c with "state": fmi3GetFMUState at step N_STEPS/2; after the run fmi3SetFMUState back to
 * it and the second half replayed, then the state serialized, deserialized, set and replayed again;
 * both replays must equal the run bitwise (exit 1 naming the step otherwise). Prints one line per
 * communication point, "t v1 v2 ..." (%.17g), log messages to stderr; exit 0, or 1 naming the FMI
 * function and status that failed. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#define MAX_VARS 64

static const char *status_name(fmi3Status s)
{
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal"};
    return (s >= 0 && s <= 4) ? names[s] : "?";
}

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%s] (%s): %s\n", status_name(status), category ? category : "", message ? message : "");
}

/* "vr=value,vr=value" or "vr,vr" into arrays; returns the count */
static size_t parse_list(const char *spec, fmi3ValueReference *vr, double *val, int *is_int)
{
    size_t n = 0;
    const char *p = spec;
    while (p && *p && n < MAX_VARS) {
        char *end;
        if (is_int) is_int[n] = *p == 'i';
        if (*p == 'i') p++;
        vr[n] = (fmi3ValueReference)strtoul(p, &end, 10);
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

#define CHECK(call, what, t)                                                            \
    do {                                                                                \
        fmi3Status st_ = (call);                                                        \
        if (st_ > fmi3Warning) {                                                        \
            fprintf(stderr, "error: %s returned %s at t=%.9g\n", what, status_name(st_), \
                    (double)(t));                                                       \
            if (st_ == fmi3Discard) fmi3Terminate(c);                                   \
            fmi3FreeInstance(c);                                                        \
            free(rows);                                                                 \
            return 1;                                                                   \
        }                                                                               \
    } while (0)

int main(int argc, char **argv)
{
    if (argc != 10 || strcmp(argv[9], "state") != 0) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID TOKEN N_STEPS STEP PARAMS INPUTS OUTPUTS state\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *token = argv[3];
    long n_steps = strtol(argv[4], NULL, 10);
    double h = strtod(argv[5], NULL);
    fmi3ValueReference p_vr[MAX_VARS], in_vr[MAX_VARS], out_vr[MAX_VARS];
    double p_val[MAX_VARS], in_val[MAX_VARS], out_val[MAX_VARS];
    int p_int[MAX_VARS];
    size_t n_p = parse_list(argv[6], p_vr, p_val, p_int);
    size_t n_in = parse_list(argv[7], in_vr, in_val, NULL);
    size_t n_out = parse_list(argv[8], out_vr, NULL, NULL);

    char path[4096], resources[4096];
#ifdef _WIN32
    snprintf(path, sizeof path, "%s/binaries/x86_64-windows/%s.dll", dir, model);
    snprintf(resources, sizeof resources, "%s\\resources\\", dir);
#else
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, model);
    snprintf(resources, sizeof resources, "%s/resources/", dir);
#endif
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "error: cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    LOAD(fmi3InstantiateCoSimulation)
    LOAD(fmi3EnterInitializationMode)
    LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3SetFloat64)
    LOAD(fmi3SetInt32)
    LOAD(fmi3GetFloat64)
    LOAD(fmi3DoStep)
    LOAD(fmi3Terminate)
    LOAD(fmi3FreeInstance)
    LOAD(fmi3GetFMUState)
    LOAD(fmi3SetFMUState)
    LOAD(fmi3FreeFMUState)
    LOAD(fmi3SerializedFMUStateSize)
    LOAD(fmi3SerializeFMUState)
    LOAD(fmi3DeserializeFMUState)

    double *rows = NULL;
    fmi3Instance c = fmi3InstantiateCoSimulation("c_host3", token, resources, fmi3False, fmi3True, fmi3False,
                                                 fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c) {
        fprintf(stderr, "error: fmi3InstantiateCoSimulation failed\n");
        return 1;
    }
    CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode", 0.0);
    for (size_t i = 0; i < n_p; i++) {
        if (p_int[i]) {
            fmi3Int32 v = (fmi3Int32)p_val[i];
            CHECK(fmi3SetInt32(c, &p_vr[i], 1, &v, 1), "fmi3SetInt32 (parameters)", 0.0);
        } else {
            CHECK(fmi3SetFloat64(c, &p_vr[i], 1, &p_val[i], 1), "fmi3SetFloat64 (parameters)", 0.0);
        }
    }
    CHECK(fmi3ExitInitializationMode(c), "fmi3ExitInitializationMode", 0.0);

    long half = n_steps / 2;
    fmi3FMUState saved = NULL;
    rows = (double *)calloc((size_t)(n_steps + 1) * (n_out ? n_out : 1), sizeof(double));
    if (!rows) {
        fprintf(stderr, "error: out of memory\n");
        fmi3FreeInstance(c);
        return 1;
    }
    for (int pass = 0; pass < 3; pass++) {
        if (pass > 0) {
            if (pass == 2) {
                size_t size = 0;
                CHECK(fmi3SerializedFMUStateSize(c, saved, &size), "fmi3SerializedFMUStateSize", half * h);
                fmi3Byte *bytes = (fmi3Byte *)malloc(size ? size : 1);
                fmi3FMUState copy = NULL;
                fmi3Status st = bytes ? fmi3SerializeFMUState(c, saved, bytes, size) : fmi3Error;
                if (st == fmi3OK) st = fmi3DeserializeFMUState(c, bytes, size, &copy);
                free(bytes);
                CHECK(st, "fmi3SerializeFMUState/fmi3DeserializeFMUState", half * h);
                CHECK(fmi3FreeFMUState(c, &saved), "fmi3FreeFMUState", half * h);
                saved = copy;
                fprintf(stderr, "state: %lu bytes serialized\n", (unsigned long)size);
            }
            CHECK(fmi3SetFMUState(c, saved), "fmi3SetFMUState", half * h);
        }
        for (long k = pass ? half : 0;; k++) {
            double t = k * h;
            if (k < n_steps && n_in) CHECK(fmi3SetFloat64(c, in_vr, n_in, in_val, n_in), "fmi3SetFloat64", t);
            if (pass == 0 && k == half) CHECK(fmi3GetFMUState(c, &saved), "fmi3GetFMUState", t);
            CHECK(fmi3GetFloat64(c, out_vr, n_out, out_val, n_out), "fmi3GetFloat64", t);
            if (pass == 0) {
                printf("%.17g", t);
                for (size_t i = 0; i < n_out; i++) printf(" %.17g", out_val[i]);
                printf("\n");
                memcpy(rows + k * n_out, out_val, n_out * sizeof(double));
            } else if (memcmp(rows + k * n_out, out_val, n_out * sizeof(double)) != 0) {
                fprintf(stderr, "error: replay %d from the saved state differs at t=%.17g\n", pass, t);
                fmi3FreeFMUState(c, &saved);
                fmi3FreeInstance(c);
                free(rows);
                return 1;
            }
            if (k == n_steps) break;
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            fmi3Float64 last = t;
            CHECK(fmi3DoStep(c, t, h, fmi3True, &event, &terminate, &early, &last), "fmi3DoStep", t);
        }
    }
    fprintf(stderr, "state: both replays equal the run bitwise from t=%.17g\n", half * h);
    CHECK(fmi3FreeFMUState(c, &saved), "fmi3FreeFMUState", n_steps * h);
    free(rows);
    rows = NULL;
    fflush(stdout);
    CHECK(fmi3Terminate(c), "fmi3Terminate", n_steps * h);
    fmi3FreeInstance(c);
    return 0;
}
