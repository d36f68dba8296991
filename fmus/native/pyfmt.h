/* Numbers formatted as Python formats them, for messages that must equal the pythonfmu FMUs'
 * (the parameter tables' `f"{name}={value!r}: ..."` and `f"{x:.3g}"`): repr(float) (the shortest
 * decimal that reads back to the same double, Python's fixed/exponent rule) and format(x, '.Ng').
 * Independent of the C locale (a host may set LC_NUMERIC: the decimal point is always '.').
 * Included (static functions), like linalg.h; plain C99, libc only, no global state.
 */
#ifndef SR_NATIVE_PYFMT_H
#define SR_NATIVE_PYFMT_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* In place: every run of bytes that is not an ASCII letter, digit, '+' or '-' (a locale's
 * decimal point, one byte or several) becomes one '.'. */
static void sr_fmt_normalize(char *s)
{
    char *w = s;
    int in_point = 0;
    for (; *s; s++) {
        const char ch = *s;
        const int plain = (ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') ||
                          ch == '+' || ch == '-';
        if (plain) {
            *w++ = ch;
            in_point = 0;
        } else if (!in_point) {
            *w++ = '.';
            in_point = 1;
        }
    }
    *w = '\0';
}

/* format(v, '.{prec}g') (prec >= 1) into buf; returns snprintf's count. */
static int sr_fmt_g(char *buf, size_t size, double v, int prec)
{
    char tmp[64];
    if (isnan(v)) return snprintf(buf, size, "nan");
    if (isinf(v)) return snprintf(buf, size, v > 0 ? "inf" : "-inf");
    snprintf(tmp, sizeof tmp, "%.*g", prec, v);
    sr_fmt_normalize(tmp);
    return snprintf(buf, size, "%s", tmp);
}

/* repr(v) of a Python float into buf; returns snprintf's count. */
static int sr_fmt_repr(char *buf, size_t size, double v)
{
    char tmp[64], digits[24], out[64];
    int p, nd = 0, e, decpt, i, k = 0;
    const char *s;
    if (isnan(v)) return snprintf(buf, size, "nan");
    if (isinf(v)) return snprintf(buf, size, v > 0 ? "inf" : "-inf");
    if (v == 0.0) return snprintf(buf, size, signbit(v) ? "-0.0" : "0.0");
    for (p = 1; p <= 17; p++) {           /* the shortest correctly rounded decimal that reads back */
        snprintf(tmp, sizeof tmp, "%.*e", p - 1, v);
        if (strtod(tmp, NULL) == v) break;
    }
    s = tmp;
    if (*s == '-') s++;
    for (; *s && *s != 'e' && *s != 'E'; s++)
        if (*s >= '0' && *s <= '9' && nd < 20) digits[nd++] = *s;
    e = (*s == 'e' || *s == 'E') ? atoi(s + 1) : 0;
    while (nd > 1 && digits[nd - 1] == '0') nd--;
    digits[nd] = '\0';
    decpt = e + 1;                        /* v = 0.d1d2... x 10^decpt */
    if (v < 0) out[k++] = '-';
    if (decpt > -4 && decpt <= 16) {      /* Python's repr: fixed notation */
        if (decpt <= 0) {
            out[k++] = '0';
            out[k++] = '.';
            for (i = 0; i < -decpt; i++) out[k++] = '0';
            for (i = 0; i < nd; i++) out[k++] = digits[i];
        } else if (nd <= decpt) {
            for (i = 0; i < nd; i++) out[k++] = digits[i];
            for (; i < decpt; i++) out[k++] = '0';
            out[k++] = '.';
            out[k++] = '0';
        } else {
            for (i = 0; i < decpt; i++) out[k++] = digits[i];
            out[k++] = '.';
            for (; i < nd; i++) out[k++] = digits[i];
        }
        out[k] = '\0';
    } else {                              /* d[.ddd]e+XX */
        out[k++] = digits[0];
        if (nd > 1) {
            out[k++] = '.';
            for (i = 1; i < nd; i++) out[k++] = digits[i];
        }
        snprintf(out + k, sizeof out - (size_t)k, "e%c%02d", e < 0 ? '-' : '+', e < 0 ? -e : e);
    }
    return snprintf(buf, size, "%s", out);
}

#endif
