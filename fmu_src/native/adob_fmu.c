/* adob_fmu.c -- FMI 2.0 Co-Simulation glue of AttractorDOB-native.fmu: the controller without Python.
 *
 * The per-sample algorithm is the kernel of the pythonfmu FMU's compiled backend (adob_kernel.c, compiled into
 * this translation unit); the variable table, exchange layout and constants come from adob_vars.h, generated from
 * the Python tables by harness/build/native.py. This file does what the pythonfmu FMU's loader
 * (fmu_src/loader/attractor_dob_loader.c) and slave (fmu_src/attractor_dob_fmu.py) do, with the same FMI state
 * machine and the same messages: mode checks, value-reference and type checks, bounds, parameters fixed after
 * initialisation, validation at fmi2ExitInitializationMode ("invalid parameter: ..."), the sampling clock, the
 * error state after a damaged step, FMU states as ADOBSTAT blobs. Differences: fmuResourceLocation is not needed
 * (and not checked), backend = python is refused at initialisation (there is no Python here), and the error
 * messages of a bug in Python (fmi2Fatal) cannot occur.
 *
 * One translation unit: compile this file alone; only the fmi2* functions have external linkage (plus the
 * kernel's adob_* functions, hidden by -fvisibility=hidden on Linux and not exported from the Windows DLL). */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "adob_vars.h"
#include "adob_kernel.c"
#include "adob_pyfmt.c"
#include "adob_sha256.c"
#include "adob_params.c"
#include "adob_clock.c"
#include "adob_state.c"

/* FMI 2.0 Co-Simulation states (as the loader names them) */
enum { S_INSTANTIATED = 1 << 0, S_INIT = 1 << 1, S_STEP_COMPLETE = 1 << 2, S_TERMINATED = 1 << 4, S_ERROR = 1 << 5 };
#define S_ALIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_TERMINATED | S_ERROR)
#define S_STATEFUL (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_TERMINATED)
/* the slave's phases (the state format's phase codes) and error_status values */
enum { P_INSTANTIATED = 1, P_INITIALISING = 2, P_RUNNING = 3, P_TERMINATED = 4 };
enum { REFUSED = 1, DAMAGED = 2 };
#define MSG 1024
#define INST_MAGIC 0xAD0BC0DEu
#define STATE_OBJ_MAGIC 0xAD0B57A8u

typedef struct {
    unsigned magic;
    int mode, phase, logging_on;
    char *name;
    fmi2CallbackFunctions cb;
    double x[ADOB_X_SIZE];    /* the exchange buffer: inputs, then outputs */
    AdobValue v[ADOB_N_VARS]; /* parameters and error_status, by value reference */
    AdobKernel K;
    int has_kernel;
    double start, time;
    long long delay_logged; /* output_delay = auto: the sample of the last switch logged (-1: none) */
} Inst;

/* an FMU state: a blob of the state format */
typedef struct {
    unsigned magic;
    size_t len;
    unsigned char *blob;
} StateObj;

static const char *mode_name(int mode) {
    switch (mode) {
    case S_INSTANTIATED: return "the instantiated state";
    case S_INIT: return "initialization mode";
    case S_STEP_COMPLETE: return "the step-complete state";
    case S_TERMINATED: return "the terminated state";
    default: return "the error state (call fmi2Reset or fmi2SetFMUstate)";
    }
}

/* to the host's logger: errors always, the rest with logging on; '%' doubled (the logger formats its message) */
static void emit(const Inst *c, fmi2Status status, const char *msg) {
    char safe[2 * MSG];
    size_t j = 0;
    if (c == NULL || c->cb.logger == NULL || (status < fmi2Error && !c->logging_on)) return;
    for (size_t i = 0; msg[i] != '\0' && j + 2 < sizeof safe; ++i) {
        if (msg[i] == '%') safe[j++] = '%';
        safe[j++] = msg[i];
    }
    safe[j] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name, status, status >= fmi2Error ? "logStatusError" : "logAll",
                 safe);
}

#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
static fmi2Status errorf(const Inst *c, const char *fmt, ...) {
    char msg[MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    emit(c, fmi2Error, msg);
    return fmi2Error;
}

/* a failure of the slave's part of a call: error_status as the slave sets it */
static fmi2Status fail(Inst *c, int code, const char *msg) {
    if (c->v[VR_error_status].i < code) c->v[VR_error_status].i = code;
    if (code == DAMAGED) c->mode = S_ERROR;
    emit(c, fmi2Error, msg);
    return fmi2Error;
}

/* the instance, or NULL (logged) when f is not allowed in its mode */
static Inst *enter(fmi2Component comp, const char *f, int allowed) {
    Inst *c = (Inst *)comp;
    if (c == NULL || c->magic != INST_MAGIC) return NULL;
    if (!(c->mode & allowed)) {
        errorf(c, "%s is not allowed in %s", f, mode_name(c->mode));
        return NULL;
    }
    return c;
}

/* the instance for a call that reaches the slave's part (error_status is reset as the slave does) */
static Inst *enter_slave(fmi2Component comp, const char *f, int allowed) {
    Inst *c = enter(comp, f, allowed);
    if (c != NULL) c->v[VR_error_status].i = 0;
    return c;
}

/* every parameter and input at its start value, outputs 0, no controller (a new slave) */
static void set_start_values(Inst *c) {
    memset(c->x, 0, sizeof c->x);
    for (int vr = 0; vr < ADOB_N_VARS; ++vr) {
        const AdobVar *var = &ADOB_VARS[vr];
        AdobValue *val = &c->v[vr];
        if (var->slot >= 0) c->x[var->slot] = var->type == 'B' ? (double)var->start_i : var->start_r;
        val->r = var->start_r, val->i = var->start_i;
        snprintf(val->s, sizeof val->s, "%s", var->start_s);
    }
    adob_free(&c->K);
    memset(&c->K, 0, sizeof c->K);
    c->has_kernel = 0;
    c->phase = P_INSTANTIATED;
    c->start = c->time = 0.0;
}

/* ---------------------------------------------------------------- life cycle */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation, (void)visible;
    Inst tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.name = (char *)(instanceName && instanceName[0] ? instanceName : "?");
    if (functions == NULL || functions->logger == NULL) {
        fprintf(stderr, "[%s] attractor-dob: fmi2Instantiate: the callback functions (and their logger) must not "
                "be NULL\n", tmp.name);
        return NULL;
    }
    tmp.cb = *functions;
    if (instanceName == NULL || instanceName[0] == '\0') {
        errorf(&tmp, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        errorf(&tmp, "fmi2Instantiate: fmuType %d is not supported: this FMU is Co-Simulation only (fmuType "
               "fmi2CoSimulation = %d)", (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, ADOB_GUID) != 0) {
        errorf(&tmp, "fmi2Instantiate: GUID %s does not match this FMU's %s (modelDescription and binary differ)",
               fmuGUID ? fmuGUID : "(null)", ADOB_GUID);
        return NULL;
    }
    Inst *c = calloc(1, sizeof *c);
    char *name = c ? malloc(strlen(instanceName) + 1) : NULL;
    if (c == NULL || name == NULL) {
        free(c);
        errorf(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(name, instanceName);
    c->magic = INST_MAGIC;
    c->name = name;
    c->cb = *functions;
    c->logging_on = loggingOn ? 1 : 0;
    c->mode = S_INSTANTIATED;
    set_start_values(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Inst *c = (Inst *)comp;
    if (c == NULL || c->magic != INST_MAGIC) return;
    c->magic = 0;
    adob_free(&c->K);
    free(c->name);
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    static const char *known[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                                  "logAll", NULL};
    Inst *c = enter(comp, "fmi2SetDebugLogging", S_ALIVE);
    if (c == NULL) return fmi2Error;
    if (n > 0 && cats == NULL)
        return errorf(c, "fmi2SetDebugLogging: categories is NULL for %zu values", n);
    for (size_t i = 0; i < n; ++i) {
        int ok = 0;
        for (int k = 0; known[k] && cats[i]; ++k) ok |= strcmp(cats[i], known[k]) == 0;
        if (!ok)
            return errorf(c, "fmi2SetDebugLogging: unknown log category \"%s\"; allowed: logStatusWarning, "
                          "logStatusDiscard, logStatusError, logStatusFatal, logAll", cats[i] ? cats[i] : "(null)");
    }
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance;
    Inst *c = enter_slave(comp, "fmi2SetupExperiment", S_INSTANTIATED);
    char msg[MSG], r1[48], r2[48];
    if (c == NULL) return fmi2Error;
    if (clock_check_start(startTime, msg, sizeof msg)) return fail(c, REFUSED, msg);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        py_repr_double(stopTime, r1, sizeof r1), py_repr_double(startTime, r2, sizeof r2);
        snprintf(msg, sizeof msg, "stop time %s s is not allowed: a finite time >= the start time %s s", r1, r2);
        return fail(c, REFUSED, msg);
    }
    c->start = c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Inst *c = enter_slave(comp, "fmi2EnterInitializationMode", S_INSTANTIATED);
    if (c == NULL) return fmi2Error;
    c->phase = P_INITIALISING;
    c->mode = S_INIT;
    return fmi2OK;
}

/* a kernel for the parameters v (validated): 0, or -1 with the message */
static int make_kernel(const AdobValue *v, AdobKernel *K, char *msg, size_t n) {
    AdobConfig cfg;
    char err[MSG];
    if (adob_validate_params(v, &cfg, err, sizeof err)) {
        snprintf(msg, n, "%s", err);
        return -1;
    }
    memset(K, 0, sizeof *K);
    if (adob_init(K, &cfg, err, sizeof err) != 0) {
        snprintf(msg, n, "%s", err);
        return -1;
    }
    return 0;
}

/* one warning of warn_literal_overrides, in the pythonfmu slave's words (Python reprs of the values) */
static void warn_override(const Inst *c, const char *name, const char *used, const char *given) {
    char msg[MSG];
    snprintf(msg, sizeof msg, "predictor = attractor_literal sets %s = %s: the given %s = %s is not used (predictor = "
             "attractor uses it)", name, used, name, given);
    emit(c, fmi2Warning, msg);
}

/* predictor = attractor_literal fixes expansion, shrink_to, min_library, gate and blend_time
 * (dobcore.params.literal_overrides): a warning for each given away from its default and from the value used */
static void warn_literal_overrides(const Inst *c) {
    static const struct { int vr; const char *used; } texts[] = {{VR_expansion, "nearest"}, {VR_shrink_to, "zero"}};
    static const int reals[] = {VR_gate, VR_blend_time};
    char g[2 * ADOB_STRING_MAX + 8], u[2 * ADOB_STRING_MAX + 8];
    if (strcmp(c->v[VR_predictor].s, "attractor_literal") != 0) return;
    for (size_t i = 0; i < sizeof texts / sizeof texts[0]; ++i) {
        const char *given = c->v[texts[i].vr].s;
        if (strcmp(given, ADOB_VARS[texts[i].vr].start_s) == 0 || strcmp(given, texts[i].used) == 0) continue;
        py_repr_str(given, g, sizeof g);
        py_repr_str(texts[i].used, u, sizeof u);
        warn_override(c, ADOB_VARS[texts[i].vr].name, u, g);
    }
    long long n = c->v[VR_N].i, ml = c->v[VR_min_library].i, ml_used = n > 50 ? n : 50;
    if (ml != ADOB_VARS[VR_min_library].start_i && ml != ml_used) {
        snprintf(g, sizeof g, "%lld", ml);
        snprintf(u, sizeof u, "%lld", ml_used);
        warn_override(c, "min_library", u, g);
    }
    for (size_t i = 0; i < sizeof reals / sizeof reals[0]; ++i) {
        double given = c->v[reals[i]].r;
        if (given == ADOB_VARS[reals[i]].start_r || given == 0.0) continue;
        py_repr_double(given, g, sizeof g);
        py_repr_double(0.0, u, sizeof u);
        warn_override(c, ADOB_VARS[reals[i]].name, u, g);
    }
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Inst *c = enter_slave(comp, "fmi2ExitInitializationMode", S_INIT);
    char msg[MSG], full[MSG + 32];
    AdobKernel K;
    if (c == NULL) return fmi2Error;
    if (make_kernel(c->v, &K, msg, sizeof msg)) {
        snprintf(full, sizeof full, "invalid parameter: %s", msg);
        return fail(c, REFUSED, full);
    }
    adob_free(&c->K);
    c->K = K;
    c->has_kernel = 1;
    warn_literal_overrides(c);
    c->phase = P_RUNNING;
    c->time = c->start;
    c->delay_logged = -1;
    c->v[VR_output_delay_detected].i = 0;
    for (int i = ADOB_X_INPUTS; i < ADOB_X_SIZE; ++i) c->x[i] = 0.0; /* the outputs' start values */
    c->mode = S_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Inst *c = enter_slave(comp, "fmi2Terminate", S_STEP_COMPLETE);
    if (c == NULL) return fmi2Error;
    c->phase = P_TERMINATED;
    c->mode = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Inst *c = enter(comp, "fmi2Reset", S_ALIVE);
    if (c == NULL) return fmi2Error;
    set_start_values(c);
    c->mode = S_INSTANTIATED;
    return fmi2OK;
}

/* ---------------------------------------------------------------- values */

static const char *type_name(char t) {
    return t == 'R' ? "Real" : t == 'I' ? "Integer" : t == 'B' ? "Boolean" : "String";
}

/* the loader's checks: arrays not NULL, every value reference a variable of type t, settable when setting */
static int bad_vrs(Inst *c, const char *f, const fmi2ValueReference vr[], size_t nvr, const void *value, char t,
                   int setting) {
    if (nvr > 0 && vr == NULL) return errorf(c, "%s: the value reference array is NULL for %zu values", f, nvr), 1;
    if (nvr > 0 && value == NULL) return errorf(c, "%s: the value array is NULL for %zu values", f, nvr), 1;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= ADOB_N_VARS)
            return errorf(c, "%s: unknown value reference %u (the variables have 0..%d)", f, (unsigned)vr[i],
                          ADOB_N_VARS - 1), 1;
        const AdobVar *v = &ADOB_VARS[vr[i]];
        if (v->type != t)
            return errorf(c, "%s: %s (value reference %u) is a %s variable, not %s", f, v->name, (unsigned)vr[i],
                          type_name(v->type), type_name(t)), 1;
        if (!setting) continue;
        if (v->causality != 'i' && v->causality != 'p')
            return errorf(c, "%s: %s is an %s; only inputs and parameters can be set", f, v->name,
                          v->causality == 'o' ? "output" : "internal variable"), 1;
        if (v->causality == 'p' && !(c->mode & (S_INSTANTIATED | S_INIT)))
            return errorf(c, "%s: parameter %s cannot be set after initialisation (it is fixed); call fmi2Reset "
                          "first", f, v->name), 1;
    }
    return 0;
}

#define GETTER(T, t, f)                                                                                         \
    Inst *c = enter(comp, f, S_ALIVE);                                                                          \
    if (c == NULL || bad_vrs(c, f, vr, nvr, value, t, 0)) return fmi2Error;

#define SETTER(T, t, f)                                                                                         \
    Inst *c = enter(comp, f, S_INSTANTIATED | S_INIT | S_STEP_COMPLETE);                                        \
    if (c == NULL || bad_vrs(c, f, vr, nvr, value, t, 1)) return fmi2Error;                                    \
    c->v[VR_error_status].i = 0;

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    GETTER(fmi2Real, 'R', "fmi2GetReal")
    for (size_t i = 0; i < nvr; ++i) {
        int slot = ADOB_VARS[vr[i]].slot;
        value[i] = slot >= 0 ? c->x[slot] : c->v[vr[i]].r;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    GETTER(fmi2Integer, 'I', "fmi2GetInteger")
    for (size_t i = 0; i < nvr; ++i) value[i] = (fmi2Integer)c->v[vr[i]].i;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    GETTER(fmi2Boolean, 'B', "fmi2GetBoolean")
    for (size_t i = 0; i < nvr; ++i) {
        int slot = ADOB_VARS[vr[i]].slot;
        value[i] = (slot >= 0 ? c->x[slot] != 0.0 : c->v[vr[i]].i != 0) ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    GETTER(fmi2String, 'S', "fmi2GetString")
    for (size_t i = 0; i < nvr; ++i) value[i] = c->v[vr[i]].s;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    char msg[MSG];
    SETTER(fmi2Real, 'R', "fmi2SetReal")
    for (size_t i = 0; i < nvr; ++i) { /* the loader checks inputs, the slave parameters: all before any is stored */
        const AdobVar *v = &ADOB_VARS[vr[i]];
        if (v->causality == 'i' && (!isfinite(value[i]) || value[i] < v->min || value[i] > v->max))
            return errorf(c, "fmi2SetReal: %s = %.17g is not allowed: a finite number within [%g, %g] (the "
                          "modelDescription's min/max)", v->name, value[i], v->min, v->max);
    }
    for (size_t i = 0; i < nvr; ++i)
        if (ADOB_VARS[vr[i]].causality == 'p' && check_number(&ADOB_VARS[vr[i]], value[i], 0, msg, sizeof msg))
            return fail(c, REFUSED, msg);
    for (size_t i = 0; i < nvr; ++i) {
        int slot = ADOB_VARS[vr[i]].slot;
        if (slot >= 0) c->x[slot] = value[i];
        else c->v[vr[i]].r = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    char msg[MSG];
    SETTER(fmi2Integer, 'I', "fmi2SetInteger")
    for (size_t i = 0; i < nvr; ++i)
        if (check_number(&ADOB_VARS[vr[i]], 0.0, value[i], msg, sizeof msg)) return fail(c, REFUSED, msg);
    for (size_t i = 0; i < nvr; ++i) c->v[vr[i]].i = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    SETTER(fmi2Boolean, 'B', "fmi2SetBoolean")
    for (size_t i = 0; i < nvr; ++i) c->v[vr[i]].i = value[i] ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    char msg[MSG];
    SETTER(fmi2String, 'S', "fmi2SetString")
    for (size_t i = 0; i < nvr; ++i) {
        const char *name = ADOB_VARS[vr[i]].name;
        if (value[i] == NULL) return errorf(c, "fmi2SetString: the value of %s is NULL", name);
        size_t k = strlen(value[i]);
        if (k > 65536) return errorf(c, "fmi2SetString: the value of %s is longer than 65536 bytes", name);
        if (utf8_problem((const unsigned char *)value[i], k) != NULL)
            return errorf(c, "fmi2SetString: the value of %s is not valid UTF-8", name);
    }
    for (size_t i = 0; i < nvr; ++i)
        if (check_string(&ADOB_VARS[vr[i]], value[i], msg, sizeof msg)) return fail(c, REFUSED, msg);
    for (size_t i = 0; i < nvr; ++i) snprintf(c->v[vr[i]].s, sizeof c->v[vr[i]].s, "%s", value[i]);
    return fmi2OK;
}

/* ---------------------------------------------------------------- stepping */

/* the message of the kernel's negative code rc for a sample (dobcore.kernel.compiled.CompiledController.sample_error) */
static void sample_message(const Inst *c, int rc, char *msg, size_t n) {
    static const char *const inputs[] = ADOB_INPUT_NAME_LIST;
    static const char *const outputs[] = ADOB_OUTPUT_NAME_LIST;
    const long long k = c->K.s.k;
    const double t = (double)k * c->K.Ts;
    char rep[48];
    int i = -rc - 1;
    if (i < ADOB_N_IN) {
        py_repr_double(c->x[i], rep, sizeof rep);
        snprintf(msg, n, "input %s = %s is not allowed: a finite number (sample %lld, t = %g s)", inputs[i], rep, k,
                 t);
    } else {
        snprintf(msg, n, "output %s became non-finite at sample %lld (t = %g s) although every input was finite (an "
                 "overflow); the sample was undone, the controller's state is as before it", outputs[i - ADOB_N_IN],
                 k, t);
    }
}

/* output_delay_detected, and the detector's switch logged once (the pythonfmu slave's _delay_outputs) */
static void delay_outputs(Inst *c, int log) {
    char msg[MSG];
    c->v[VR_output_delay_detected].i = adob_delay_in_use(&c->K);
    long long k = adob_delay_message(&c->K, msg, sizeof msg);
    if (k >= 0 && k != c->delay_logged && log) emit(c, fmi2OK, msg);
    c->delay_logged = k;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Inst *c = enter_slave(comp, "fmi2DoStep", S_STEP_COMPLETE);
    char msg[MSG];
    if (c == NULL) return fmi2Error;
    const long long k0 = c->K.s.k;
    long long n = clock_samples_in_step(c->start, c->K.Ts, k0, c->time, t, h, msg, sizeof msg);
    if (n < 0) return fail(c, REFUSED, msg);
    for (long long i = 0; i < n; ++i) {
        int rc = adob_sample(&c->K, c->x, c->x + ADOB_X_INPUTS);
        if (rc < 0) {
            sample_message(c, rc, msg, sizeof msg);
            return fail(c, c->K.s.k == k0 ? REFUSED : DAMAGED, msg);
        }
    }
    c->time = t + h;
    delay_outputs(c, 1);
    return fmi2OK;
}

static fmi2Status not_provided(fmi2Component comp, const char *f, const char *why) {
    Inst *c = enter(comp, f, S_ALIVE);
    if (c != NULL) errorf(c, "%s is not provided by this FMU (%s)", f, why);
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return not_provided(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference k[], size_t nk, const fmi2Real dk[], fmi2Real du[]) {
    (void)u, (void)nu, (void)k, (void)nk, (void)dk, (void)du;
    return not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

/* fmi2LastSuccessfulTime and fmi2Terminated are answered; the other kinds exist only after fmi2Pending */
static Inst *status_kind(fmi2Component comp, const char *f, fmi2StatusKind s, int answered, const void *value) {
    Inst *c = enter(comp, f, S_ALIVE);
    if (c == NULL) return NULL;
    if (value == NULL) return errorf(c, "%s: NULL value pointer", f), NULL;
    if ((int)s != answered || answered < 0) {
        errorf(c, "%s: status kind %d is not available (only %s, and fmi2DoStep never returns fmi2Pending)", f, (int)s,
               answered < 0 ? "fmi2LastSuccessfulTime via fmi2GetRealStatus and fmi2Terminated via "
               "fmi2GetBooleanStatus" : answered == fmi2LastSuccessfulTime ? "fmi2LastSuccessfulTime" :
               "fmi2Terminated");
        return NULL;
    }
    return c;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    status_kind(c, "fmi2GetStatus", s, -1, value);
    return fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Inst *c = status_kind(comp, "fmi2GetRealStatus", s, fmi2LastSuccessfulTime, value);
    if (c == NULL) return fmi2Error;
    *value = c->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    status_kind(c, "fmi2GetIntegerStatus", s, -1, value);
    return fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    Inst *c = status_kind(comp, "fmi2GetBooleanStatus", s, fmi2Terminated, value);
    if (c == NULL) return fmi2Error;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    status_kind(c, "fmi2GetStringStatus", s, -1, value);
    return fmi2Error;
}

/* ---------------------------------------------------------------- FMU states */

static StateObj *state_of(Inst *c, const char *f, fmi2FMUstate s) {
    StateObj *o = (StateObj *)s;
    if (o == NULL || o->magic != STATE_OBJ_MAGIC) {
        errorf(c, "%s: %s is not an FMU state of this FMU (or was freed)", f, s ? "the state" : "NULL");
        return NULL;
    }
    return o;
}

/* the instance's blob (malloc'd), NULL: out of memory */
static unsigned char *instance_blob(const Inst *c, size_t *len) {
    unsigned char *image = NULL, *blob;
    size_t image_len = 0;
    if (c->has_kernel) {
        image_len = adob_state_size(&c->K);
        if ((image = malloc(image_len)) == NULL) return NULL;
        adob_state_write(&c->K, (char *)image);
    }
    blob = state_encode(c->phase, c->start, c->time, c->x, c->v, image, image_len, len);
    free(image);
    return blob;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *s) {
    Inst *c = enter_slave(comp, "fmi2GetFMUstate", S_STATEFUL);
    if (c == NULL) return fmi2Error;
    if (s == NULL) return errorf(c, "fmi2GetFMUstate: NULL state pointer");
    StateObj *old = NULL;
    if (*s != NULL && (old = state_of(c, "fmi2GetFMUstate", *s)) == NULL) return fmi2Error;
    size_t len;
    unsigned char *blob = instance_blob(c, &len);
    StateObj *o = old ? old : calloc(1, sizeof *o);
    if (blob == NULL || o == NULL) {
        free(blob);
        if (!old) free(o);
        return errorf(c, "fmi2GetFMUstate: out of memory");
    }
    if (old) free(old->blob);
    o->magic = STATE_OBJ_MAGIC, o->blob = blob, o->len = len;
    *s = o;
    return fmi2OK;
}

/* decode blob and, when it has a kernel image, restore it into K (state_format.check / the slave's
 * _set_fmu_state); 0, or -1 with the message */
static int restore_blob(const unsigned char *blob, size_t len, AdobBlob *b, AdobKernel *K, char *msg, size_t n) {
    char err[MSG / 2];
    if (state_decode(blob, len, b, msg, n)) return -1;
    if (b->kernel_len == 0) return 0;
    if (make_kernel(b->v, K, msg, n)) return -1;
    if (adob_state_read(K, (const char *)b->kernel, b->kernel_len, err, sizeof err) != 0) {
        adob_free(K);
        snprintf(msg, n, "state blob: kernel image refused: %s", err);
        return -1;
    }
    return 0;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate s) {
    static const int modes[] = {0, S_INSTANTIATED, S_INIT, S_STEP_COMPLETE, S_TERMINATED};
    Inst *c = enter_slave(comp, "fmi2SetFMUstate", S_STATEFUL | S_ERROR);
    char msg[MSG];
    AdobBlob b;
    AdobKernel K;
    memset(&K, 0, sizeof K);
    if (c == NULL) return fmi2Error;
    StateObj *o = state_of(c, "fmi2SetFMUstate", s);
    if (o == NULL) return fmi2Error;
    if (restore_blob(o->blob, o->len, &b, &K, msg, sizeof msg)) return fail(c, REFUSED, msg);
    for (int i = 0; i < ADOB_N_PARAMS; ++i) c->v[ADOB_PARAM_VRS[i]] = b.v[ADOB_PARAM_VRS[i]];
    memcpy(c->x, b.x, sizeof c->x);
    adob_free(&c->K);
    c->K = K;
    c->has_kernel = b.kernel_len != 0;
    c->phase = b.phase, c->start = b.start, c->time = b.time;
    c->mode = modes[b.phase];
    if (c->has_kernel) delay_outputs(c, 0); /* the restored decision, its switch already told */
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *s) {
    Inst *c = enter(comp, "fmi2FreeFMUstate", S_ALIVE);
    if (c == NULL) return fmi2Error;
    if (s == NULL || *s == NULL) return fmi2OK;
    StateObj *o = state_of(c, "fmi2FreeFMUstate", *s);
    if (o == NULL) return fmi2Error;
    free(o->blob);
    o->magic = 0;
    free(o);
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate s, size_t *size) {
    Inst *c = enter(comp, "fmi2SerializedFMUstateSize", S_ALIVE);
    if (c == NULL) return fmi2Error;
    StateObj *o = state_of(c, "fmi2SerializedFMUstateSize", s);
    if (o == NULL) return fmi2Error;
    if (size == NULL) return errorf(c, "fmi2SerializedFMUstateSize: NULL size pointer");
    *size = o->len;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    Inst *c = enter(comp, "fmi2SerializeFMUstate", S_ALIVE);
    if (c == NULL) return fmi2Error;
    StateObj *o = state_of(c, "fmi2SerializeFMUstate", s);
    if (o == NULL) return fmi2Error;
    if (bytes == NULL) return errorf(c, "fmi2SerializeFMUstate: NULL buffer");
    if (o->len > size)
        return errorf(c, "fmi2SerializeFMUstate: buffer of %zu bytes is too small: %zu bytes are needed", size,
                      o->len);
    memcpy(bytes, o->blob, o->len);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    Inst *c = enter(comp, "fmi2DeSerializeFMUstate", S_ALIVE);
    char msg[MSG];
    AdobBlob b;
    AdobKernel K;
    memset(&K, 0, sizeof K);
    if (c == NULL) return fmi2Error;
    if (bytes == NULL || s == NULL) return errorf(c, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
    const unsigned char *p = (const unsigned char *)bytes;
    if (size < ADOB_STATE_HEADER || memcmp(p, ADOB_STATE_MAGIC, 8) != 0)
        return errorf(c, "fmi2DeSerializeFMUstate: %zu bytes are not a serialized AttractorDOB state (no ADOBSTAT "
                      "header)", size);
    unsigned version = (unsigned)blob_u(p + 8, 2);
    unsigned long long len = blob_u(p + 16, 8);
    if (version != ADOB_STATE_VERSION || len != size - ADOB_STATE_HEADER)
        return errorf(c, "fmi2DeSerializeFMUstate: state format version %u with a payload of %llu bytes in a blob of "
                      "%zu bytes: this FMU reads version %d with the payload filling the blob", version, len, size,
                      ADOB_STATE_VERSION);
    if (restore_blob(p, size, &b, &K, msg, sizeof msg)) return errorf(c, "fmi2DeSerializeFMUstate: %s", msg);
    adob_free(&K);
    StateObj *o = calloc(1, sizeof *o);
    unsigned char *blob = malloc(size);
    if (o == NULL || blob == NULL) {
        free(o), free(blob);
        return errorf(c, "fmi2DeSerializeFMUstate: out of memory");
    }
    memcpy(blob, bytes, size);
    o->magic = STATE_OBJ_MAGIC, o->blob = blob, o->len = size;
    *s = o;
    return fmi2OK;
}
