/* What the FMI 2.0 and FMI 3.0 wrappers share (core.h): one instance of a model, its state
 * machine, messages, parameter and input checks, and its FMU state in one fixed layout.
 *
 * The same behaviour as the pythonfmu FMUs' base class (fmus/base.py), with the same messages:
 * - the state machine (instantiated, initialization mode, step mode, terminated): fixed
 *   parameters only before <prefix>ExitInitializationMode, nothing set after <prefix>Terminate,
 *   doStep only in step mode; a refused call is logged naming the variable and the phase and
 *   returns Error (pythonfmu can only return Fatal), the instance unchanged;
 * - parameters validated when initialization ends (Real ones finite, then the model's setup):
 *   refused by an error log, ExitInitializationMode returns OK (libcosim aborts on a failure of
 *   that call), every later doStep returns Discard with the reason;
 * - non-finite inputs refused where they are used (doStep; direct-feedthrough outputs, which
 *   keep their last finite values), never at the setter;
 * - time: the communication point the host gives plus the step (as fmus/base.py keeps it);
 * - the FMU state and its serialization: one fixed little-endian layout (below), the in-memory
 *   state is the serialized bytes; every field is checked before anything changes.
 * Messages go through the wrapper's `emit` (warnings and errors always, category logStatus*),
 * prefixed with the instance name. Memory only through the instance's alloc/release.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core.h"

#define STATE_MAGIC "SRFMUST1"     /* 8 bytes */
#define STATE_VERSION 1u
#define STATE_OBJECT 0x53525354u   /* marks an FMU state of ours in memory */

const char *const SR_PHASE[SR_N_PHASES] = {"instantiated", "initialization mode", "step mode", "terminated"};

typedef struct {
    uint32_t tag;
    size_t size;
    unsigned char *bytes;
} State;

/* ------------------------------------------------------------------ messages */
int sr_fail(sr_msg *msg, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(msg->text, msg->size, format, args);
    va_end(args);
    return 1;
}

const char *sr_repr(double x, char *buf)
{
    char tmp[40], digits[24];
    int p, n = 0, e, i, k = 0;
    const char *s;
    if (isnan(x)) return strcpy(buf, "nan");
    if (isinf(x)) return strcpy(buf, x > 0 ? "inf" : "-inf");
    if (x == 0.0) return strcpy(buf, signbit(x) ? "-0.0" : "0.0");
    for (p = 1; p <= 17; p++) {             /* the shortest digits that read back as x */
        snprintf(tmp, sizeof tmp, "%.*e", p - 1, x);
        if (strtod(tmp, NULL) == x) break;
    }
    for (s = tmp; *s && *s != 'e'; s++)     /* digits without sign and decimal point (any locale) */
        if (*s >= '0' && *s <= '9') digits[n++] = *s;
    digits[n] = 0;
    e = atoi(s + 1);
    if (x < 0) buf[k++] = '-';
    if (e >= -4 && e < 16) {                /* positional, as Python's repr */
        if (e >= 0) {
            for (i = 0; i <= e; i++) buf[k++] = i < n ? digits[i] : '0';
            buf[k++] = '.';
            if (n > e + 1) for (i = e + 1; i < n; i++) buf[k++] = digits[i];
            else buf[k++] = '0';
        } else {
            buf[k++] = '0';
            buf[k++] = '.';
            for (i = 0; i < -e - 1; i++) buf[k++] = '0';
            for (i = 0; i < n; i++) buf[k++] = digits[i];
        }
        buf[k] = 0;
    } else {
        buf[k++] = digits[0];
        if (n > 1) {
            buf[k++] = '.';
            for (i = 1; i < n; i++) buf[k++] = digits[i];
        }
        sprintf(buf + k, "e%c%02d", e < 0 ? '-' : '+', e < 0 ? -e : e);
    }
    return buf;
}

void sr_send(const sr_instance *c, int status, const char *text)
{
    char full[SR_MSG_SIZE + 256];
    if (!c->emit) return;
    snprintf(full, sizeof full, "%s: %s", c->name, text);
    c->emit(c, status, status == SR_WARNING ? "logStatusWarning" : status == SR_DISCARD ? "logStatusDiscard"
            : status == SR_FATAL ? "logStatusFatal" : "logStatusError", full);
}

void sr_logf(const sr_instance *c, int status, const char *format, ...)
{
    char text[SR_MSG_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    sr_send(c, status, text);
}

/* A refused call: logged (status error), SR_ERROR; nothing changed. */
int sr_refuse(const sr_instance *c, const char *format, ...)
{
    char text[SR_MSG_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    sr_send(c, SR_ERROR, text);
    return SR_ERROR;
}

static void warn_hook(void *instance, const char *text) { sr_send((const sr_instance *)instance, SR_WARNING, text); }

/* ------------------------------------------------------------------ helpers */
static int bad_vr(const sr_instance *c, const char *call, const unsigned int vr[], size_t nvr,
                  const void *values, int type)
{
    size_t i;
    if (nvr > 0 && (!vr || !values)) {
        sr_logf(c, SR_ERROR, "%s: vr or value array is NULL with nvr=%lu", call, (unsigned long)nvr);
        return 1;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= c->m->n_vars) {
            sr_logf(c, SR_ERROR, "%s: valueReference %u is not a variable of %s (0..%lu)", call, vr[i],
                  c->m->identifier, (unsigned long)c->m->n_vars - 1);
            return 1;
        }
        if (c->m->vars[vr[i]].type != type) {
            sr_logf(c, SR_ERROR, "Variable with valueReference=%u is not of type %s!", vr[i], c->api->types[type]);
            return 1;
        }
    }
    return 0;
}

static int inputs_nonfinite(const sr_instance *c)
{
    size_t i;
    for (i = 0; i < c->m->n_vars; i++)
        if (c->m->vars[i].causality == SR_INPUT && !isfinite(c->v[i])) return 1;
    return 0;
}

static void set_failure(sr_instance *c, const char *text)
{
    c->failed = 1;
    snprintf(c->failure, sizeof c->failure, "%s", text);
    sr_send(c, SR_ERROR, c->failure);
}

/* "input tau_c0=nan at t=0.0: inputs must be finite" */
static void fail_inputs(sr_instance *c, double t)
{
    char text[SR_MSG_SIZE], r[32];
    size_t i, k = 0;
    k += snprintf(text, sizeof text, "input ");
    for (i = 0; i < c->m->n_vars && k < sizeof text - 100; i++)
        if (c->m->vars[i].causality == SR_INPUT && !isfinite(c->v[i]))
            k += snprintf(text + k, sizeof text - k, "%s%s=%s", k > 6 ? ", " : "", c->m->vars[i].name,
                          sr_repr(c->v[i], r));
    snprintf(text + k, sizeof text - k, " at t=%s: inputs must be finite", sr_repr(t, r));
    set_failure(c, text);
}

/* The model's setup with the host's memory callbacks; a model's work is released (what setup
 * allocated in it) before the wrapper frees it. */
static int model_setup(const sr_instance *c, const double *v, void *work, sr_msg *msg)
{
    sr_memory mem;
    mem.alloc = c->alloc;
    mem.free = c->release;
    return c->m->setup(v, work, &mem, msg);
}

/* doubles of state for the parameters in v */
static size_t state_n(const sr_model *m, const double *v) { return m->state_size ? m->state_size(v) : m->n_state; }

/* c->state sized for c->v (zeroed when its size changes); 0, or 1 out of memory (unchanged) */
static int fit_state(sr_instance *c)
{
    const size_t n = state_n(c->m, c->v);
    double *s;
    if (n == c->n_state) return 0;
    s = (double *)c->alloc(n ? n : 1, sizeof(double));
    if (!s) return 1;
    c->release(c->state);
    c->state = s;
    c->n_state = n;
    return 0;
}

static void free_work(const sr_instance *c, void *work)
{
    sr_memory mem;
    if (!work) return;
    mem.alloc = c->alloc;
    mem.free = c->release;
    if (c->m->release) c->m->release(work, &mem);
    c->release(work);
}

static void outputs_now(sr_instance *c)
{
    c->m->outputs(c->v, c->work, c->state, c->time);
    c->lazy_stale = c->m->lazy_outputs != NULL;
}

/* The model's lazy outputs (model.h) brought up to date with the state. */
static void lazy_now(sr_instance *c)
{
    c->m->lazy_outputs(c->v, c->work, c->state);
    c->lazy_stale = 0;
}

/* Direct feedthrough computed on read; before initialization ends, from the current parameters
 * (fmus/base.py _refresh_outputs). */
static void refresh(sr_instance *c)
{
    char text[SR_MSG_SIZE], r[32];
    sr_msg msg = {text, sizeof text};
    size_t i, k, n_in;
    if (!c->initialized) {
        if (!c->preview_valid) {
            c->preview_valid = 1;
            c->preview_broken = 0;
            if (model_setup(c, c->v, c->work, &msg)) {
                c->preview_broken = 1;
                sr_logf(c, SR_WARNING, "outputs not computable yet: %s", text);
            } else if (fit_state(c)) {
                c->preview_broken = 1;
                sr_logf(c, SR_WARNING, "outputs not computable yet: out of memory for the state");
            } else
                c->m->reset(c->v, c->work, c->state);
            c->dirty = 1;
        }
        if (c->dirty && !c->preview_broken) {
            c->dirty = 0;
            if (!c->nonfinite) outputs_now(c);
        }
        return;
    }
    if (!c->dirty) return;
    c->dirty = 0;
    if (c->failed || !c->m->feedthrough) return;
    if (c->nonfinite) {
        fail_inputs(c, c->time);
        return;
    }
    outputs_now(c);
    for (i = 0; i < c->m->n_vars; i++)
        if (c->m->vars[i].causality == SR_OUTPUT && !isfinite(c->v[i])) break;
    if (i == c->m->n_vars) {
        memcpy(c->good, c->v, c->m->n_vars * sizeof(double));
        return;
    }
    k = snprintf(text, sizeof text, "output %s=", c->m->vars[i].name);
    k += snprintf(text + k, sizeof text - k, "%s at t=", sr_repr(c->v[i], r));
    k += snprintf(text + k, sizeof text - k, "%s: not finite (inputs ", sr_repr(c->time, r));
    for (n_in = 0, i = 0; i < c->m->n_vars && k < sizeof text - 200; i++) {
        if (c->m->vars[i].causality != SR_INPUT) continue;
        if (n_in == 6) {
            k += snprintf(text + k, sizeof text - k, ", ...");
            break;
        }
        k += snprintf(text + k, sizeof text - k, "%s%s=%.3g", n_in ? ", " : "", c->m->vars[i].name, c->v[i]);
        n_in++;
    }
    snprintf(text + k, sizeof text - k, "); outputs kept at their last values");
    for (i = 0; i < c->m->n_vars; i++)
        if (c->m->vars[i].causality == SR_OUTPUT) c->v[i] = c->good[i];
    set_failure(c, text);
}

static void start_values(sr_instance *c)
{
    size_t i;
    for (i = 0; i < c->m->n_vars; i++) c->v[i] = c->good[i] = c->m->vars[i].start;
    memset(c->state, 0, (c->n_state ? c->n_state : 1) * sizeof(double));
    c->phase = SR_INSTANTIATED;
    c->initialized = c->failed = c->nonfinite = c->lazy_stale = 0;
    c->dirty = 1;
    c->preview_valid = c->preview_broken = 0;
    c->time = 0.0;
    c->failure[0] = 0;
}

/* The Real parameters finite, then the model's checks; 0 or the reason in msg. */
static int check_parameters(const sr_instance *c, const double *v, void *work, sr_msg *msg)
{
    char r[32];
    size_t i;
    for (i = 0; i < c->m->n_vars; i++)
        if (c->m->vars[i].causality == SR_PARAMETER && c->m->vars[i].type == SR_REAL && !isfinite(v[i]))
            return sr_fail(msg, "%s=%s: must be finite", c->m->vars[i].name, sr_repr(v[i], r));
    return model_setup(c, v, work, msg);
}

/* ------------------------------------------------------------------ get and set */
static void names_of(const sr_instance *c, const unsigned int vr[], size_t nvr, char *out, size_t size)
{
    size_t i, k = 0;
    out[0] = 0;
    for (i = 0; i < nvr && i < 4; i++) {
        if (vr[i] < c->m->n_vars)
            k += snprintf(out + k, size - k, "%s%s", i ? ", " : "", c->m->vars[vr[i]].name);
        else
            k += snprintf(out + k, size - k, "%svalueReference %u", i ? ", " : "", vr[i]);
        if (k >= size) return;
    }
    if (nvr > 4) snprintf(out + k, size - k, ", ...");
}

static void value_text(int type, double x, char *buf)
{
    if (type == SR_REAL) sr_repr(x, buf);
    else if (type == SR_BOOLEAN) strcpy(buf, x != 0.0 ? "True" : "False");
    else sprintf(buf, "%.0f", x);
}

/* The checks of a set call, all before anything is set (all or nothing). */
static int check_set(sr_instance *c, const char *call, const unsigned int vr[], size_t nvr,
                            const double *values)
{
    char names[512], r[32], old[32];
    size_t i;
    if (nvr == 0) return SR_OK;
    if (c->phase == SR_TERMINATED) {
        names_of(c, vr, nvr, names, sizeof names);
        return sr_refuse(c, "%s of %s refused in terminated: after %sTerminate only getters, %sReset and "
                         "%sFreeInstance are allowed (%s)", call, names, c->api->prefix, c->api->prefix,
                         c->api->prefix, c->api->standard);
    }
    for (i = 0; i < nvr; i++) {
        const sr_var *var = &c->m->vars[vr[i]];
        if (var->causality == SR_INPUT) continue;       /* (the hot path: inputs are always settable) */
        value_text(var->type, values[i], r);
        if (var->causality == SR_OUTPUT)
            return sr_refuse(c, "%s not set to %s: it is output (only parameters and inputs can be set)", var->name, r);
        if (c->phase != SR_INSTANTIATED && c->phase != SR_INITIALIZATION_MODE) {
            value_text(var->type, c->v[vr[i]], old);
            return sr_refuse(c, "%s not set to %s in %s: %s is a fixed parameter, set only before "
                             "%sExitInitializationMode (%s); it keeps %s",
                          var->name, r, SR_PHASE[c->phase], var->name, c->api->prefix, c->api->standard, old);
        }
    }
    return SR_OK;
}

static void apply_set(sr_instance *c, const unsigned int vr[], size_t nvr, const double *values)
{
    size_t i;
    int input = 0, parameter = 0;
    for (i = 0; i < nvr; i++) {
        c->v[vr[i]] = values[i];
        if (c->m->vars[vr[i]].causality == SR_INPUT) input = 1;
        else parameter = 1;
    }
    if (input) {
        c->nonfinite = inputs_nonfinite(c);
        c->dirty = 1;
    }
    if (parameter) c->preview_valid = 0;
}

/* ------------------------------------------------------------------ FMU state
 * Layout (little-endian, no padding):
 *   magic "SRFMUST1" (8) | version u32 | identifier length u32, bytes | GUID length u32, bytes |
 *   n_vars u32 | n_state u32 | phase u32 | initialized u32 | failed u32 | failure length u32,
 *   bytes | time f64 | v[n_vars] f64 | state[n_state] f64
 */
typedef struct {
    unsigned char *p;
    size_t at, size;
} Writer;

static void put(Writer *w, const void *data, size_t n)
{
    if (w->p) memcpy(w->p + w->at, data, n);
    w->at += n;
}

static void put_u32(Writer *w, uint32_t x)
{
    unsigned char b[4] = {(unsigned char)x, (unsigned char)(x >> 8), (unsigned char)(x >> 16), (unsigned char)(x >> 24)};
    put(w, b, 4);
}

static void put_f64(Writer *w, double x)
{
    uint64_t u;
    unsigned char b[8];
    int i;
    memcpy(&u, &x, 8);
    for (i = 0; i < 8; i++) b[i] = (unsigned char)(u >> (8 * i));
    put(w, b, 8);
}

static void put_text(Writer *w, const char *s)
{
    put_u32(w, (uint32_t)strlen(s));
    put(w, s, strlen(s));
}

static size_t encode(const sr_instance *c, unsigned char *out)
{
    Writer w = {out, 0, 0};
    size_t i;
    put(&w, STATE_MAGIC, 8);
    put_u32(&w, STATE_VERSION);
    put_text(&w, c->m->identifier);
    put_text(&w, c->m->guid);
    put_u32(&w, (uint32_t)c->m->n_vars);
    put_u32(&w, (uint32_t)c->n_state);
    put_u32(&w, (uint32_t)c->phase);
    put_u32(&w, (uint32_t)c->initialized);
    put_u32(&w, (uint32_t)c->failed);
    put_text(&w, c->failed ? c->failure : "");
    put_f64(&w, c->time);
    for (i = 0; i < c->m->n_vars; i++) put_f64(&w, c->v[i]);
    for (i = 0; i < c->n_state; i++) put_f64(&w, c->state[i]);
    return w.at;
}

typedef struct {
    const unsigned char *p;
    size_t at, size;
    sr_msg *msg;
    int bad;
} Reader;

static int take(Reader *r, size_t n, const char *field)
{
    if (r->bad) return 0;
    if (r->size - r->at < n) {
        r->bad = sr_fail(r->msg, "field %s: the state ends after %lu bytes", field, (unsigned long)r->size);
        return 0;
    }
    r->at += n;
    return 1;
}

static uint32_t get_u32(Reader *r, const char *field)
{
    const unsigned char *b = r->p + r->at;
    if (!take(r, 4, field)) return 0;
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

static double get_f64(Reader *r, const char *field)
{
    const unsigned char *b = r->p + r->at;
    uint64_t u = 0;
    double x;
    int i;
    if (!take(r, 8, field)) return 0.0;
    for (i = 0; i < 8; i++) u |= (uint64_t)b[i] << (8 * i);
    memcpy(&x, &u, 8);
    return x;
}

static void expect_text(Reader *r, const char *field, const char *want)
{
    uint32_t n = get_u32(r, field);
    const unsigned char *b = r->p + r->at;
    if (r->bad) return;
    if (n > 256 || !take(r, n, field)) {
        if (!r->bad) r->bad = sr_fail(r->msg, "field %s: length %u, at most 256", field, n);
        return;
    }
    if (n != strlen(want) || memcmp(b, want, n) != 0)
        r->bad = sr_fail(r->msg, "field %s: %.*s, this FMU's is %s", field, (int)n, (const char *)b, want);
}

static void expect_u32(Reader *r, const char *field, uint32_t want)
{
    uint32_t x = get_u32(r, field);
    if (!r->bad && x != want) r->bad = sr_fail(r->msg, "field %s: %u, this FMU's is %u", field, x, want);
}

/* The parameters in v are the instance's, bitwise, and its work was built from them (it is
 * initialized): a state with them needs no set-up (the plant's takes milliseconds). */
static int same_parameters(const sr_instance *c, const double *v)
{
    size_t i;
    if (!c->initialized) return 0;
    for (i = 0; i < c->m->n_vars; i++)
        if (c->m->vars[i].causality == SR_PARAMETER && memcmp(&v[i], &c->v[i], sizeof(double)) != 0) return 0;
    return 1;
}

/* Decode and check `bytes` against this FMU into the given arrays (not the instance's; the state
 * into *state_out, n_state_out doubles, allocated here: the caller frees it); 0, or nonzero with
 * the reason. `work` is scratch for the model's setup. */
static int decode(const sr_instance *c, const unsigned char *bytes, size_t size, int *phase, int *initialized,
                  int *failed, char *failure, double *time, double *v, double **state_out, size_t *n_state_out,
                  void *work, sr_msg *msg)
{
    double *state;
    uint32_t n_state;
    Reader r = {bytes, 0, size, msg, 0};
    char rb[32], inner[SR_MSG_SIZE];
    sr_msg setup_msg = {inner, sizeof inner};
    uint32_t n;
    size_t i;
    const unsigned char *b = bytes;
    if (!bytes) return sr_fail(msg, "no state (NULL)");
    if (take(&r, 8, "magic") && memcmp(b, STATE_MAGIC, 8) != 0)
        return sr_fail(msg, "field magic: not a state of a native space-robot FMU");
    expect_u32(&r, "version", STATE_VERSION);
    expect_text(&r, "modelIdentifier", c->m->identifier);
    expect_text(&r, "guid", c->m->guid);
    expect_u32(&r, "n_vars", (uint32_t)c->m->n_vars);
    if (c->m->state_size)
        n_state = get_u32(&r, "n_state");       /* checked against the parameters below */
    else
        expect_u32(&r, "n_state", n_state = (uint32_t)c->m->n_state);
    *phase = (int)get_u32(&r, "phase");
    *initialized = (int)get_u32(&r, "initialized");
    *failed = (int)get_u32(&r, "failed");
    n = get_u32(&r, "failure");
    if (r.bad) return 1;
    if (*phase < 0 || *phase >= SR_N_PHASES) return sr_fail(msg, "field phase: %d, not one of 0..%d", *phase, SR_N_PHASES - 1);
    if (*initialized != 0 && *initialized != 1) return sr_fail(msg, "field initialized: %d, not 0 or 1", *initialized);
    if (*failed != 0 && *failed != 1) return sr_fail(msg, "field failed: %d, not 0 or 1", *failed);
    if (*initialized && (*phase == SR_INSTANTIATED || *phase == SR_INITIALIZATION_MODE))
        return sr_fail(msg, "field initialized: true in %s", SR_PHASE[*phase]);
    if (n >= SR_MSG_SIZE) return sr_fail(msg, "field failure: length %u, at most %d", n, SR_MSG_SIZE - 1);
    b = bytes + r.at;
    if (!take(&r, n, "failure")) return 1;
    if (memchr(b, 0, n)) return sr_fail(msg, "field failure: contains a NUL byte");
    memcpy(failure, b, n);
    failure[n] = 0;
    if (*failed != (n > 0)) return sr_fail(msg, "field failure: %s with failed=%d", n ? "a message" : "empty", *failed);
    *time = get_f64(&r, "time");
    for (i = 0; i < c->m->n_vars; i++) v[i] = get_f64(&r, c->m->vars[i].name);
    if (r.bad) return 1;
    if (n_state != state_n(c->m, v))
        return sr_fail(msg, "field n_state: %u, this FMU's for the state's parameters is %lu", n_state,
                       (unsigned long)state_n(c->m, v));
    if ((size - r.at) / 8 < n_state) return sr_fail(msg, "field state: the state ends after %lu bytes", (unsigned long)size);
    *state_out = state = (double *)c->alloc(n_state ? n_state : 1, sizeof(double));
    if (!state) return sr_fail(msg, "out of memory");
    *n_state_out = n_state;
    for (i = 0; i < n_state; i++) state[i] = get_f64(&r, "state");
    if (r.bad) return 1;
    if (r.at != size) return sr_fail(msg, "size: %lu bytes, this FMU's states have %lu", (unsigned long)size, (unsigned long)r.at);
    if (!isfinite(*time)) return sr_fail(msg, "field time: %s, must be finite", sr_repr(*time, rb));
    for (i = 0; i < c->m->n_vars; i++) {
        const sr_var *var = &c->m->vars[i];
        if (var->type == SR_INTEGER && !(v[i] == floor(v[i]) && v[i] >= -2147483648.0 && v[i] <= 2147483647.0))
            return sr_fail(msg, "field %s: %s, not a 32-bit integer", var->name, sr_repr(v[i], rb));
        if (var->type == SR_BOOLEAN && v[i] != 0.0 && v[i] != 1.0)
            return sr_fail(msg, "field %s: %s, not a Boolean (0 or 1)", var->name, sr_repr(v[i], rb));
        if (var->causality == SR_OUTPUT && *initialized && !*failed && c->m->feedthrough && !isfinite(v[i]))
            return sr_fail(msg, "field %s: %s, must be finite (an output of an initialized FMU)", var->name, sr_repr(v[i], rb));
    }
    for (i = 0; i < n_state; i++)
        if (!isfinite(state[i])) return sr_fail(msg, "field state[%lu]: %s, must be finite", (unsigned long)i, sr_repr(state[i], rb));
    if (*initialized && !same_parameters(c, v) && check_parameters(c, v, work, &setup_msg))
        return sr_fail(msg, "the state's parameters are invalid: %s", inner);
    return 0;
}

static State *new_state(const sr_instance *c, size_t size)
{
    State *s = (State *)c->alloc(1, sizeof(State));
    if (!s) return NULL;
    s->bytes = (unsigned char *)c->alloc(size ? size : 1, 1);
    if (!s->bytes) {
        c->release(s);
        return NULL;
    }
    s->tag = STATE_OBJECT;
    s->size = size;
    return s;
}

static void release_state(const sr_instance *c, State *s)
{
    c->release(s->bytes);
    s->tag = 0;
    c->release(s);
}
/* ------------------------------------------------------------------ life cycle */
sr_instance *sr_instantiate(const sr_model *m, const sr_api *api, const char *name, void *(*alloc)(size_t, size_t),
                            void (*release)(void *), sr_emit emit, void *host)
{
    sr_instance *c = (sr_instance *)alloc(1, sizeof(sr_instance));
    size_t n = strlen(name) + 1;
    if (!c) return NULL;
    c->m = m;
    c->api = api;
    c->alloc = alloc;
    c->release = release;
    c->emit = emit;
    c->host = host;
    c->name = (char *)alloc(n, 1);
    c->v = (double *)alloc(m->n_vars, sizeof(double));
    c->good = (double *)alloc(m->n_vars, sizeof(double));
    c->state = (double *)alloc(m->n_state ? m->n_state : 1, sizeof(double));
    c->work = alloc(m->work_size ? m->work_size : 1, 1);
    if (!c->name || !c->v || !c->good || !c->state || !c->work) {
        if (c->name) release(c->name);
        if (c->v) release(c->v);
        if (c->good) release(c->good);
        if (c->state) release(c->state);
        if (c->work) release(c->work);
        release(c);
        return NULL;
    }
    memcpy(c->name, name, n);
    c->n_state = m->n_state;
    start_values(c);
    return c;
}

void sr_free_instance(sr_instance *c)
{
    void (*release)(void *);
    if (!c) return;
    release = c->release;
    release(c->name);
    release(c->v);
    release(c->good);
    release(c->state);
    free_work(c, c->work);
    release(c);
}

void sr_reset(sr_instance *c) { start_values(c); }

int sr_require(const sr_instance *c, const char *call, int phase, const char *after)
{
    if (c->phase != phase)
        return sr_refuse(c, "%s refused in %s: allowed only %s (%s)", call, SR_PHASE[c->phase], after, c->api->standard);
    return SR_OK;
}

int sr_start_time(sr_instance *c, const char *call, double start)
{
    char r[32];
    if (!isfinite(start)) return sr_refuse(c, "%s: startTime=%s must be finite", call, sr_repr(start, r));
    c->time = start;
    c->preview_valid = 0;
    return SR_OK;
}

int sr_exit_initialization(sr_instance *c)
{
    char text[SR_MSG_SIZE - 32], full[SR_MSG_SIZE];
    sr_msg msg = {text, sizeof text};
    c->phase = SR_STEP_MODE;
    if (check_parameters(c, c->v, c->work, &msg)) {
        snprintf(full, sizeof full, "initialization rejected: %s", text);
        set_failure(c, full);
        return SR_OK;
    }
    if (fit_state(c)) {
        set_failure(c, "initialization rejected: out of memory for the state");
        return SR_OK;
    }
    c->initialized = 1;
    c->failed = 0;
    c->m->reset(c->v, c->work, c->state);
    if (!c->m->feedthrough) outputs_now(c);
    memcpy(c->good, c->v, c->m->n_vars * sizeof(double));
    c->dirty = 1;
    return SR_OK;
}

/* ------------------------------------------------------------------ get and set */
int sr_set(sr_instance *c, const char *call, const unsigned int vr[], size_t nvr, int type, const void *values,
           double (*value)(const void *values, size_t i))
{
    double buf[64];
    size_t i, done, n;
    if (bad_vr(c, call, vr, nvr, values, type)) return SR_ERROR;
    for (done = 0; done < nvr; done += n) {     /* every chunk checked before any is set */
        n = nvr - done < 64 ? nvr - done : 64;
        for (i = 0; i < n; i++) buf[i] = value(values, done + i);
        if (check_set(c, call, vr + done, n, buf) != SR_OK) return SR_ERROR;
    }
    for (done = 0; done < nvr; done += n) {
        n = nvr - done < 64 ? nvr - done : 64;
        for (i = 0; i < n; i++) buf[i] = value(values, done + i);
        apply_set(c, vr + done, n, buf);
    }
    return SR_OK;
}

int sr_get(sr_instance *c, const char *call, const unsigned int vr[], size_t nvr, int type, void *values,
           void (*store)(void *values, size_t i, double x))
{
    size_t i;
    if (bad_vr(c, call, vr, nvr, values, type)) return SR_ERROR;
    if (type == SR_REAL && (c->dirty || !c->initialized)) refresh(c);
    if (c->lazy_stale)
        for (i = 0; i < nvr; i++)
            if (c->m->lazy(vr[i])) {
                lazy_now(c);
                break;
            }
    for (i = 0; i < nvr; i++) store(values, i, c->v[vr[i]]);
    return SR_OK;
}

int sr_not_typed(const sr_instance *c, const unsigned int vr[], size_t nvr, const char *type)
{
    if (nvr == 0) return SR_OK;
    return sr_refuse(c, "Variable with valueReference=%u is not of type %s!", vr ? vr[0] : 0u, type);
}

/* ------------------------------------------------------------------ doStep */
int sr_do_step(sr_instance *c, double t, double h)
{
    char text[SR_MSG_SIZE], r[32], r2[32];
    sr_msg msg = {text, sizeof text};
    sr_log log = {NULL, warn_hook};
    if (c->phase != SR_STEP_MODE) {      /* (Discard, as fmus/base.py: the host stays alive) */
        sr_logf(c, SR_ERROR, "doStep refused in %s at t=%s: %sDoStep is allowed only after "
                            "%sExitInitializationMode and before %sTerminate (%s)", SR_PHASE[c->phase], sr_repr(t, r),
               c->api->prefix, c->api->prefix, c->api->prefix, c->api->standard);
        return SR_DISCARD;
    }
    if (c->failed) {
        sr_logf(c, SR_ERROR, "doStep %s (%s)", c->initialized ? "after an earlier failure" : "refused", c->failure);
        return SR_DISCARD;
    }
    if (!(0.0 < h && h < INFINITY)) {
        snprintf(text, sizeof text, "communication step size %s at t=%s: must be > 0 and finite", sr_repr(h, r),
                 sr_repr(t, r2));
        set_failure(c, text);
        return SR_DISCARD;
    }
    if (c->nonfinite) {
        fail_inputs(c, t);
        return SR_DISCARD;
    }
    log.instance = c;
    if (c->m->step && c->m->step(c->v, c->work, c->state, t, h, &log, &msg)) {
        set_failure(c, text);
        return SR_DISCARD;
    }
    c->time = t + h;
    if (!c->m->feedthrough) outputs_now(c);
    c->dirty = 1;
    return SR_OK;
}

/* ------------------------------------------------------------------ FMU state (public) */
int sr_get_state(sr_instance *c, const char *call, void **FMUstate)
{
    State *s;
    size_t size;
    if (!FMUstate) return sr_refuse(c, "%s: %s is NULL", call, c->api->state_word);
    if (fit_state(c)) return sr_refuse(c, "%s: out of memory", call);
    if (c->lazy_stale) lazy_now(c);      /* a state holds every output's value */
    size = encode(c, NULL);
    s = (State *)*FMUstate;
    if (s && s->tag != STATE_OBJECT) return sr_refuse(c, "%s: *%s is not a state of this FMU", call, c->api->state_word);
    if (s && s->size != size) {
        release_state(c, s);
        s = NULL;
    }
    if (!s) s = new_state(c, size);
    if (!s) return sr_refuse(c, "%s: out of memory", call);
    encode(c, s->bytes);
    *FMUstate = s;
    return SR_OK;
}

int sr_set_state(sr_instance *c, const char *call, const void *FMUstate)
{
    const State *s = (const State *)FMUstate;
    char text[SR_MSG_SIZE], failure[SR_MSG_SIZE];
    sr_msg msg = {text, sizeof text};
    int phase, initialized, failed;
    double time;
    double *v, *state = NULL;
    size_t n_state = 0;
    void *work;
    int status = SR_OK;
    if (!s || s->tag != STATE_OBJECT)
        return sr_refuse(c, "%s refused, the instance is unchanged: not a state of this FMU", call);
    v = (double *)c->alloc(c->m->n_vars, sizeof(double));
    work = c->alloc(c->m->work_size ? c->m->work_size : 1, 1);
    if (!v || !work)
        status = sr_refuse(c, "%s: out of memory", call);
    else if (decode(c, s->bytes, s->size, &phase, &initialized, &failed, failure, &time, v, &state, &n_state, work,
                    &msg))
        status = sr_refuse(c, "%s refused, the instance is unchanged: %s", call, text);
    else {
        const int rebuild = initialized && !same_parameters(c, v);
        memcpy(c->v, v, c->m->n_vars * sizeof(double));
        memcpy(c->good, v, c->m->n_vars * sizeof(double));
        c->release(c->state);        /* the state's, of its size */
        c->state = state;
        c->n_state = n_state;
        state = NULL;
        if (rebuild) check_parameters(c, c->v, c->work, &msg);   /* accepted by decode: rebuilt here */
        c->phase = phase;
        c->initialized = initialized;
        c->failed = failed;
        strcpy(c->failure, failure);
        c->time = time;
        c->nonfinite = inputs_nonfinite(c);
        c->preview_valid = 0;
        c->dirty = 1;
        c->lazy_stale = 0;           /* (saved with its lazy outputs computed) */
    }
    if (v) c->release(v);
    if (state) c->release(state);
    free_work(c, work);
    return status;
}

int sr_free_state(sr_instance *c, const char *call, void **FMUstate)
{
    State *s;
    if (!FMUstate || !*FMUstate) return SR_OK;
    s = (State *)*FMUstate;
    if (s->tag != STATE_OBJECT) return sr_refuse(c, "%s: not a state of this FMU", call);
    release_state(c, s);
    *FMUstate = NULL;
    return SR_OK;
}

int sr_serialized_size(const sr_instance *c, const char *call, const void *FMUstate, size_t *size)
{
    const State *s = (const State *)FMUstate;
    if (!s || s->tag != STATE_OBJECT || !size) return sr_refuse(c, "%s: not a state of this FMU", call);
    *size = s->size;
    return SR_OK;
}

int sr_serialize(const sr_instance *c, const char *call, const void *FMUstate, unsigned char *serializedState,
                 size_t size)
{
    const State *s = (const State *)FMUstate;
    if (!s || s->tag != STATE_OBJECT) return sr_refuse(c, "%s: not a state of this FMU", call);
    if (!serializedState || size < s->size)
        return sr_refuse(c, "%s: a buffer of %lu bytes, the state has %lu", call, (unsigned long)size,
                      (unsigned long)s->size);
    memcpy(serializedState, s->bytes, s->size);
    return SR_OK;
}

int sr_deserialize(sr_instance *c, const char *call, const unsigned char *serializedState, size_t size,
                   void **FMUstate)
{
    char text[SR_MSG_SIZE], failure[SR_MSG_SIZE];
    sr_msg msg = {text, sizeof text};
    int phase, initialized, failed;
    double time;
    double *v, *state = NULL;
    size_t n_state = 0;
    void *work;
    State *s = NULL;
    int status = SR_OK;
    if (!FMUstate) return sr_refuse(c, "%s: %s is NULL", call, c->api->state_word);
    v = (double *)c->alloc(c->m->n_vars, sizeof(double));
    work = c->alloc(c->m->work_size ? c->m->work_size : 1, 1);
    if (!v || !work)
        status = sr_refuse(c, "%s: out of memory", call);
    else if (decode(c, serializedState, size, &phase, &initialized, &failed, failure, &time,
                    v, &state, &n_state, work, &msg))
        status = sr_refuse(c, "%s refused: %s", call, text);
    else if (!(s = new_state(c, size)))
        status = sr_refuse(c, "%s: out of memory", call);
    else {
        memcpy(s->bytes, serializedState, size);
        *FMUstate = s;        /* a new copy, as FMI 2.0 and 3.0 say (*FMUstate is not read) */
    }
    if (v) c->release(v);
    if (state) c->release(state);
    free_work(c, work);
    return status;
}
