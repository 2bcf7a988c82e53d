/* adob_state.c -- dobcore.fmu.state_format in C: the ADOBSTAT blob (72-byte header with the payload's SHA-256, then
 * little-endian numbers: start time, time, the exchange buffer, every parameter in table order, the kernel's state
 * image), written and read with the same checks and messages, so that a blob of either controller FMU restores in
 * the other. Layout: see fmu_src/dobcore/fmu/state_format.py. Part of adob_fmu.c's translation unit. */

static const char *const PHASE_NAMES[] = {"", "instantiated", "initialisation mode", "step complete", "terminated"};

/* the decoded contents of a blob; kernel points into the blob */
typedef struct {
    int phase;
    double start, time;
    double x[ADOB_X_SIZE];
    AdobValue v[ADOB_N_VARS]; /* the parameters (by value reference) */
    const unsigned char *kernel;
    size_t kernel_len;
} AdobBlob;

/* ---------------------------------------------------------------- writing */

typedef struct {
    unsigned char *p;
    size_t n;
} BlobOut;

static void put_u(BlobOut *o, unsigned long long x, int bytes) {
    for (int i = 0; i < bytes; ++i) o->p[o->n++] = (unsigned char)(x >> (8 * i));
}

static void put_f64(BlobOut *o, double x) {
    unsigned long long u;
    memcpy(&u, &x, 8);
    put_u(o, u, 8);
}

static size_t state_payload_size(const AdobValue *v, size_t kernel_len) {
    size_t n = 16 + 8 * ADOB_X_SIZE + 8 + kernel_len;
    for (int i = 0; i < ADOB_N_PARAMS; ++i) {
        const AdobVar *var = &ADOB_VARS[ADOB_PARAM_VRS[i]];
        n += var->type == 'B' ? 1 : var->type == 'S' ? 2 + strlen(v[ADOB_PARAM_VRS[i]].s) : 8;
    }
    return n;
}

/* the blob (malloc'd, *len bytes) of a phase, times, exchange buffer, parameters and kernel image; NULL: no memory */
static unsigned char *state_encode(int phase, double start, double time, const double *x, const AdobValue *v,
                                   const unsigned char *kernel, size_t kernel_len, size_t *len) {
    size_t payload = state_payload_size(v, kernel_len);
    BlobOut o = {malloc(ADOB_STATE_HEADER + payload), ADOB_STATE_HEADER};
    if (o.p == NULL) return NULL;
    put_f64(&o, start), put_f64(&o, time);
    for (int i = 0; i < ADOB_X_SIZE; ++i) put_f64(&o, x[i]);
    for (int i = 0; i < ADOB_N_PARAMS; ++i) {
        const AdobVar *var = &ADOB_VARS[ADOB_PARAM_VRS[i]];
        const AdobValue *val = &v[ADOB_PARAM_VRS[i]];
        if (var->type == 'R') put_f64(&o, val->r);
        else if (var->type == 'I') put_u(&o, (unsigned long long)val->i, 8);
        else if (var->type == 'B') put_u(&o, val->i ? 1 : 0, 1);
        else {
            size_t k = strlen(val->s);
            put_u(&o, k, 2);
            memcpy(o.p + o.n, val->s, k), o.n += k;
        }
    }
    put_u(&o, kernel_len, 8);
    if (kernel_len) memcpy(o.p + o.n, kernel, kernel_len), o.n += kernel_len;
    BlobOut h = {o.p, 0};
    memcpy(h.p, ADOB_STATE_MAGIC, 8), h.n = 8;
    put_u(&h, ADOB_STATE_VERSION, 2), put_u(&h, (unsigned)phase, 1), put_u(&h, kernel_len ? 1 : 0, 1);
    put_u(&h, 0, 4), put_u(&h, payload, 8);
    memcpy(h.p + 24, ADOB_STATE_LAYOUT, 16);
    adob_sha256(o.p + ADOB_STATE_HEADER, payload, h.p + 40);
    *len = o.n;
    return o.p;
}

/* ---------------------------------------------------------------- reading */

typedef struct {
    const unsigned char *p;
    size_t n, pos;
    char *err;
    size_t err_n;
} BlobIn;

static unsigned long long blob_u(const unsigned char *p, int bytes) {
    unsigned long long x = 0;
    for (int i = bytes - 1; i >= 0; --i) x = (x << 8) | p[i];
    return x;
}

/* bounds-checked take of k bytes (state_format._Reader.take); NULL with the message */
static const unsigned char *blob_take(BlobIn *r, unsigned long long k, const char *what) {
    if (k > r->n - r->pos) {
        snprintf(r->err, r->err_n, "state blob ends inside %s: %llu bytes needed at offset %zu, %zu left", what, k,
                 r->pos, r->n - r->pos);
        return NULL;
    }
    const unsigned char *p = r->p + r->pos;
    r->pos += (size_t)k;
    return p;
}

static int blob_f64(BlobIn *r, const char *what, double *x) {
    const unsigned char *p = blob_take(r, 8, what);
    if (p == NULL) return -1;
    unsigned long long u = blob_u(p, 8);
    memcpy(x, &u, 8);
    return 0;
}

static int blob_header(const unsigned char *d, size_t len, int *phase, int *flags, char *err, size_t n) {
    if (len < ADOB_STATE_HEADER) {
        snprintf(err, n, "state blob of %zu bytes is shorter than the %d-byte header", len, ADOB_STATE_HEADER);
        return -1;
    }
    unsigned version = (unsigned)blob_u(d + 8, 2), reserved = (unsigned)blob_u(d + 12, 4);
    unsigned long long length = blob_u(d + 16, 8);
    *phase = d[10], *flags = d[11];
    unsigned char digest[32];
    if (memcmp(d, ADOB_STATE_MAGIC, 8) != 0)
        snprintf(err, n, "not an AttractorDOB state: magic is not b'%s'", ADOB_STATE_MAGIC);
    else if (version != ADOB_STATE_VERSION)
        snprintf(err, n, "state format version %u is not supported: this FMU reads version %d", version,
                 ADOB_STATE_VERSION);
    else if (*phase < 1 || *phase > 4)
        snprintf(err, n, "phase %d is not one of [1, 2, 3, 4]", *phase);
    else if ((*flags & ~1) || reserved)
        snprintf(err, n, "unknown flags 0x%x / reserved 0x%x (expected 0)", (unsigned)*flags, reserved);
    else if (length != len - ADOB_STATE_HEADER || length > ADOB_STATE_MAX_PAYLOAD)
        snprintf(err, n, "payload length %llu does not match the blob's %zu bytes after the header (at most %llu)",
                 length, len - ADOB_STATE_HEADER, ADOB_STATE_MAX_PAYLOAD);
    else if (memcmp(d + 24, ADOB_STATE_LAYOUT, 16) != 0)
        snprintf(err, n, "the state was saved by a controller FMU with another variable table or exchange layout "
                 "(another version of the FMU)");
    else if (adob_sha256(d + ADOB_STATE_HEADER, len - ADOB_STATE_HEADER, digest), memcmp(digest, d + 40, 32) != 0)
        snprintf(err, n, "state blob checksum mismatch: the blob is damaged");
    else
        return 0;
    return -1;
}

/* one parameter (state_format._parameter), checked with check_value */
static int state_parameter(BlobIn *r, const AdobVar *var, AdobValue *val) {
    char what[64], msg[480];
    snprintf(what, sizeof what, "parameter %s", var->name);
    const unsigned char *p;
    int bad = 0;
    if (var->type == 'R') {
        if (blob_f64(r, what, &val->r)) return -1;
        bad = check_number(var, val->r, 0, msg, sizeof msg);
    } else if (var->type == 'I') {
        if ((p = blob_take(r, 8, what)) == NULL) return -1;
        val->i = (long long)blob_u(p, 8);
        bad = check_number(var, 0.0, val->i, msg, sizeof msg);
    } else if (var->type == 'B') {
        if ((p = blob_take(r, 1, what)) == NULL) return -1;
        if (*p > 1) {
            snprintf(r->err, r->err_n, "%s: Boolean byte %u is neither 0 nor 1", what, (unsigned)*p);
            return -1;
        }
        val->i = *p;
    } else {
        if ((p = blob_take(r, 2, what)) == NULL) return -1;
        size_t k = (size_t)blob_u(p, 2);
        if (k > ADOB_STATE_MAX_STRING) {
            snprintf(r->err, r->err_n, "%s: string of %zu bytes is longer than %d", what, k, ADOB_STATE_MAX_STRING);
            return -1;
        }
        if ((p = blob_take(r, k, what)) == NULL) return -1;
        const char *why = adob_utf8_problem(p, k);
        if (why != NULL) {
            snprintf(r->err, r->err_n, "%s: not UTF-8 (%s)", what, why);
            return -1;
        }
        if (memchr(p, 0, k) != NULL) {
            char allowed[64];
            snprintf(allowed, sizeof allowed, "a string of at most %d bytes without NUL", ADOB_STRING_MAX);
            err_str(msg, sizeof msg, var->name, "", allowed);
            bad = -1;
        } else {
            memcpy(val->s, p, k), val->s[k] = '\0';
        }
    }
    if (bad) snprintf(r->err, r->err_n, "state blob: %s", msg);
    return bad;
}

/* the name of exchange slot i (the variable whose slot it is) */
static const char *slot_name(int i) {
    for (int vr = 0; vr < ADOB_N_VARS; ++vr)
        if (ADOB_VARS[vr].slot == i) return ADOB_VARS[vr].name;
    return "?";
}

static int state_numbers(BlobIn *r, AdobBlob *b) {
    char msg[480], rep[48];
    if (blob_f64(r, "the times", &b->start) || blob_f64(r, "the times", &b->time)) return -1;
    const char *names[2] = {"start time", "time"};
    double times[2] = {b->start, b->time};
    for (int i = 0; i < 2; ++i) {
        if (isfinite(times[i])) continue;
        py_repr_double(times[i], rep, sizeof rep);
        snprintf(r->err, r->err_n, "%s = %s in the state blob is not a finite number", names[i], rep);
        return -1;
    }
    if (blob_take(r, 8 * ADOB_X_SIZE, "the exchange buffer") == NULL) return -1;
    for (int i = 0; i < ADOB_X_SIZE; ++i) {
        unsigned long long u = blob_u(r->p + r->pos - 8 * ADOB_X_SIZE + 8 * i, 8);
        memcpy(&b->x[i], &u, 8);
    }
    for (int i = 0; i < ADOB_X_SIZE; ++i) {
        if (isfinite(b->x[i])) continue;
        py_repr_double(b->x[i], rep, sizeof rep);
        snprintf(r->err, r->err_n, "%s = %s in the state blob is not a finite number", slot_name(i), rep);
        return -1;
    }
    for (int vr = 0; vr < ADOB_N_VARS; ++vr) {
        const AdobVar *var = &ADOB_VARS[vr];
        if (var->slot >= 0 && var->slot < ADOB_X_INPUTS && check_number(var, b->x[var->slot], 0, msg, sizeof msg)) {
            snprintf(r->err, r->err_n, "state blob: %s", msg);
            return -1;
        }
    }
    return 0;
}

/* state_format.decode: every check but the kernel image's own (adob_state_read does those); 0 or -1 with the
 * message */
static int state_decode(const unsigned char *d, size_t len, AdobBlob *b, char *err, size_t n) {
    int flags;
    memset(b, 0, sizeof *b);
    if (blob_header(d, len, &b->phase, &flags, err, n)) return -1;
    BlobIn r = {d, len, ADOB_STATE_HEADER, err, n};
    if (state_numbers(&r, b)) return -1;
    for (int i = 0; i < ADOB_N_PARAMS; ++i)
        if (state_parameter(&r, &ADOB_VARS[ADOB_PARAM_VRS[i]], &b->v[ADOB_PARAM_VRS[i]])) return -1;
    const unsigned char *p = blob_take(&r, 8, "the kernel image length");
    if (p == NULL) return -1;
    unsigned long long k = blob_u(p, 8);
    if ((b->kernel = blob_take(&r, k, "the kernel image")) == NULL) return -1;
    b->kernel_len = (size_t)k;
    if (r.pos != len) {
        snprintf(err, n, "%zu unexpected bytes after the kernel image", len - r.pos);
        return -1;
    }
    if (((flags & 1) != 0) != (k != 0)) {
        snprintf(err, n, "flags and kernel image disagree (a controller flagged but no image, or the reverse)");
        return -1;
    }
    if ((k != 0) != (b->phase == 3 || b->phase == 4)) {
        snprintf(err, n, "phase %s with%s a kernel image (there is one exactly after initialisation)",
                 PHASE_NAMES[b->phase], k ? "" : "out");
        return -1;
    }
    return 0;
}
