/* adob_gate.c -- the FMI 2.0 Co-Simulation entry points of both controller FMUs, written once (see adob_gate.h).
 *
 * Included at the end of a backend's translation unit, after its table ADOB_BACKEND; only the fmi2* functions
 * have external linkage. Per-function masks: each entry point names the FMI states it is allowed in (as the
 * standard's state machine, FMI 2.0 section 4.2.4). Log categories: warnings and errors always reach the host's
 * logger; with logging on, logEvents (one-time information) unless a category list leaves it out; logSteps
 * (per-step tracing) only when a host names it in fmi2SetDebugLogging; logAll = every category but logSteps. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define ADOB_GATE_MAGIC 0xAD0B6A7Eu

static const char *adob_mode_name(int mode) {
    switch (mode) {
    case S_INSTANTIATED: return "the instantiated state";
    case S_INIT: return "initialization mode";
    case S_STEP_COMPLETE: return "the step-complete state";
    case S_STEP_FAILED: return "the step-failed state";
    case S_TERMINATED: return "the terminated state";
    case S_ERROR: return "the error state (call fmi2Reset or fmi2SetFMUstate)";
    default: return "the fatal state (only fmi2FreeInstance is allowed)";
    }
}

/* ---------------------------------------------------------------- logging */

/* whether a message of this status and category reaches the host */
static int adob_delivered(const AdobGate *g, fmi2Status status, const char *category) {
    if (status >= fmi2Warning) return 1;
    if (!g->logging_on) return 0;
    if (category != NULL && strcmp(category, "logSteps") == 0) return (g->log_mask & LOG_STEPS) != 0;
    return (g->log_mask & LOG_EVENTS) != 0;
}

/* the category the host sees: the status categories for warnings and worse, else logSteps or logEvents */
static const char *adob_category(fmi2Status status, const char *category) {
    static const char *const by_status[] = {"logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                            "logStatusFatal"};
    if (status >= fmi2Warning && status <= fmi2Fatal) return by_status[status];
    return category != NULL && strcmp(category, "logSteps") == 0 ? "logSteps" : "logEvents";
}

/* a message kept while the backend holds a lock */
typedef struct AdobDeferred {
    fmi2Status status;
    const char *category; /* a static string of adob_category */
    struct AdobDeferred *next;
    char msg[]; /* flexible array member */
} AdobDeferred;

static void adob_deliver(AdobGate *g, fmi2Status status, const char *category, const char *msg);

/* keep msg for adob_gate_flush; 0, or -1 when out of memory (then it is delivered at once) */
static int adob_defer(AdobGate *g, fmi2Status status, const char *category, const char *msg) {
    size_t n = strlen(msg);
    AdobDeferred *d = malloc(sizeof *d + n + 1), **tail = &g->deferred;
    if (d == NULL) return -1;
    d->status = status, d->category = adob_category(status, category), d->next = NULL;
    memcpy(d->msg, msg, n + 1);
    while (*tail != NULL) tail = &(*tail)->next;
    *tail = d;
    return 0;
}

static void adob_gate_flush(AdobGate *g) {
    while (g != NULL && g->defer == 0 && g->deferred != NULL) {
        AdobDeferred *d = g->deferred;
        g->deferred = d->next;
        adob_deliver(g, d->status, d->category, d->msg);
        free(d);
    }
}

/* to the host's logger (stderr without one), '%' doubled: the logger takes a printf format */
static void adob_gate_log(AdobGate *g, fmi2Status status, const char *category, const char *msg) {
    if (g == NULL) return;
    if (status >= fmi2Error) g->call_error = 1;
    if (!adob_delivered(g, status, category)) return;
    if (g->defer > 0 && adob_defer(g, status, category, msg) == 0) return;
    adob_deliver(g, status, category, msg);
}

static void adob_deliver(AdobGate *g, fmi2Status status, const char *category, const char *msg) {
    char safe[2 * ADOB_MSG];
    size_t j = 0;
    for (size_t i = 0; msg[i] != '\0' && j + 2 < sizeof safe; ++i) {
        if (msg[i] == '%') safe[j++] = '%';
        safe[j++] = msg[i];
    }
    safe[j] = '\0';
    if (g->cb.logger == NULL) {
        fprintf(stderr, "[%s] %s\n", g->name ? g->name : "?", safe);
        return;
    }
    g->cb.logger(g->cb.componentEnvironment, g->name, status, adob_category(status, category), safe);
}

static fmi2Status adob_gate_error(AdobGate *g, const char *fmt, ...) {
    char msg[ADOB_MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    adob_gate_log(g, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

/* ---------------------------------------------------------------- call wrapper */

/* the host's handle, checked; logs and returns NULL when f is not allowed in the current mode */
static AdobGate *adob_enter(fmi2Component c, const char *f, int allowed) {
    AdobGate *g = (AdobGate *)c;
    if (g == NULL || g->magic != ADOB_GATE_MAGIC) return NULL;
    if (!(g->mode & allowed)) {
        adob_gate_error(g, "%s is not allowed in %s", f, adob_mode_name(g->mode));
        return NULL;
    }
    g->call_error = 0;
    return g;
}

/* what a backend call returned: fmi2Fatal makes the instance fatal; an error (returned or logged) is fmi2Error and
 * the error state when the backend's state is damaged */
static fmi2Status adob_leave(AdobGate *g, fmi2Status st) {
    if (st == fmi2Fatal) {
        g->mode = S_FATAL;
        adob_gate_error(g, "%s", ADOB_BACKEND.fatal_message);
        return fmi2Fatal;
    }
    if (g->call_error || st == fmi2Error) {
        if (ADOB_BACKEND.damaged(g)) g->mode = S_ERROR;
        return fmi2Error;
    }
    return st;
}

/* ---------------------------------------------------------------- one call at a time */

static void adob_free_gate(AdobGate *g);

/* ---------------------------------------------------------------- argument and variable checks */

static int adob_null_args(AdobGate *g, const char *f, const void *a, size_t n, const char *what) {
    if (n > 0 && a == NULL) {
        adob_gate_error(g, "%s: %s is NULL for %zu values", f, what, n);
        return 1;
    }
    return 0;
}

static const char *adob_type_name(char t) {
    switch (t) {
    case 'R': return "Real";
    case 'I': return "Integer";
    case 'B': return "Boolean";
    case 'S': return "String";
    default: return "unknown";
    }
}

/* the checks of one value reference: a variable of type t; for setters also settable in the current mode */
static int adob_check_vr(AdobGate *g, const char *f, fmi2ValueReference vr, char t, int setting) {
    if (vr >= (fmi2ValueReference)ADOB_N_VARS || ADOB_VARS[vr].type == 0) {
        adob_gate_error(g, "%s: unknown value reference %u (the variables have 0..%d)", f, (unsigned)vr,
                        ADOB_N_VARS - 1);
        return 1;
    }
    const AdobVar *v = &ADOB_VARS[vr];
    if (v->type != t) {
        adob_gate_error(g, "%s: %s (value reference %u) is a %s variable, not %s", f, v->name, (unsigned)vr,
                        adob_type_name(v->type), adob_type_name(t));
        return 1;
    }
    if (!setting) return 0;
    if (v->causality != 'i' && v->causality != 'p') {
        adob_gate_error(g, "%s: %s is an %s; only inputs and parameters can be set", f, v->name,
                        v->causality == 'o' ? "output" : "internal variable");
        return 1;
    }
    if (v->causality == 'p' && !(g->mode & (S_INSTANTIATED | S_INIT))) {
        adob_gate_error(g, "%s: parameter %s cannot be set after initialisation (it is fixed); call fmi2Reset first",
                        f, v->name);
        return 1;
    }
    return 0;
}

/* the arrays not NULL, every value reference checked */
static int adob_bad_vrs(AdobGate *g, const char *f, const fmi2ValueReference vr[], size_t nvr, const void *value,
                        char t, int setting) {
    if (adob_null_args(g, f, vr, nvr, "the value reference array") ||
        adob_null_args(g, f, value, nvr, "the value array"))
        return 1;
    for (size_t i = 0; i < nvr; ++i)
        if (adob_check_vr(g, f, vr[i], t, setting)) return 1;
    return 0;
}

/* Real inputs within the table's min/max (and finite), before any value is stored */
static int adob_bad_inputs(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    for (size_t i = 0; i < nvr; ++i) {
        const AdobVar *v = &ADOB_VARS[vr[i]];
        if (v->causality == 'i' && (!isfinite(value[i]) || value[i] < v->min || value[i] > v->max)) {
            adob_gate_error(g, "fmi2SetReal: %s = %.17g is not allowed: a finite number within [%g, %g] (the "
                            "modelDescription's min/max)", v->name, value[i], v->min, v->max);
            return 1;
        }
    }
    return 0;
}

/* shape: the well-formed byte sequences of RFC 3629 (table 3-7 of Unicode), one condition a row */
static size_t adob_utf8_seq(const unsigned char *s) {
    unsigned c = s[0];
    if (c < 0x80) return 1;
    size_t n;
    unsigned lo = 0x80, hi = 0xBF; /* allowed range of the second byte */
    if (c >= 0xC2 && c <= 0xDF) n = 2;
    else if (c >= 0xE0 && c <= 0xEF) { n = 3; if (c == 0xE0) lo = 0xA0; if (c == 0xED) hi = 0x9F; }
    else if (c >= 0xF0 && c <= 0xF4) { n = 4; if (c == 0xF0) lo = 0x90; if (c == 0xF4) hi = 0x8F; }
    else return 0;
    if (s[1] < lo || s[1] > hi) return 0;
    for (size_t j = 2; j < n; ++j)
        if ((s[j] & 0xC0) != 0x80) return 0;
    return n;
}

static const char *adob_utf8_problem(const unsigned char *s, size_t k) {
    for (size_t i = 0; i < k;) {
        unsigned c = s[i];
        size_t m = c < 0x80 ? 1 : c >= 0xC2 && c <= 0xDF ? 2 : c >= 0xE0 && c <= 0xEF ? 3
                 : c >= 0xF0 && c <= 0xF4 ? 4 : 0;
        if (m == 0) return "invalid start byte";
        if (i + m > k) return "unexpected end of data";
        unsigned char seq[4] = {0, 0, 0, 0};
        memcpy(seq, s + i, m);
        if (adob_utf8_seq(seq) != m) return "invalid continuation byte";
        i += m;
    }
    return NULL;
}

/* a String parameter with allowed words (ADOB_WORDS of the generated table): s is one of them, byte for byte
 * (no case folding, no trimming); a value too long for any is left to the backend's length check. 0, or 1 logged */
static int adob_bad_word(AdobGate *g, fmi2ValueReference vr, const char *s, size_t k) {
#ifdef ADOB_HAS_WORDS
    const char *const *words = ADOB_WORDS[vr];
    if (words == NULL || k > ADOB_STRING_MAX) return 0;
    char allowed[512] = "";
    for (int i = 0; words[i] != NULL; ++i) {
        if (strcmp(s, words[i]) == 0) return 0;
        size_t len = strlen(allowed);
        snprintf(allowed + len, sizeof allowed - len, "%s%s", i ? ", " : "", words[i]);
    }
    adob_gate_error(g, "fmi2SetString: %s = '%s' is not allowed: one of %s", ADOB_VARS[vr].name, s, allowed);
    return 1;
#else
    (void)g, (void)vr, (void)s, (void)k;
    return 0;
#endif
}

/* strings: not NULL, at most 64 KiB, well-formed UTF-8, one of the allowed words (the backend applies its own,
 * tighter limits) */
static int adob_bad_strings(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    for (size_t i = 0; i < nvr; ++i) {
        const char *name = ADOB_VARS[vr[i]].name;
        if (value[i] == NULL) return adob_gate_error(g, "fmi2SetString: the value of %s is NULL", name), 1;
        size_t k = strlen(value[i]);
        if (k > 65536) return adob_gate_error(g, "fmi2SetString: the value of %s is longer than 65536 bytes", name), 1;
        if (adob_utf8_problem((const unsigned char *)value[i], k) != NULL)
            return adob_gate_error(g, "fmi2SetString: the value of %s is not valid UTF-8", name), 1;
        if (adob_bad_word(g, vr[i], value[i], k)) return 1;
    }
    return 0;
}

/* ---------------------------------------------------------------- life cycle */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* fmi2Instantiate's own arguments; 0 when usable, else logs through tmp */
/* shape: a flat list of independent argument checks, each with its own message */
static int adob_check_instantiate(AdobGate *tmp, fmi2String name, fmi2Type type, fmi2String guid,
                                  const fmi2CallbackFunctions *functions) {
    if (functions == NULL || functions->logger == NULL) {
        fprintf(stderr, "[%s] attractor-dob: fmi2Instantiate: the callback functions (and their logger) must not be "
                "NULL\n", tmp->name);
        return -1;
    }
    if (name == NULL || name[0] == '\0') {
        adob_gate_error(tmp, "fmi2Instantiate: instanceName must be a non-empty string");
        return -1;
    }
    if (type != fmi2CoSimulation) {
        adob_gate_error(tmp, "fmi2Instantiate: fmuType %d is not supported: this FMU is Co-Simulation only (fmuType "
                        "fmi2CoSimulation = %d)", (int)type, (int)fmi2CoSimulation);
        return -1;
    }
    if (ADOB_GUID[0] != '\0' && (guid == NULL || strcmp(guid, ADOB_GUID) != 0)) {
        adob_gate_error(tmp, "fmi2Instantiate: GUID %s does not match this FMU's %s (modelDescription and binary "
                        "differ)", guid ? guid : "(null)", ADOB_GUID);
        return -1;
    }
    return 0;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    AdobGate tmp;
    memset(&tmp, 0, sizeof tmp);
    if (functions != NULL) tmp.cb = *functions;
    tmp.name = (char *)(instanceName && instanceName[0] ? instanceName : "?");
    tmp.logging_on = loggingOn ? 1 : 0;
    tmp.log_mask = LOG_DEFAULT;
    if (adob_check_instantiate(&tmp, instanceName, fmuType, fmuGUID, functions) != 0) return NULL;
    AdobGate *g = calloc(1, sizeof *g);
    char *name = g ? malloc(strlen(instanceName) + 1) : NULL;
    if (g == NULL || name == NULL) {
        free(g);
        adob_gate_error(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(name, instanceName);
    *g = tmp;
    g->name = name;
    g->mode = S_INSTANTIATED;
    if (ADOB_BACKEND.instantiate(g, fmuResourceLocation, visible) != 0) {
        free(g->name);
        free(g);
        return NULL;
    }
    g->magic = ADOB_GATE_MAGIC;
    return g;
}

/* free g now or, while a call on it runs (its logger freed it), when that call returns */
void fmi2FreeInstance(fmi2Component c) {
    AdobGate *g = (AdobGate *)c;
    if (g == NULL || g->magic != ADOB_GATE_MAGIC) return;
    if (__atomic_exchange_n(&g->busy, 1, __ATOMIC_ACQUIRE) != 0) {
        g->free_pending = 1;
        return;
    }
    adob_free_gate(g);
}

static void adob_free_gate(AdobGate *g) {
    g->magic = 0;
    while (g->states != NULL) {
        AdobStateHandle *h = g->states;
        g->states = h->next;
        ADOB_BACKEND.free_state(h->payload);
        free(h);
    }
    ADOB_BACKEND.free_instance(g);
    g->defer = 0;
    while (g->deferred != NULL) {
        AdobDeferred *d = g->deferred;
        g->deferred = d->next;
        free(d);
    }
    free(g->name);
    free(g);
}

/* the category bits of one name; 0: not a category of this FMU */
static unsigned adob_category_bits(const char *name) {
    static const struct { const char *name; unsigned bits; } known[] = {
        {"logEvents", LOG_EVENTS}, {"logSteps", LOG_STEPS}, {"logAll", LOG_DEFAULT},
        {"logStatusWarning", LOG_STATUS}, {"logStatusDiscard", LOG_STATUS}, {"logStatusError", LOG_STATUS},
        {"logStatusFatal", LOG_STATUS}};
    for (size_t k = 0; name != NULL && k < sizeof known / sizeof known[0]; ++k)
        if (strcmp(name, known[k].name) == 0) return known[k].bits;
    return 0;
}

static fmi2Status gate_SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    AdobGate *g = adob_enter(c, "fmi2SetDebugLogging", S_ALIVE | S_FATAL);
    if (g == NULL) return fmi2Error;
    if (adob_null_args(g, "fmi2SetDebugLogging", categories, nCategories, "categories")) return fmi2Error;
    unsigned mask = nCategories == 0 ? LOG_DEFAULT : 0;
    for (size_t i = 0; i < nCategories; ++i) {
        unsigned bits = adob_category_bits(categories[i]);
        if (bits == 0)
            return adob_gate_error(g, "fmi2SetDebugLogging: unknown log category \"%s\"; allowed: logEvents, logSteps, "
                                   "logAll, logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal",
                                   categories[i] ? categories[i] : "(null)");
        mask |= bits;
    }
    g->logging_on = loggingOn ? 1 : 0;
    g->log_mask = mask;
    return fmi2OK;
}

static fmi2Status gate_SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    AdobGate *g = adob_enter(c, "fmi2SetupExperiment", S_INSTANTIATED);
    if (g == NULL) return fmi2Error;
    return adob_leave(g, ADOB_BACKEND.setup_experiment(g, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                                       stopTime));
}

/* a call that takes only the instance, allowed in the states `allowed`, that moves to `next` on success */
static fmi2Status adob_transition(fmi2Component c, const char *f, int allowed, fmi2Status (*call)(AdobGate *),
                                  int next) {
    AdobGate *g = adob_enter(c, f, allowed);
    if (g == NULL) return fmi2Error;
    fmi2Status st = adob_leave(g, call(g));
    if (st <= fmi2Warning) g->mode = next;
    return st;
}

static fmi2Status gate_EnterInitializationMode(fmi2Component c) {
    return adob_transition(c, "fmi2EnterInitializationMode", S_INSTANTIATED, ADOB_BACKEND.enter_init, S_INIT);
}

static fmi2Status gate_ExitInitializationMode(fmi2Component c) {
    fmi2Status st = adob_transition(c, "fmi2ExitInitializationMode", S_INIT, ADOB_BACKEND.exit_init,
                                    S_STEP_COMPLETE);
    if (st <= fmi2Warning)
        adob_gate_log((AdobGate *)c, fmi2OK, "logEvents", "fmi2ExitInitializationMode: initialised; the parameters "
                      "are fixed until fmi2Reset");
    return st;
}

static fmi2Status gate_Terminate(fmi2Component c) {
    return adob_transition(c, "fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED, ADOB_BACKEND.terminate,
                           S_TERMINATED);
}

static fmi2Status gate_Reset(fmi2Component c) {
    return adob_transition(c, "fmi2Reset", S_ALIVE, ADOB_BACKEND.reset, S_INSTANTIATED);
}

/* ---------------------------------------------------------------- values */

#define ADOB_GETTER(T, t, f, call)                                                                              \
    static fmi2Status gate_##f(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {         \
        AdobGate *g = adob_enter(c, "fmi2" #f, S_ALIVE);                                                        \
        if (g == NULL || adob_bad_vrs(g, "fmi2" #f, vr, nvr, value, t, 0)) return fmi2Error;                   \
        return adob_leave(g, ADOB_BACKEND.call(g, vr, nvr, value));                                             \
    }
ADOB_GETTER(fmi2Real, 'R', GetReal, get_real)
ADOB_GETTER(fmi2Integer, 'I', GetInteger, get_integer)
ADOB_GETTER(fmi2Boolean, 'B', GetBoolean, get_boolean)
ADOB_GETTER(fmi2String, 'S', GetString, get_string)

/* the setters' common part: the instance when vr and value pass every check of type t, else NULL (logged) */
static AdobGate *adob_setter(fmi2Component c, const char *f, const fmi2ValueReference vr[], size_t nvr,
                             const void *value, char t) {
    AdobGate *g = adob_enter(c, f, S_SETTABLE);
    if (g == NULL || adob_bad_vrs(g, f, vr, nvr, value, t, 1)) return NULL;
    return g;
}

static fmi2Status gate_SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    AdobGate *g = adob_setter(c, "fmi2SetReal", vr, nvr, value, 'R');
    if (g == NULL || adob_bad_inputs(g, vr, nvr, value)) return fmi2Error;
    return adob_leave(g, ADOB_BACKEND.set_real(g, vr, nvr, value));
}

static fmi2Status gate_SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                  const fmi2Integer value[]) {
    AdobGate *g = adob_setter(c, "fmi2SetInteger", vr, nvr, value, 'I');
    if (g == NULL) return fmi2Error;
    return adob_leave(g, ADOB_BACKEND.set_integer(g, vr, nvr, value));
}

static fmi2Status gate_SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                  const fmi2Boolean value[]) {
    AdobGate *g = adob_setter(c, "fmi2SetBoolean", vr, nvr, value, 'B');
    if (g == NULL) return fmi2Error;
    return adob_leave(g, ADOB_BACKEND.set_boolean(g, vr, nvr, value));
}

static fmi2Status gate_SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    AdobGate *g = adob_setter(c, "fmi2SetString", vr, nvr, value, 'S');
    if (g == NULL || adob_bad_strings(g, vr, nvr, value)) return fmi2Error;
    return adob_leave(g, ADOB_BACKEND.set_string(g, vr, nvr, value));
}

/* ---------------------------------------------------------------- FMU states */

/* the handle h, when this instance handed it out and has not freed it (found by address: nothing is read from a
 * handle that is not in the registry); else NULL, logged */
static AdobStateHandle *adob_state_of(AdobGate *g, const char *f, fmi2FMUstate s) {
    for (AdobStateHandle *h = g->states; h != NULL && s != NULL; h = h->next)
        if ((void *)h == s) return h;
    adob_gate_error(g, "%s: %s is not an FMU state of this FMU (or was freed)", f, s ? "the state" : "NULL");
    return NULL;
}

/* a new handle around payload, registered; NULL (payload freed, logged) when out of memory */
static AdobStateHandle *adob_new_handle(AdobGate *g, const char *f, void *payload) {
    AdobStateHandle *h = calloc(1, sizeof *h);
    if (h == NULL) {
        ADOB_BACKEND.free_state(payload);
        adob_gate_error(g, "%s: out of memory", f);
        return NULL;
    }
    h->payload = payload;
    h->next = g->states;
    g->states = h;
    return h;
}

static fmi2Status gate_GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    AdobGate *g = adob_enter(c, "fmi2GetFMUstate", S_STATEFUL);
    if (g == NULL) return fmi2Error;
    if (s == NULL) return adob_gate_error(g, "fmi2GetFMUstate: NULL state pointer");
    AdobStateHandle *old = NULL;
    if (*s != NULL && (old = adob_state_of(g, "fmi2GetFMUstate", *s)) == NULL) return fmi2Error;
    void *payload = NULL;
    fmi2Status st = adob_leave(g, ADOB_BACKEND.get_state(g, &payload));
    if (st > fmi2Warning) return st;
    if (old != NULL) {
        ADOB_BACKEND.free_state(old->payload);
        old->payload = payload;
        return st;
    }
    AdobStateHandle *h = adob_new_handle(g, "fmi2GetFMUstate", payload);
    if (h == NULL) return fmi2Error;
    *s = h;
    return st;
}

static fmi2Status gate_SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    AdobGate *g = adob_enter(c, "fmi2SetFMUstate", S_STATEFUL | S_ERROR);
    if (g == NULL) return fmi2Error;
    AdobStateHandle *h = adob_state_of(g, "fmi2SetFMUstate", s);
    if (h == NULL) return fmi2Error;
    int mode = 0;
    fmi2Status st = adob_leave(g, ADOB_BACKEND.set_state(g, h->payload, &mode));
    if (st <= fmi2Warning) g->mode = mode != 0 ? mode : g->mode == S_ERROR ? S_STEP_COMPLETE : g->mode;
    return st;
}

static fmi2Status gate_FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    AdobGate *g = adob_enter(c, "fmi2FreeFMUstate", S_ALIVE);
    if (g == NULL) return fmi2Error;
    if (s == NULL || *s == NULL) return fmi2OK;
    if (adob_state_of(g, "fmi2FreeFMUstate", *s) == NULL) return fmi2Error;
    for (AdobStateHandle **pp = &g->states; *pp != NULL; pp = &(*pp)->next) {
        if ((void *)*pp != *s) continue;
        AdobStateHandle *h = *pp;
        *pp = h->next;
        ADOB_BACKEND.free_state(h->payload);
        free(h);
        break;
    }
    *s = NULL;
    return fmi2OK;
}

static fmi2Status gate_SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    AdobGate *g = adob_enter(c, "fmi2SerializedFMUstateSize", S_ALIVE);
    if (g == NULL) return fmi2Error;
    AdobStateHandle *h = adob_state_of(g, "fmi2SerializedFMUstateSize", s);
    if (h == NULL) return fmi2Error;
    if (size == NULL) return adob_gate_error(g, "fmi2SerializedFMUstateSize: NULL size pointer");
    const unsigned char *p;
    size_t len;
    if (ADOB_BACKEND.state_bytes(g, "fmi2SerializedFMUstateSize", h->payload, &p, &len) != 0) return fmi2Error;
    *size = len;
    return fmi2OK;
}

static fmi2Status gate_SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    AdobGate *g = adob_enter(c, "fmi2SerializeFMUstate", S_ALIVE);
    if (g == NULL) return fmi2Error;
    AdobStateHandle *h = adob_state_of(g, "fmi2SerializeFMUstate", s);
    if (h == NULL) return fmi2Error;
    if (bytes == NULL) return adob_gate_error(g, "fmi2SerializeFMUstate: NULL buffer");
    const unsigned char *p;
    size_t len;
    if (ADOB_BACKEND.state_bytes(g, "fmi2SerializeFMUstate", h->payload, &p, &len) != 0) return fmi2Error;
    if (len > size)
        return adob_gate_error(g, "fmi2SerializeFMUstate: buffer of %zu bytes is too small: %zu bytes are needed",
                               size, len);
    memcpy(bytes, p, len);
    return fmi2OK;
}

/* a state blob's start time and time (two f64 LE after the header) bounded as fmi2SetupExperiment's start time and
 * the communication points are (|t| <= ADOB_MAX_TIME, finite); other blobs are left to the backend. 0, or 1 logged */
static int adob_bad_state_times(AdobGate *g, const unsigned char *p, size_t size) {
#if defined(ADOB_MAX_TIME) && defined(ADOB_STATE_HEADER) && defined(ADOB_STATE_MAGIC)
    static const char *const what[] = {"start time", "time"};
    if (size < ADOB_STATE_HEADER + 16 || memcmp(p, ADOB_STATE_MAGIC, 8) != 0) return 0;
    for (int k = 0; k < 2; ++k) {
        unsigned long long u = 0;
        double t;
        for (int i = 7; i >= 0; --i) u = (u << 8) | p[ADOB_STATE_HEADER + 8 * k + i];
        memcpy(&t, &u, sizeof t);
        if (!(isfinite(t) && fabs(t) <= ADOB_MAX_TIME)) {
            adob_gate_error(g, "fmi2DeSerializeFMUstate: the state's %s %.17g s is not allowed: a finite time with "
                            "|t| <= %g s", what[k], t, ADOB_MAX_TIME);
            return 1;
        }
    }
#else
    (void)g, (void)p, (void)size;
#endif
    return 0;
}

static fmi2Status gate_DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    AdobGate *g = adob_enter(c, "fmi2DeSerializeFMUstate", S_ALIVE);
    if (g == NULL) return fmi2Error;
    if (bytes == NULL || s == NULL) return adob_gate_error(g, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
    void *payload = NULL;
    if (adob_bad_state_times(g, (const unsigned char *)bytes, size)) return fmi2Error;
    if (ADOB_BACKEND.deserialize(g, (const unsigned char *)bytes, size, &payload) != fmi2OK) return fmi2Error;
    AdobStateHandle *h = adob_new_handle(g, "fmi2DeSerializeFMUstate", payload);
    if (h == NULL) return fmi2Error;
    *s = h;
    return fmi2OK;
}

/* ---------------------------------------------------------------- stepping and what the FMU does not provide */

static fmi2Status gate_DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    AdobGate *g = adob_enter(c, "fmi2DoStep", S_STEP_COMPLETE);
    if (g == NULL) return fmi2Error;
    fmi2Status st = adob_leave(g, ADOB_BACKEND.do_step(g, currentCommunicationPoint, communicationStepSize,
                                                       noSetFMUStatePriorToCurrentPoint));
    if (st <= fmi2Warning && g->logging_on && (g->log_mask & LOG_STEPS)) {
        char msg[160];
        snprintf(msg, sizeof msg, "fmi2DoStep: t = %.17g s, h = %.17g s", currentCommunicationPoint,
                 communicationStepSize);
        adob_gate_log(g, fmi2OK, "logSteps", msg);
    }
    return st;
}

static fmi2Status adob_not_provided(fmi2Component c, const char *f, const char *why) {
    AdobGate *g = adob_enter(c, f, S_ALIVE);
    if (g != NULL) adob_gate_error(g, "%s is not provided by this FMU (%s)", f, why);
    return fmi2Error;
}

static fmi2Status gate_CancelStep(fmi2Component c) {
    return adob_not_provided(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

static fmi2Status gate_GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return adob_not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

static fmi2Status gate_SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return adob_not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

static fmi2Status gate_GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return adob_not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

/* fmi2GetStatus & co: FMI 2.0 defines fmi2LastSuccessfulTime (Real) and fmi2Terminated (Boolean) outside a pending
 * step, and those are answered; the other kinds exist only after fmi2DoStep returned fmi2Pending, which this FMU
 * never does: fmi2Error with the reason. The instance, or NULL (logged). */
static AdobGate *adob_status_kind(fmi2Component c, const char *f, fmi2StatusKind s, int answered, const void *value) {
    AdobGate *g = adob_enter(c, f, S_ALIVE);
    if (g == NULL) return NULL;
    if (value == NULL) return adob_gate_error(g, "%s: NULL value pointer", f), NULL;
    if ((int)s != answered || answered < 0) {
        adob_gate_error(g, "%s: status kind %d is not available (only %s, and fmi2DoStep never returns fmi2Pending)",
                        f, (int)s, answered < 0 ? "fmi2LastSuccessfulTime via fmi2GetRealStatus and fmi2Terminated "
                        "via fmi2GetBooleanStatus" : answered == fmi2LastSuccessfulTime ? "fmi2LastSuccessfulTime" :
                        "fmi2Terminated");
        return NULL;
    }
    return g;
}

static fmi2Status gate_GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    adob_status_kind(c, "fmi2GetStatus", s, -1, value);
    return fmi2Error;
}

static fmi2Status gate_GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    AdobGate *g = adob_status_kind(c, "fmi2GetRealStatus", s, fmi2LastSuccessfulTime, value);
    if (g == NULL) return fmi2Error;
    return adob_leave(g, ADOB_BACKEND.last_time(g, value));
}

static fmi2Status gate_GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    adob_status_kind(c, "fmi2GetIntegerStatus", s, -1, value);
    return fmi2Error;
}

static fmi2Status gate_GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    AdobGate *g = adob_status_kind(c, "fmi2GetBooleanStatus", s, fmi2Terminated, value);
    if (g == NULL) return fmi2Error;
    *value = fmi2False;
    return fmi2OK;
}

static fmi2Status gate_GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    adob_status_kind(c, "fmi2GetStringStatus", s, -1, value);
    return fmi2Error;
}

#include "adob_gate_calls.c"
