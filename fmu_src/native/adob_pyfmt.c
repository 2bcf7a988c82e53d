/* adob_pyfmt.c -- Python's repr() of a float, an int and a str in C, so that the native FMU's error messages are
 * the pythonfmu FMU's, word for word ("Ts = 0.0 is not allowed: > 0"). Python's {x:g} is C's %g. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* the shortest decimal digits of x (no sign, no trailing zeros) that read back as x, and its exponent */
static size_t shortest_digits(double x, char digits[20], int *exp10) {
    char buf[40];
    for (int prec = 1; prec <= 17; ++prec) {
        snprintf(buf, sizeof buf, "%.*e", prec - 1, fabs(x));
        if (strtod(buf, NULL) == fabs(x)) break;
    }
    size_t nd = 0;
    const char *p = buf;
    for (; *p && *p != 'e'; ++p)
        if (*p != '.') digits[nd++] = *p;
    *exp10 = atoi(p + 1);
    while (nd > 1 && digits[nd - 1] == '0') --nd;
    digits[nd] = '\0';
    return nd;
}

/* digits d (nd of them) with exponent e in fixed notation, as repr writes exponents -4..15: "0.001", "12.0" */
static size_t fixed_notation(const char *d, size_t nd, int e, char *res) {
    size_t j = 0;
    if (e < 0) {
        res[j++] = '0', res[j++] = '.';
        for (int z = 0; z < -e - 1; ++z) res[j++] = '0';
        for (size_t i = 0; i < nd; ++i) res[j++] = d[i];
        return j;
    }
    for (int i = 0; i <= e; ++i) res[j++] = (size_t)i < nd ? d[i] : '0';
    res[j++] = '.';
    if ((size_t)e + 1 >= nd) res[j++] = '0';
    for (size_t i = (size_t)e + 1; i < nd; ++i) res[j++] = d[i];
    return j;
}

/* repr(x) of a Python float: the shortest digits that read back as x; fixed notation for exponents -4..15, else
 * d.ddde+XX (at least two exponent digits), "inf", "-inf", "nan". */
static void py_repr_double(double x, char *out, size_t n) {
    if (isnan(x)) { snprintf(out, n, "nan"); return; }
    if (isinf(x)) { snprintf(out, n, x > 0 ? "inf" : "-inf"); return; }
    char digits[20], res[64];
    int e;
    size_t nd = shortest_digits(x, digits, &e), j = 0;
    if (signbit(x)) res[j++] = '-';
    if (e >= -4 && e < 16) {
        j += fixed_notation(digits, nd, e, res + j);
        res[j] = '\0';
    } else {
        res[j++] = digits[0];
        if (nd > 1) res[j++] = '.';
        for (size_t i = 1; i < nd; ++i) res[j++] = digits[i];
        snprintf(res + j, sizeof res - j, "e%c%02d", e < 0 ? '-' : '+', abs(e));
    }
    snprintf(out, n, "%s", res);
}

/* repr(s) of a Python str (UTF-8 kept as it is, as Python prints printable characters): quotes ' unless the text
 * has ' and no ", backslash and control characters escaped */
static void py_repr_str(const char *s, char *out, size_t n) {
    char q = strchr(s, '\'') && !strchr(s, '"') ? '"' : '\'';
    size_t j = 0;
    if (n < 8) { if (n) out[0] = '\0'; return; }
    out[j++] = q;
    for (const unsigned char *p = (const unsigned char *)s; *p && j + 6 < n; ++p) {
        if (*p == '\\' || *p == (unsigned char)q) out[j++] = '\\', out[j++] = (char)*p;
        else if (*p == '\n') out[j++] = '\\', out[j++] = 'n';
        else if (*p == '\r') out[j++] = '\\', out[j++] = 'r';
        else if (*p == '\t') out[j++] = '\\', out[j++] = 't';
        else if (*p < 0x20 || *p == 0x7f) j += (size_t)snprintf(out + j, n - j, "\\x%02x", *p);
        else out[j++] = (char)*p;
    }
    out[j++] = q;
    out[j] = '\0';
}
