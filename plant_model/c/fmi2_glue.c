/* FMI 2.0 glue of DoublePendulum: instance life cycle, mode checks, validation of every value set,
 * Model Exchange, Co-Simulation (fixed-step RK4) and FMU states. The equations are in model.c.
 *
 * Errors: every call that fails returns fmi2Error and logs, through the logger callback (category
 * logStatusError, whatever the debug-logging setting), a message naming the call, the variable, the
 * value and what is allowed. A rejected call changes nothing. Only a blow-up (a state outside
 * model_check_state) puts the instance into the error mode, from which fmi2Reset, fmi2SetFMUstate and
 * fmi2FreeInstance recover.
 *
 * Hosts are untrusted: an FMU-state handle is used only when this instance made it and has not freed it
 * (the instance keeps a list of its states and compares pointers: a foreign or freed handle is never read),
 * a serialized state is checked whole (size, magic, checksum, interface type, mode, every value) before it
 * is used, communication points are compared with a tolerance that does not grow with |t|, and no call
 * returns fmi2OK with a non-finite derivative or output.
 *
 * Logging (categories declared in modelDescription.xml): errors always reach the host's logger;
 * logEvents (one-time information, alias logInfo) with logging on; logSteps (one line per fmi2DoStep)
 * only when a host names it in fmi2SetDebugLogging, whose list enables exactly the categories named. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "config.h"

/* The variable table and the equations, as static data and functions of this translation unit (see config.h). */
#define DP_MODEL_IN_GLUE
#include "variables.c"
#include "model.c"

typedef enum {
    M_INSTANTIATED = 1 << 0,
    M_INIT = 1 << 1,
    M_EVENT = 1 << 2,
    M_CONTINUOUS = 1 << 3,
    M_STEP_COMPLETE = 1 << 4,
    M_TERMINATED = 1 << 5,
    M_ERROR = 1 << 6
} Mode;

#define M_ANY (M_INSTANTIATED | M_INIT | M_EVENT | M_CONTINUOUS | M_STEP_COMPLETE | M_TERMINATED | M_ERROR)
#define M_RUNNING (M_EVENT | M_CONTINUOUS | M_STEP_COMPLETE)

/* What an FMU state holds: a byte copy of this (no padding: two int32 then doubles). type is the
 * interface (fmi2ModelExchange or fmi2CoSimulation) of the instance it was taken from. */
typedef struct {
    int32_t mode;
    int32_t type;
    double time;
    ModelData md;
} Snapshot;

/* One FMU state; the handle given to the host is a pointer to it. */
typedef struct StateNode {
    struct StateNode *next;
    Snapshot s;
} StateNode;

/* Log categories, one bit each. */
enum { LOG_EVENTS = 1 << 0, LOG_STEPS = 1 << 1, LOG_WARNING = 1 << 2, LOG_DISCARD = 1 << 3, LOG_ERROR_CAT = 1 << 4,
       LOG_FATAL = 1 << 5 };
#define LOG_ALL (LOG_EVENTS | LOG_WARNING | LOG_DISCARD | LOG_ERROR_CAT | LOG_FATAL)

typedef struct {
    Snapshot s;
    fmi2Type type;
    int logging_on;
    unsigned log_mask; /* the categories enabled (with logging_on) */
    char *name;
    fmi2CallbackFunctions cb;
    StateNode *states; /* the FMU states this instance made and has not freed */
    volatile int states_busy; /* a state function runs (see lock_states) */
} Instance;

static const char SERIAL_MAGIC[8] = {'D', 'P', 'E', 'N', 'D', 'v', '2', '\0'};
/* blob: magic, uint64 payload size, the Snapshot, uint64 FNV-1a checksum of everything before it */
#define SERIAL_HEADER (sizeof(SERIAL_MAGIC) + sizeof(uint64_t))
#define SERIAL_SIZE (SERIAL_HEADER + sizeof(Snapshot) + sizeof(uint64_t))
#define MAX_SUBSTEPS 1e9
/* Largest |time| [s] accepted (start time, communication points, fmi2SetTime, a restored state): the
 * controllers' bound. */
#define MAX_TIME 1e12
#define MSG_LEN 512

static const char *mode_name(int mode) {
    switch (mode) {
    case M_INSTANTIATED: return "the instantiated state";
    case M_INIT: return "initialization mode";
    case M_EVENT: return "event mode";
    case M_CONTINUOUS: return "continuous-time mode";
    case M_STEP_COMPLETE: return "the step-complete state";
    case M_TERMINATED: return "the terminated state";
    default: return "the error state";
    }
}

/* Log through the host's logger. The message is formatted here; '%' are doubled because the logger
 * treats its message as a format string. */
static void log_message(const Instance *c, fmi2Status status, const char *category, const char *fmt, ...) {
    char buf[MSG_LEN], esc[2 * MSG_LEN];
    va_list ap;
    if (!c || !c->cb.logger) return;
    if (status == fmi2OK &&
        (!c->logging_on || !(c->log_mask & (strcmp(category, "logSteps") ? LOG_EVENTS : LOG_STEPS))))
        return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    size_t j = 0;
    for (size_t i = 0; buf[i] && j + 2 < sizeof esc; i++) {
        if (buf[i] == '%') esc[j++] = '%';
        esc[j++] = buf[i];
    }
    esc[j] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, esc);
}

#define LOG_ERROR(c, ...) (log_message((c), fmi2Error, "logStatusError", __VA_ARGS__), fmi2Error)

/* Returns nonzero (and logs) when function f is not allowed in the instance's mode. */
static int bad_mode(Instance *c, const char *f, int allowed) {
    if (c->s.mode & allowed) return 0;
    log_message(c, fmi2Error, "logStatusError", "%s is not allowed in %s", f, mode_name(c->s.mode));
    return 1;
}

#define CHECK(c, f, allowed)                                                          \
    do {                                                                              \
        if (!(c)) return fmi2Error;                                                   \
        if (bad_mode((c), (f), (allowed))) return fmi2Error;                          \
    } while (0)

static int null_args(Instance *c, const char *f, const void *a, size_t n) {
    if (n > 0 && !a) {
        log_message(c, fmi2Error, "logStatusError", "%s: NULL array for %u values", f, (unsigned)n);
        return 1;
    }
    return 0;
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* The log categories of modelDescription.xml (plant_model/variables.py LOG_CATEGORIES) and their bits. */
static const struct { const char *name; unsigned bits; } CATEGORIES[] = {
    {"logEvents", LOG_EVENTS}, {"logSteps", LOG_STEPS}, {"logAll", LOG_ALL},
    {"logStatusWarning", LOG_WARNING}, {"logStatusDiscard", LOG_DISCARD}, {"logStatusError", LOG_ERROR_CAT},
    {"logStatusFatal", LOG_FATAL}, {"logInfo", LOG_EVENTS}};
#define N_CATEGORIES (sizeof CATEGORIES / sizeof CATEGORIES[0])
#define CATEGORY_LIST "logEvents, logSteps, logAll, logStatusWarning, logStatusDiscard, logStatusError, " \
                      "logStatusFatal, logInfo"

/* Without a list, logging on enables everything but logSteps; with a list, exactly the categories named.
 * Errors and warnings reach the logger whatever is enabled. */
fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    Instance *c = (Instance *)comp;
    unsigned mask = n == 0 ? LOG_ALL : 0;
    CHECK(c, "fmi2SetDebugLogging", M_ANY);
    if (n > 0 && !cats) return LOG_ERROR(c, "fmi2SetDebugLogging: NULL category array for %u categories", (unsigned)n);
    for (size_t i = 0; i < n; i++) {
        size_t k = 0;
        while (k < N_CATEGORIES && !(cats[i] && strcmp(cats[i], CATEGORIES[k].name) == 0)) k++;
        if (k == N_CATEGORIES)
            return LOG_ERROR(c, "fmi2SetDebugLogging: unknown log category \"%.64s\"; allowed: " CATEGORY_LIST,
                             cats[i] ? cats[i] : "(null)");
        mask |= CATEGORIES[k].bits;
    }
    c->logging_on = loggingOn ? 1 : 0;
    c->log_mask = mask;
    return fmi2OK;
}

/* shape: a flat list of argument checks, one per argument, each with its own message */
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance tmp;
    (void)location;
    (void)visible;
    memset(&tmp, 0, sizeof tmp);
    if (functions) tmp.cb = *functions;
    tmp.name = (char *)(name ? name : "?");
    if (!name || !name[0]) {
        log_message(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        log_message(&tmp, fmi2Error, "logStatusError",
                    "fmi2Instantiate: GUID %s does not match this binary's %s (modelDescription and binary differ)",
                    guid ? guid : "(null)", MODEL_GUID);
        return NULL;
    }
    if (type != fmi2ModelExchange && type != fmi2CoSimulation) {
        log_message(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: fmuType %d is neither fmi2ModelExchange "
                    "(%d) nor fmi2CoSimulation (%d)", (int)type, (int)fmi2ModelExchange, (int)fmi2CoSimulation);
        return NULL;
    }
    void *(*alloc)(size_t, size_t) = tmp.cb.allocateMemory ? tmp.cb.allocateMemory : calloc;
    Instance *c = (Instance *)alloc(1, sizeof(Instance));
    char *copy = c ? (char *)alloc(strlen(name) + 1, 1) : NULL;
    if (!c || !copy) {
        log_message(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        if (c) (tmp.cb.freeMemory ? tmp.cb.freeMemory : free)(c);
        return NULL;
    }
    strcpy(copy, name);
    c->cb = tmp.cb;
    c->name = copy;
    c->type = type;
    c->logging_on = loggingOn ? 1 : 0;
    c->log_mask = LOG_ALL;
    c->s.mode = M_INSTANTIATED;
    c->s.type = (int32_t)type;
    c->s.time = 0.0;
    model_set_start_values(&c->s.md);
    return c;
}

static void release(const Instance *c, void *p) {
    if (c->cb.freeMemory) c->cb.freeMemory(p); else free(p);
}

static void *allocate(const Instance *c, size_t size) {
    return c->cb.allocateMemory ? c->cb.allocateMemory(1, size) : calloc(1, size);
}

void fmi2FreeInstance(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (!c) return;
    while (c->states) {
        StateNode *next = c->states->next;
        release(c, c->states);
        c->states = next;
    }
    release(c, c->name);
    release(c, c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *c = (Instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c, "fmi2SetupExperiment", M_INSTANTIATED);
    if (!(fabs(startTime) <= MAX_TIME))
        return LOG_ERROR(c, "fmi2SetupExperiment: startTime = %.17g s is not allowed: a finite time with |t| <= %g s",
                         startTime, MAX_TIME);
    if (stopTimeDefined && !(stopTime >= startTime))
        return LOG_ERROR(c, "fmi2SetupExperiment: stopTime = %g is not allowed: it must be >= startTime = %g",
                     stopTime, startTime);
    c->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2EnterInitializationMode", M_INSTANTIATED);
    c->s.mode = M_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    char msg[MSG_LEN];
    CHECK(c, "fmi2ExitInitializationMode", M_INIT);
    if (!model_check_parameters(&c->s.md, msg, sizeof msg))
        return LOG_ERROR(c, "fmi2ExitInitializationMode: %s", msg);
    if (!model_check_outputs(&c->s.md, c->s.md.x, msg, sizeof msg))
        return LOG_ERROR(c, "fmi2ExitInitializationMode: %s", msg);
    c->s.mode = c->type == fmi2ModelExchange ? M_EVENT : M_STEP_COMPLETE;
    log_message(c, fmi2OK, "logEvents", "initialised at t = %.17g s", c->s.time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2Terminate", M_RUNNING);
    c->s.mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2Reset", M_ANY);
    memset(&c->s, 0, sizeof c->s);
    c->s.mode = M_INSTANTIATED;
    c->s.type = (int32_t)c->type;
    model_set_start_values(&c->s.md);
    return fmi2OK;
}

/* ---------------------------------------------------------------- getters and setters */

static int known_vr(Instance *c, const char *f, fmi2ValueReference vr) {
    if (vr < N_VARIABLES) return 1;
    log_message(c, fmi2Error, "logStatusError", "%s: unknown value reference %u; Real variables have 0..%d",
                f, (unsigned)vr, N_VARIABLES - 1);
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    char msg[MSG_LEN];
    CHECK(c, "fmi2GetReal", M_ANY & ~M_INSTANTIATED);
    if (null_args(c, "fmi2GetReal", vr, nvr) || null_args(c, "fmi2GetReal", value, nvr)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (!known_vr(c, "fmi2GetReal", vr[i])) return fmi2Error;
        VariableKind kind = VARIABLE_INFO[vr[i]].kind;
        if (kind == KIND_OUTPUT && !model_check_outputs(&c->s.md, c->s.md.x, msg, sizeof msg))
            return LOG_ERROR(c, "fmi2GetReal(%s): %s", VARIABLE_INFO[vr[i]].name, msg);
        model_get_real(&c->s.md, (ValueReference)vr[i], &value[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *c = (Instance *)comp;
    char msg[MSG_LEN];
    CHECK(c, "fmi2SetReal", M_INSTANTIATED | M_INIT | M_RUNNING);
    if (null_args(c, "fmi2SetReal", vr, nvr) || null_args(c, "fmi2SetReal", value, nvr)) return fmi2Error;
    /* validate everything first, so that a rejected call changes nothing */
    for (size_t i = 0; i < nvr; i++) {
        if (!known_vr(c, "fmi2SetReal", vr[i])) return fmi2Error;
        const VariableInfo *v = &VARIABLE_INFO[vr[i]];
        const double x = value[i];
        if (v->kind == KIND_OUTPUT)
            return LOG_ERROR(c, "fmi2SetReal: %s (value reference %u) is an output and cannot be set", v->name,
                             (unsigned)vr[i]);
        if (v->kind == KIND_STATE)
            return LOG_ERROR(c, "fmi2SetReal: %s (value reference %u) is an output and cannot be set; set its start "
                             "value %s_0 before fmi2ExitInitializationMode (or, in Model Exchange, use "
                             "fmi2SetContinuousStates)", v->name, (unsigned)vr[i], v->name);
        if (v->kind == KIND_PARAMETER && !(c->s.mode & (M_INSTANTIATED | M_INIT)))
            return LOG_ERROR(c, "fmi2SetReal: %s = %.15g rejected: %s is a fixed parameter and can only be set before "
                         "fmi2ExitInitializationMode (the instance is in %s)", v->name, x, v->name, mode_name(c->s.mode));
        if (!model_check_value(v, x, msg, sizeof msg)) return LOG_ERROR(c, "fmi2SetReal: %s", msg);
    }
    for (size_t i = 0; i < nvr; i++) model_set_real(&c->s.md, (ValueReference)vr[i], value[i]);
    return fmi2OK;
}

static fmi2Status no_such_variables(Instance *c, const char *f, const char *type, size_t nvr) {
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return LOG_ERROR(c, "%s: this FMU has no %s variables (%u value references given)", f, type, (unsigned)nvr);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) {
    (void)vr; (void)v;
    return no_such_variables((Instance *)c, "fmi2GetInteger", "Integer", nvr);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) {
    (void)vr; (void)v;
    return no_such_variables((Instance *)c, "fmi2GetBoolean", "Boolean", nvr);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) {
    (void)vr; (void)v;
    return no_such_variables((Instance *)c, "fmi2GetString", "String", nvr);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) {
    (void)vr; (void)v;
    return no_such_variables((Instance *)c, "fmi2SetInteger", "Integer", nvr);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) {
    (void)vr; (void)v;
    return no_such_variables((Instance *)c, "fmi2SetBoolean", "Boolean", nvr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
    (void)vr; (void)v;
    return no_such_variables((Instance *)c, "fmi2SetString", "String", nvr);
}

/* ---------------------------------------------------------------- FMU state */

static const char *type_name(int type) {
    return type == fmi2ModelExchange ? "Model Exchange" : type == fmi2CoSimulation ? "Co-Simulation" : "unknown";
}

/* One state function at a time per instance: the list of states is changed only under this flag, so that
 * two threads on one instance (which FMI 2.0 forbids) get fmi2Error, not a corrupted list. Nothing is
 * logged while it is held. Where the compiler has no atomic test-and-set, a plain flag catches most
 * overlaps. */
#if defined(__GNUC__) || defined(__clang__)
#define STATES_TRY_LOCK(c) (__sync_lock_test_and_set(&(c)->states_busy, 1) == 0)
#define STATES_UNLOCK(c) __sync_lock_release(&(c)->states_busy)
#else
#define STATES_TRY_LOCK(c) ((c)->states_busy ? 0 : ((c)->states_busy = 1))
#define STATES_UNLOCK(c) ((c)->states_busy = 0)
#endif

static int lock_states(Instance *c, const char *f) {
    if (STATES_TRY_LOCK(c)) return 1;
    log_message(c, fmi2Error, "logStatusError", "%s: called while another FMU-state function of this instance runs "
                "(in another thread); FMI 2.0 allows one call at a time per instance", f);
    return 0;
}

/* The node of handle h when this instance made it and has not freed it, else NULL. Only this instance's own
 * nodes are read: a foreign or freed handle is compared, never dereferenced. Called with the lock held. */
static StateNode *find_state(const Instance *c, fmi2FMUstate h) {
    StateNode *n = c->states;
    while (n && (void *)n != h) n = n->next;
    return n;
}

/* A new node at the head of the list (NULL when out of memory). Called with the lock held. */
static StateNode *push_state(Instance *c) {
    StateNode *n = (StateNode *)allocate(c, sizeof(StateNode));
    if (n) {
        n->next = c->states;
        c->states = n;
    }
    return n;
}

static fmi2Status not_own(Instance *c, const char *f, fmi2FMUstate h) {
    return LOG_ERROR(c, "%s: %p is not an FMU state of this instance (%s); use a state this instance returned "
                     "from fmi2GetFMUstate or fmi2DeSerializeFMUstate and has not freed", f, h,
                     h ? "another instance's or FMU's, or already freed" : "NULL");
}

/* Stores s into *state: the instance's own node *state, or a new one when *state is NULL. */
static fmi2Status store_state(Instance *c, const char *f, fmi2FMUstate *state, const Snapshot *s) {
    if (!lock_states(c, f)) return fmi2Error;
    fmi2FMUstate given = *state;
    StateNode *n = given ? find_state(c, given) : push_state(c);
    if (n) {
        n->s = *s;
        *state = n;
    }
    STATES_UNLOCK(c);
    if (n) return fmi2OK;
    return given ? not_own(c, f, given) : LOG_ERROR(c, "%s: out of memory", f);
}

/* Copies the snapshot of the instance's own state h into *s; fmi2Error (logged) for any other handle. */
static fmi2Status load_state(Instance *c, const char *f, fmi2FMUstate h, Snapshot *s) {
    if (!lock_states(c, f)) return fmi2Error;
    const StateNode *n = find_state(c, h);
    if (n) *s = n->s;
    STATES_UNLOCK(c);
    return n ? fmi2OK : not_own(c, f, h);
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2GetFMUstate", M_ANY);
    if (!state) return LOG_ERROR(c, "fmi2GetFMUstate: NULL state pointer");
    const Snapshot now = c->s;
    return store_state(c, "fmi2GetFMUstate", state, &now);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    Instance *c = (Instance *)comp;
    Snapshot s;
    CHECK(c, "fmi2SetFMUstate", M_ANY);
    if (load_state(c, "fmi2SetFMUstate", state, &s) != fmi2OK) return fmi2Error;
    if (s.type != (int32_t)c->type)
        return LOG_ERROR(c, "fmi2SetFMUstate: the state is of a %s instance; this instance is %s", type_name(s.type),
                         type_name(c->type));
    c->s = s;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    StateNode *n = NULL;
    CHECK(c, "fmi2FreeFMUstate", M_ANY);
    if (!state || !*state) return fmi2OK;
    if (!lock_states(c, "fmi2FreeFMUstate")) return fmi2Error;
    StateNode **p = &c->states;
    while (*p && (void *)*p != *state) p = &(*p)->next;
    if (*p) {
        n = *p;
        *p = n->next;
    }
    STATES_UNLOCK(c);
    if (!n) return not_own(c, "fmi2FreeFMUstate", *state);
    release(c, n);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    Instance *c = (Instance *)comp;
    Snapshot s;
    CHECK(c, "fmi2SerializedFMUstateSize", M_ANY);
    if (load_state(c, "fmi2SerializedFMUstateSize", state, &s) != fmi2OK) return fmi2Error;
    if (!size) return LOG_ERROR(c, "fmi2SerializedFMUstateSize: NULL size pointer");
    *size = SERIAL_SIZE;
    return fmi2OK;
}

/* FNV-1a, 64 bits, of n bytes. */
static uint64_t checksum(const unsigned char *p, size_t n) {
    uint64_t h = 0xcbf29ce484222325u;
    for (size_t i = 0; i < n; i++) h = (h ^ p[i]) * 0x100000001b3u;
    return h;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    Instance *c = (Instance *)comp;
    const uint64_t n = sizeof(Snapshot);
    Snapshot snap;
    CHECK(c, "fmi2SerializeFMUstate", M_ANY);
    if (load_state(c, "fmi2SerializeFMUstate", state, &snap) != fmi2OK) return fmi2Error;
    if (!bytes) return LOG_ERROR(c, "fmi2SerializeFMUstate: NULL buffer");
    if (size < SERIAL_SIZE)
        return LOG_ERROR(c, "fmi2SerializeFMUstate: buffer of %u bytes is too small: %u bytes are needed",
                         (unsigned)size, (unsigned)SERIAL_SIZE);
    memcpy(bytes, SERIAL_MAGIC, sizeof SERIAL_MAGIC);
    memcpy(bytes + sizeof SERIAL_MAGIC, &n, sizeof n);
    memcpy(bytes + SERIAL_HEADER, &snap, sizeof(Snapshot));
    const uint64_t sum = checksum((const unsigned char *)bytes, SERIAL_SIZE - sizeof sum);
    memcpy(bytes + SERIAL_SIZE - sizeof sum, &sum, sizeof sum);
    return fmi2OK;
}

/* The modes an instance of interface type can be in. */
static int modes_of(int type) {
    return type == fmi2ModelExchange ? M_INSTANTIATED | M_INIT | M_EVENT | M_CONTINUOUS | M_TERMINATED | M_ERROR
                                     : M_INSTANTIATED | M_INIT | M_STEP_COMPLETE | M_TERMINATED | M_ERROR;
}

/* Checks a restored snapshot for an instance of interface type as a whole: interface, mode, time, every
 * parameter and input as fmi2SetReal would, the parameters together and the state (as
 * fmi2ExitInitializationMode would, once past initialisation). On failure writes a message, returns 0. */
static int check_snapshot(const Snapshot *s, int type, char *msg, size_t len) {
    char why[MSG_LEN];
    if (s->type != type) {
        snprintf(msg, len, "the state is of a %s instance; this instance is %s", type_name(s->type), type_name(type));
        return 0;
    }
    if (!(s->mode & modes_of(type)) || (s->mode & (s->mode - 1)) != 0) {
        snprintf(msg, len, "mode %d is not a mode of a %s instance", (int)s->mode, type_name(type));
        return 0;
    }
    if (!(fabs(s->time) <= MAX_TIME)) {
        snprintf(msg, len, "time = %.17g s is not allowed: a finite time with |t| <= %g s", s->time, MAX_TIME);
        return 0;
    }
    if (!model_check_values(&s->md, why, sizeof why)) {
        snprintf(msg, len, "%s", why);
        return 0;
    }
    if (s->mode & (M_INSTANTIATED | M_INIT)) return 1;
    if (!model_check_parameters(&s->md, why, sizeof why) ||
        !(type == fmi2ModelExchange ? model_check_outputs(&s->md, s->md.x, why, sizeof why)
                                    : model_check_state(&s->md, s->md.x, why, sizeof why))) {
        snprintf(msg, len, "%s", why);
        return 0;
    }
    return 1;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    uint64_t n = 0, sum = 0;
    Snapshot s;
    char msg[MSG_LEN];
    CHECK(c, "fmi2DeSerializeFMUstate", M_ANY);
    if (!bytes || !state) return LOG_ERROR(c, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
    if (size >= sizeof SERIAL_MAGIC && memcmp(bytes, "DPENDv1", 8) == 0)
        return LOG_ERROR(c, "fmi2DeSerializeFMUstate: state format DPENDv1 (an older build of this FMU, without "
                         "checksum and interface type) is not supported: this FMU reads DPENDv2");
    if (size >= SERIAL_HEADER) memcpy(&n, bytes + sizeof SERIAL_MAGIC, sizeof n);
    if (size != SERIAL_SIZE || memcmp(bytes, SERIAL_MAGIC, sizeof SERIAL_MAGIC) != 0 || n != sizeof(Snapshot))
        return LOG_ERROR(c, "fmi2DeSerializeFMUstate: %u bytes are not a serialized DoublePendulum state "
                         "(expected %u bytes starting with \"DPENDv2\")", (unsigned)size, (unsigned)SERIAL_SIZE);
    memcpy(&sum, bytes + SERIAL_SIZE - sizeof sum, sizeof sum);
    if (sum != checksum((const unsigned char *)bytes, SERIAL_SIZE - sizeof sum))
        return LOG_ERROR(c, "fmi2DeSerializeFMUstate: the checksum does not match: the state is corrupted");
    memcpy(&s, bytes + SERIAL_HEADER, sizeof s);
    if (!check_snapshot(&s, (int)c->type, msg, sizeof msg))
        return LOG_ERROR(c, "fmi2DeSerializeFMUstate: refused: %s", msg);
    return store_state(c, "fmi2DeSerializeFMUstate", state, &s);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)du; (void)dz;
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    return LOG_ERROR(c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=\"false\")");
}

/* ---------------------------------------------------------------- Model Exchange */

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2EnterEventMode", M_EVENT | M_CONTINUOUS);
    c->s.mode = M_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2NewDiscreteStates", M_EVENT);
    if (!info) return LOG_ERROR(c, "fmi2NewDiscreteStates: NULL eventInfo");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2EnterContinuousTimeMode", M_EVENT);
    c->s.mode = M_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    Instance *c = (Instance *)comp;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c, "fmi2CompletedIntegratorStep", M_CONTINUOUS);
    if (!enterEventMode || !terminateSimulation) return LOG_ERROR(c, "fmi2CompletedIntegratorStep: NULL argument");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2SetTime", M_EVENT | M_CONTINUOUS);
    if (!(fabs(time) <= MAX_TIME))
        return LOG_ERROR(c, "fmi2SetTime: time = %.17g s is not allowed: a finite time with |t| <= %g s", time,
                         MAX_TIME);
    c->s.time = time;
    return fmi2OK;
}

static int bad_state_count(Instance *c, const char *f, size_t nx) {
    if (nx == N_STATES) return 0;
    log_message(c, fmi2Error, "logStatusError", "%s: nx = %u, but this model has %d continuous states", f,
                (unsigned)nx, N_STATES);
    return 1;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx) {
    Instance *c = (Instance *)comp;
    static const char *names[N_STATES] = {"theta1", "theta2", "omega1", "omega2"};
    CHECK(c, "fmi2SetContinuousStates", M_EVENT | M_CONTINUOUS);
    if (bad_state_count(c, "fmi2SetContinuousStates", nx) || null_args(c, "fmi2SetContinuousStates", x, nx))
        return fmi2Error;
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return LOG_ERROR(c, "fmi2SetContinuousStates: %s = %g is not allowed: states must be finite", names[i], x[i]);
    memcpy(c->s.md.x, x, sizeof c->s.md.x);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2GetContinuousStates", M_ANY & ~M_INSTANTIATED);
    if (bad_state_count(c, "fmi2GetContinuousStates", nx) || null_args(c, "fmi2GetContinuousStates", x, nx))
        return fmi2Error;
    memcpy(x, c->s.md.x, sizeof c->s.md.x);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real dx[], size_t nx) {
    Instance *c = (Instance *)comp;
    char msg[MSG_LEN];
    CHECK(c, "fmi2GetDerivatives", M_INIT | M_EVENT | M_CONTINUOUS | M_TERMINATED);
    if (bad_state_count(c, "fmi2GetDerivatives", nx) || null_args(c, "fmi2GetDerivatives", dx, nx))
        return fmi2Error;
    double d[N_STATES];
    if (!model_check_state(&c->s.md, c->s.md.x, msg, sizeof msg))
        return LOG_ERROR(c, "fmi2GetDerivatives at t = %.17g s: %s", c->s.time, msg);
    model_derivatives(&c->s.md, c->s.md.x, d);
    if (!isfinite(d[2]) || !isfinite(d[3]))
        return LOG_ERROR(c, "fmi2GetDerivatives at t = %.17g s: the dynamics overflow: der(omega1) = %g, der(omega2) "
                         "= %g are not both finite (parameters or inputs too large for double precision%s)", c->s.time,
                         d[2], d[3], c->s.mode == M_INIT ? ", or a singular mass matrix before "
                         "fmi2ExitInitializationMode checks the parameters" : "");
    memcpy(dx, d, sizeof d);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real z[], size_t nz) {
    Instance *c = (Instance *)comp;
    (void)z;
    CHECK(c, "fmi2GetEventIndicators", M_ANY & ~M_INSTANTIATED);
    if (nz != 0) return LOG_ERROR(c, "fmi2GetEventIndicators: nz = %u, but this model has no event indicators", (unsigned)nz);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real nominals[], size_t nx) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2GetNominalsOfContinuousStates", M_ANY);
    if (bad_state_count(c, "fmi2GetNominalsOfContinuousStates", nx) ||
        null_args(c, "fmi2GetNominalsOfContinuousStates", nominals, nx))
        return fmi2Error;
    for (size_t i = 0; i < nx; i++) nominals[i] = 1.0;
    return fmi2OK;
}

/* ---------------------------------------------------------------- Co-Simulation */

static void rk4(const ModelData *md, double x[N_STATES], double h) {
    double k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], y[N_STATES];
    int i;
    model_derivatives(md, x, k1);
    for (i = 0; i < N_STATES; i++) y[i] = x[i] + 0.5 * h * k1[i];
    model_derivatives(md, y, k2);
    for (i = 0; i < N_STATES; i++) y[i] = x[i] + 0.5 * h * k2[i];
    model_derivatives(md, y, k3);
    for (i = 0; i < N_STATES; i++) y[i] = x[i] + h * k3[i];
    model_derivatives(md, y, k4);
    for (i = 0; i < N_STATES; i++) x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* Whether doStep(t, h) may start from the instance's time now: t and t + h within MAX_TIME, t within
 * eps = min(h, solver_step) / 4 of now (a tolerance that does not grow with |t|: a step that skips or
 * repeats a step is refused at any time), and t + h resolved there (64 ulp <= eps, so that time advances
 * by h to within eps). On failure writes the message and returns 0. */
static int step_time_ok(double now, double t, double h, double hs, char *msg, size_t len) {
    const double eps = 0.25 * (h < hs ? h : hs);
    const double ulp = nextafter(fabs(t) + h, HUGE_VAL) - (fabs(t) + h);
    if (!(fabs(t) <= MAX_TIME) || !(fabs(t + h) <= MAX_TIME))
        snprintf(msg, len, "currentCommunicationPoint = %.17g s, communicationStepSize = %g s are not allowed: the "
                 "step must lie within |t| <= %g s", t, h, MAX_TIME);
    else if (!(fabs(t - now) <= eps))
        snprintf(msg, len, "currentCommunicationPoint = %.17g s is not allowed: the step must start at the current "
                 "time %.17g s (tolerance %.3g s)", t, now, eps);
    else if (!(64.0 * ulp <= eps))
        snprintf(msg, len, "communicationStepSize = %g s at t = %.17g s is below the time resolution there "
                 "(%.3g s); use a longer step or an earlier start time", h, t, ulp);
    else
        return 1;
    return 0;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *c = (Instance *)comp;
    char msg[MSG_LEN];
    double x[N_STATES];
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c, "fmi2DoStep", M_STEP_COMPLETE);
    if (!isfinite(h) || !(h > 0.0))
        return LOG_ERROR(c, "fmi2DoStep: communicationStepSize = %g is not allowed: it must be finite and > 0", h);
    const double hs = c->s.md.solver_step;
    if (!step_time_ok(c->s.time, t, h, hs, msg, sizeof msg)) return LOG_ERROR(c, "fmi2DoStep: %s", msg);
    /* Whole sub-steps by an integer count (tolerant of rounding in h / hs), then one shorter step to
     * end exactly at t + h when h is not a whole multiple of solver_step. */
    const double ratio = h / hs;
    if (ratio > MAX_SUBSTEPS)
        return LOG_ERROR(c, "fmi2DoStep: communicationStepSize = %g s needs %.3g sub-steps of solver_step = %g s; "
                     "at most %g are allowed per call", h, ratio, hs, MAX_SUBSTEPS);
    long n = (long)floor(ratio + 1e-9);
    double rest = h - (double)n * hs;
    if (rest <= 1e-9 * hs) rest = 0.0;
    memcpy(x, c->s.md.x, sizeof x);
    for (long k = 0; k <= n; k++) {
        const double step = k < n ? hs : rest;
        if (step == 0.0) break;
        rk4(&c->s.md, x, step);
        if (!model_check_state(&c->s.md, x, msg, sizeof msg)) {
            c->s.mode = M_ERROR;
            return LOG_ERROR(c, "fmi2DoStep from t = %.17g s: at t = %.17g s %s; the outputs keep their values at the "
                         "start of the step; call fmi2Reset or fmi2SetFMUstate to continue", t,
                         t + (k < n ? (double)(k + 1) * hs : h), msg);
        }
    }
    if (!model_check_outputs(&c->s.md, x, msg, sizeof msg)) {
        c->s.mode = M_ERROR;
        return LOG_ERROR(c, "fmi2DoStep from t = %.17g s: at t = %.17g s %s; the outputs keep their values at the "
                     "start of the step; call fmi2Reset or fmi2SetFMUstate to continue", t, t + h, msg);
    }
    memcpy(c->s.md.x, x, sizeof x);
    c->s.time = t + h;
    log_message(c, fmi2OK, "logSteps", "fmi2DoStep: t = %.17g s, h = %.17g s: %ld RK4 steps of %g s + %.3g s",
                t, h, n, hs, rest);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    return LOG_ERROR(c, "fmi2CancelStep: fmi2DoStep never runs asynchronously here, there is nothing to cancel");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return LOG_ERROR(c, "fmi2SetRealInputDerivatives: inputs are held over a step (canInterpolateInputs=\"false\")");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    Instance *c = (Instance *)comp;
    if (!c) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return LOG_ERROR(c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=\"0\")");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    Instance *c = (Instance *)comp;
    (void)s; (void)value;
    if (!c) return fmi2Error;
    return LOG_ERROR(c, "fmi2GetStatus: no asynchronous step, no status to report");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2GetRealStatus", M_ANY);
    if (s != fmi2LastSuccessfulTime || !value)
        return LOG_ERROR(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime (%d) is available, not %d",
                     (int)fmi2LastSuccessfulTime, (int)s);
    *value = c->s.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *c = (Instance *)comp;
    (void)value;
    if (!c) return fmi2Error;
    return LOG_ERROR(c, "fmi2GetIntegerStatus: status kind %d is not available", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2GetBooleanStatus", M_ANY);
    if (s != fmi2Terminated || !value)
        return LOG_ERROR(c, "fmi2GetBooleanStatus: only fmi2Terminated (%d) is available, not %d",
                     (int)fmi2Terminated, (int)s);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    Instance *c = (Instance *)comp;
    (void)value;
    if (!c) return fmi2Error;
    return LOG_ERROR(c, "fmi2GetStringStatus: status kind %d is not available", (int)s);
}
