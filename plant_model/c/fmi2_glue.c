/* FMI 2.0 glue of DoublePendulum: instance life cycle, mode checks, validation of every value set,
 * Model Exchange, Co-Simulation (fixed-step RK4) and FMU states. The equations are in model.c.
 *
 * Errors: every call that fails returns fmi2Error and logs, through the logger callback (category
 * logStatusError, whatever the debug-logging setting), a message naming the call, the variable, the
 * value and what is allowed. A rejected call changes nothing. Only a blow-up (a state outside
 * model_check_state) puts the instance into the error mode, from which fmi2Reset, fmi2SetFMUstate and
 * fmi2FreeInstance recover. */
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

/* What an FMU state holds: a byte copy of this (no padding: two int32 then doubles). */
typedef struct {
    int32_t mode;
    int32_t reserved;
    double time;
    ModelData md;
} Snapshot;

typedef struct {
    Snapshot s;
    fmi2Type type;
    int logging_on;
    char *name;
    fmi2CallbackFunctions cb;
} Instance;

static const char SERIAL_MAGIC[8] = {'D', 'P', 'E', 'N', 'D', 'v', '1', '\0'};
#define SERIAL_HEADER (sizeof(SERIAL_MAGIC) + sizeof(uint64_t))
#define MAX_SUBSTEPS 1e9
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
    if (status == fmi2OK && !c->logging_on) return;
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

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2SetDebugLogging", M_ANY);
    for (size_t i = 0; i < n; i++) {
        if (!cats || !cats[i] || (strcmp(cats[i], "logStatusError") && strcmp(cats[i], "logInfo")))
            return LOG_ERROR(c, "fmi2SetDebugLogging: unknown log category \"%s\"; allowed: logStatusError, logInfo",
                         cats && cats[i] ? cats[i] : "(null)");
    }
    c->logging_on = loggingOn ? 1 : 0;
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
    c->s.mode = M_INSTANTIATED;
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
    release(c, c->name);
    release(c, c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *c = (Instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c, "fmi2SetupExperiment", M_INSTANTIATED);
    if (!isfinite(startTime))
        return LOG_ERROR(c, "fmi2SetupExperiment: startTime = %g is not allowed: it must be finite", startTime);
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
    log_message(c, fmi2OK, "logInfo", "initialised at t = %.17g s", c->s.time);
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
        if (!isfinite(x))
            return LOG_ERROR(c, "fmi2SetReal: %s = %g is not allowed: it must be finite [%s]", v->name, x, v->unit);
        if (v->has_lower && (v->strict ? !(x > v->lower) : !(x >= v->lower)))
            return LOG_ERROR(c, "fmi2SetReal: %s = %.15g is not allowed: it must be %s %g [%s]", v->name, x,
                         v->strict ? ">" : ">=", v->lower, v->unit);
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

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2GetFMUstate", M_ANY);
    if (!state) return LOG_ERROR(c, "fmi2GetFMUstate: NULL state pointer");
    if (!*state) *state = allocate(c, sizeof(Snapshot));
    if (!*state) return LOG_ERROR(c, "fmi2GetFMUstate: out of memory");
    memcpy(*state, &c->s, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2SetFMUstate", M_ANY);
    if (!state) return LOG_ERROR(c, "fmi2SetFMUstate: NULL state");
    memcpy(&c->s, state, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2FreeFMUstate", M_ANY);
    if (state && *state) {
        release(c, *state);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    Instance *c = (Instance *)comp;
    CHECK(c, "fmi2SerializedFMUstateSize", M_ANY);
    (void)state;
    if (!size) return LOG_ERROR(c, "fmi2SerializedFMUstateSize: NULL size pointer");
    *size = SERIAL_HEADER + sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    Instance *c = (Instance *)comp;
    const uint64_t n = sizeof(Snapshot);
    CHECK(c, "fmi2SerializeFMUstate", M_ANY);
    if (!state || !bytes) return LOG_ERROR(c, "fmi2SerializeFMUstate: NULL state or buffer");
    if (size < SERIAL_HEADER + n)
        return LOG_ERROR(c, "fmi2SerializeFMUstate: buffer of %u bytes is too small: %u bytes are needed",
                     (unsigned)size, (unsigned)(SERIAL_HEADER + n));
    memcpy(bytes, SERIAL_MAGIC, sizeof SERIAL_MAGIC);
    memcpy(bytes + sizeof SERIAL_MAGIC, &n, sizeof n);
    memcpy(bytes + SERIAL_HEADER, state, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    Instance *c = (Instance *)comp;
    uint64_t n = 0;
    Snapshot s;
    CHECK(c, "fmi2DeSerializeFMUstate", M_ANY);
    if (!bytes || !state) return LOG_ERROR(c, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
    if (size >= SERIAL_HEADER) memcpy(&n, bytes + sizeof SERIAL_MAGIC, sizeof n);
    if (size != SERIAL_HEADER + sizeof(Snapshot) || memcmp(bytes, SERIAL_MAGIC, sizeof SERIAL_MAGIC) != 0 ||
        n != sizeof(Snapshot))
        return LOG_ERROR(c, "fmi2DeSerializeFMUstate: %u bytes are not a serialized DoublePendulum state "
                     "(expected %u bytes starting with \"DPENDv1\")", (unsigned)size,
                     (unsigned)(SERIAL_HEADER + sizeof(Snapshot)));
    memcpy(&s, bytes + SERIAL_HEADER, sizeof s);
    if (!(s.mode & M_ANY) || (s.mode & (s.mode - 1)) != 0)
        return LOG_ERROR(c, "fmi2DeSerializeFMUstate: corrupt state (mode %d)", (int)s.mode);
    if (!*state) *state = allocate(c, sizeof(Snapshot));
    if (!*state) return LOG_ERROR(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*state, &s, sizeof s);
    return fmi2OK;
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
    if (!isfinite(time)) return LOG_ERROR(c, "fmi2SetTime: time = %g is not allowed: it must be finite", time);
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
    if (!model_check_state(&c->s.md, c->s.md.x, msg, sizeof msg))
        return LOG_ERROR(c, "fmi2GetDerivatives at t = %.17g s: %s", c->s.time, msg);
    model_derivatives(&c->s.md, c->s.md.x, dx);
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

/* Time tolerance [s] for comparing communication points with the instance's time. */
static double time_tolerance(double t) { return 1e-9 * (fabs(t) > 1.0 ? fabs(t) : 1.0); }

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *c = (Instance *)comp;
    char msg[MSG_LEN];
    double x[N_STATES];
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c, "fmi2DoStep", M_STEP_COMPLETE);
    if (!isfinite(h) || !(h > 0.0))
        return LOG_ERROR(c, "fmi2DoStep: communicationStepSize = %g is not allowed: it must be finite and > 0", h);
    if (!isfinite(t) || fabs(t - c->s.time) > time_tolerance(c->s.time))
        return LOG_ERROR(c, "fmi2DoStep: currentCommunicationPoint = %.17g s is not allowed: the step must start at "
                     "the current time %.17g s (tolerance %g s)", t, c->s.time, time_tolerance(c->s.time));
    const double hs = c->s.md.solver_step;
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
    log_message(c, fmi2OK, "logInfo", "fmi2DoStep: t = %.17g s, h = %.17g s: %ld RK4 steps of %g s + %.3g s",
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
