/* adob_fmu.c -- the kernel backend of the FMI 2.0 gate (fmu_src/fmi2/): AttractorDOB-native.fmu, the controller
 * without Python.
 *
 * The gate (adob_gate.c, included at the end) is every fmi2* entry point: the FMI state machine, the value
 * reference, type, settability, bounds and UTF-8 checks, the logger and the FMU-state handles, the same code as in
 * the pythonfmu FMU's loader. This file is the slave's part, what fmu_src/attractor_dob_fmu.py does there:
 * parameters checked as the slave checks them (adob_params.c), validation at fmi2ExitInitializationMode ("invalid
 * parameter: ..."), the sampling clock (adob_clock.c), the per-sample kernel (adob_kernel.c, compiled into this
 * translation unit), the damaged-step report, FMU states as ADOBSTAT blobs (adob_state.c). The variable table,
 * exchange layout and constants come from adob_vars.h, generated from the Python tables by
 * harness/build/native.py. What differs from the pythonfmu FMU is listed in docs/fmu/errors-and-state.md.
 *
 * One translation unit: compile this file alone; only the fmi2* functions have external linkage (plus the
 * kernel's adob_* functions, hidden by -fvisibility=hidden on Linux and not exported from the Windows DLL). */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "adob_gate.h"
#include "adob_kernel.c"
#include "adob_pyfmt.c"
#include "adob_sha256.c"
#include "adob_params.c"
#include "adob_clock.c"
#include "adob_state.c"

/* the slave's phases (the state format's phase codes) and error_status values */
enum { P_INSTANTIATED = 1, P_INITIALISING = 2, P_RUNNING = 3, P_TERMINATED = 4 };
enum { REFUSED = 1, DAMAGED = 2 };
#define MSG ADOB_MSG

/* the backend's instance (the gate's AdobGate holds it in be) */
typedef struct {
    int phase;
    double x[ADOB_X_SIZE];    /* the exchange buffer: inputs, then outputs */
    AdobValue v[ADOB_N_VARS]; /* parameters and error_status, by value reference */
    AdobKernel K;
    int has_kernel;
    double start, time;
    long long delay_logged; /* output_delay = auto: the sample of the last switch logged (-1: none) */
} Inst;

/* an FMU state's payload: a blob of the state format */
typedef struct {
    size_t len;
    unsigned char *blob;
} StateObj;

#define INST(g) ((Inst *)(g)->be)

/* a failure of the slave's part of a call: error_status as the slave sets it (DAMAGED: the gate enters the error
 * state) */
static fmi2Status fail(AdobGate *g, int code, const char *msg) {
    Inst *c = INST(g);
    if (c->v[VR_error_status].i < code) c->v[VR_error_status].i = code;
    adob_gate_log(g, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

/* the instance for a call that reaches the slave's part (error_status is reset as the slave does) */
static Inst *slave(AdobGate *g) {
    Inst *c = INST(g);
    c->v[VR_error_status].i = 0;
    return c;
}

static int be_damaged(AdobGate *g) { return INST(g)->v[VR_error_status].i == DAMAGED; }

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

static int be_instantiate(AdobGate *g, fmi2String location, fmi2Boolean visible) {
    (void)location, (void)visible;
    Inst *c = calloc(1, sizeof *c);
    if (c == NULL) {
        adob_gate_error(g, "fmi2Instantiate: out of memory");
        return -1;
    }
    g->be = c;
    set_start_values(c);
    return 0;
}

static void be_free_instance(AdobGate *g) {
    Inst *c = INST(g);
    adob_free(&c->K);
    free(c);
    g->be = NULL;
}

static fmi2Status be_setup_experiment(AdobGate *g, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)tol_defined, (void)tol;
    Inst *c = slave(g);
    char msg[MSG], r1[48], r2[48];
    if (clock_check_start(startTime, msg, sizeof msg)) return fail(g, REFUSED, msg);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        py_repr_double(stopTime, r1, sizeof r1), py_repr_double(startTime, r2, sizeof r2);
        snprintf(msg, sizeof msg, "stop time %s s is not allowed: a finite time >= the start time %s s", r1, r2);
        return fail(g, REFUSED, msg);
    }
    c->start = c->time = startTime;
    return fmi2OK;
}

static fmi2Status be_enter_init(AdobGate *g) {
    slave(g)->phase = P_INITIALISING;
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
static void warn_override(AdobGate *g, const char *name, const char *used, const char *given) {
    char msg[MSG];
    snprintf(msg, sizeof msg, "predictor = attractor_literal sets %s = %s: the given %s = %s is not used (predictor = "
             "attractor uses it)", name, used, name, given);
    adob_gate_log(g, fmi2Warning, "logStatusWarning", msg);
}

/* predictor = attractor_literal fixes expansion, shrink_to, min_library, gate and blend_time
 * (dobcore.params.literal_overrides): a warning for each given away from its default and from the value used */
static void warn_literal_overrides(AdobGate *gate) {
    const Inst *c = INST(gate);
    static const struct { int vr; const char *used; } texts[] = {{VR_expansion, "nearest"}, {VR_shrink_to, "zero"}};
    static const int reals[] = {VR_gate, VR_blend_time};
    char g[2 * ADOB_STRING_MAX + 8], u[2 * ADOB_STRING_MAX + 8];
    if (strcmp(c->v[VR_predictor].s, "attractor_literal") != 0) return;
    for (size_t i = 0; i < sizeof texts / sizeof texts[0]; ++i) {
        const char *given = c->v[texts[i].vr].s;
        if (strcmp(given, ADOB_VARS[texts[i].vr].start_s) == 0 || strcmp(given, texts[i].used) == 0) continue;
        py_repr_str(given, g, sizeof g);
        py_repr_str(texts[i].used, u, sizeof u);
        warn_override(gate, ADOB_VARS[texts[i].vr].name, u, g);
    }
    long long n = c->v[VR_N].i, ml = c->v[VR_min_library].i, ml_used = n > 50 ? n : 50;
    if (ml != ADOB_VARS[VR_min_library].start_i && ml != ml_used) {
        snprintf(g, sizeof g, "%lld", ml);
        snprintf(u, sizeof u, "%lld", ml_used);
        warn_override(gate, "min_library", u, g);
    }
    for (size_t i = 0; i < sizeof reals / sizeof reals[0]; ++i) {
        double given = c->v[reals[i]].r;
        if (given == ADOB_VARS[reals[i]].start_r || given == 0.0) continue;
        py_repr_double(given, g, sizeof g);
        py_repr_double(0.0, u, sizeof u);
        warn_override(gate, ADOB_VARS[reals[i]].name, u, g);
    }
}

static fmi2Status be_exit_init(AdobGate *g) {
    Inst *c = slave(g);
    char msg[MSG], full[MSG + 32];
    AdobKernel K;
    if (make_kernel(c->v, &K, msg, sizeof msg)) {
        snprintf(full, sizeof full, "invalid parameter: %s", msg);
        return fail(g, REFUSED, full);
    }
    adob_free(&c->K);
    c->K = K;
    c->has_kernel = 1;
    warn_literal_overrides(g);
    c->phase = P_RUNNING;
    c->time = c->start;
    c->delay_logged = -1;
    c->v[VR_output_delay_detected].i = 0;
    for (int i = ADOB_X_INPUTS; i < ADOB_X_SIZE; ++i) c->x[i] = 0.0; /* the outputs' start values */
    return fmi2OK;
}

static fmi2Status be_terminate(AdobGate *g) {
    slave(g)->phase = P_TERMINATED;
    return fmi2OK;
}

static fmi2Status be_reset(AdobGate *g) {
    set_start_values(INST(g));
    return fmi2OK;
}

/* ---------------------------------------------------------------- values (checked by the gate) */

static fmi2Status be_get_real(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    const Inst *c = INST(g);
    for (size_t i = 0; i < nvr; ++i) {
        int slot = ADOB_VARS[vr[i]].slot;
        value[i] = slot >= 0 ? c->x[slot] : c->v[vr[i]].r;
    }
    return fmi2OK;
}

static fmi2Status be_get_integer(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    for (size_t i = 0; i < nvr; ++i) value[i] = (fmi2Integer)INST(g)->v[vr[i]].i;
    return fmi2OK;
}

static fmi2Status be_get_boolean(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    const Inst *c = INST(g);
    for (size_t i = 0; i < nvr; ++i) {
        int slot = ADOB_VARS[vr[i]].slot;
        value[i] = (slot >= 0 ? c->x[slot] != 0.0 : c->v[vr[i]].i != 0) ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

static fmi2Status be_get_string(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    for (size_t i = 0; i < nvr; ++i) value[i] = INST(g)->v[vr[i]].s;
    return fmi2OK;
}

/* inputs were checked by the gate, parameters are checked here (the slave's part): all before any is stored */
static fmi2Status be_set_real(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Inst *c = slave(g);
    char msg[MSG];
    for (size_t i = 0; i < nvr; ++i)
        if (ADOB_VARS[vr[i]].causality == 'p' && check_number(&ADOB_VARS[vr[i]], value[i], 0, msg, sizeof msg))
            return fail(g, REFUSED, msg);
    for (size_t i = 0; i < nvr; ++i) {
        int slot = ADOB_VARS[vr[i]].slot;
        if (slot >= 0) c->x[slot] = value[i];
        else c->v[vr[i]].r = value[i];
    }
    return fmi2OK;
}

static fmi2Status be_set_integer(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Inst *c = slave(g);
    char msg[MSG];
    for (size_t i = 0; i < nvr; ++i)
        if (check_number(&ADOB_VARS[vr[i]], 0.0, value[i], msg, sizeof msg)) return fail(g, REFUSED, msg);
    for (size_t i = 0; i < nvr; ++i) c->v[vr[i]].i = value[i];
    return fmi2OK;
}

static fmi2Status be_set_boolean(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Inst *c = slave(g);
    for (size_t i = 0; i < nvr; ++i) c->v[vr[i]].i = value[i] ? 1 : 0;
    return fmi2OK;
}

static fmi2Status be_set_string(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    Inst *c = slave(g);
    char msg[MSG];
    for (size_t i = 0; i < nvr; ++i)
        if (check_string(&ADOB_VARS[vr[i]], value[i], msg, sizeof msg)) return fail(g, REFUSED, msg);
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

/* output_delay_detected, and the detector's switch logged once as logEvents (the pythonfmu slave's _delay_outputs) */
static void delay_outputs(AdobGate *g, int log) {
    Inst *c = INST(g);
    char msg[MSG];
    c->v[VR_output_delay_detected].i = adob_delay_in_use(&c->K);
    long long k = adob_delay_message(&c->K, msg, sizeof msg);
    if (k >= 0 && k != c->delay_logged && log) adob_gate_log(g, fmi2OK, "logEvents", msg);
    c->delay_logged = k;
}

static fmi2Status be_do_step(AdobGate *g, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    (void)no_set_prior;
    Inst *c = slave(g);
    char msg[MSG];
    const long long k0 = c->K.s.k;
    long long n = clock_samples_in_step(c->start, c->K.Ts, k0, c->time, t, h, msg, sizeof msg);
    if (n < 0) return fail(g, REFUSED, msg);
    for (long long i = 0; i < n; ++i) {
        int rc = adob_sample(&c->K, c->x, c->x + ADOB_X_INPUTS);
        if (rc < 0) {
            sample_message(c, rc, msg, sizeof msg);
            return fail(g, c->K.s.k == k0 ? REFUSED : DAMAGED, msg);
        }
    }
    c->time = t + h;
    delay_outputs(g, 1);
    return fmi2OK;
}

static fmi2Status be_last_time(AdobGate *g, fmi2Real *t) {
    *t = INST(g)->time;
    return fmi2OK;
}

/* ---------------------------------------------------------------- FMU states */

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

static fmi2Status be_get_state(AdobGate *g, void **payload) {
    size_t len;
    unsigned char *blob = instance_blob(slave(g), &len);
    StateObj *o = blob ? calloc(1, sizeof *o) : NULL;
    if (o == NULL) {
        free(blob);
        return adob_gate_error(g, "fmi2GetFMUstate: out of memory");
    }
    o->blob = blob, o->len = len;
    *payload = o;
    return fmi2OK;
}

static void be_free_state(void *payload) {
    StateObj *o = payload;
    if (o == NULL) return;
    free(o->blob);
    free(o);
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

static fmi2Status be_set_state(AdobGate *g, void *payload, int *mode) {
    static const int modes[] = {0, S_INSTANTIATED, S_INIT, S_STEP_COMPLETE, S_TERMINATED};
    Inst *c = slave(g);
    const StateObj *o = payload;
    char msg[MSG];
    AdobBlob b;
    AdobKernel K;
    memset(&K, 0, sizeof K);
    if (restore_blob(o->blob, o->len, &b, &K, msg, sizeof msg)) return fail(g, REFUSED, msg);
    for (int i = 0; i < ADOB_N_PARAMS; ++i) c->v[ADOB_PARAM_VRS[i]] = b.v[ADOB_PARAM_VRS[i]];
    memcpy(c->x, b.x, sizeof c->x);
    adob_free(&c->K);
    c->K = K;
    c->has_kernel = b.kernel_len != 0;
    c->phase = b.phase, c->start = b.start, c->time = b.time;
    *mode = modes[b.phase];
    if (c->has_kernel) delay_outputs(g, 0); /* the restored decision, its switch already told */
    return fmi2OK;
}

static int be_state_bytes(AdobGate *g, const char *f, void *payload, const unsigned char **bytes, size_t *size) {
    (void)g, (void)f;
    const StateObj *o = payload;
    *bytes = o->blob, *size = o->len;
    return 0;
}

static fmi2Status be_deserialize(AdobGate *g, const unsigned char *p, size_t size, void **payload) {
    char msg[MSG];
    AdobBlob b;
    AdobKernel K;
    memset(&K, 0, sizeof K);
    if (size < ADOB_STATE_HEADER || memcmp(p, ADOB_STATE_MAGIC, 8) != 0)
        return adob_gate_error(g, "fmi2DeSerializeFMUstate: %zu bytes are not a serialized AttractorDOB state (no "
                               "ADOBSTAT header)", size);
    unsigned version = (unsigned)blob_u(p + 8, 2);
    unsigned long long len = blob_u(p + 16, 8);
    if (version != ADOB_STATE_VERSION || len != size - ADOB_STATE_HEADER)
        return adob_gate_error(g, "fmi2DeSerializeFMUstate: state format version %u with a payload of %llu bytes in a "
                               "blob of %zu bytes: this FMU reads version %d with the payload filling the blob",
                               version, len, size, ADOB_STATE_VERSION);
    if (restore_blob(p, size, &b, &K, msg, sizeof msg)) return adob_gate_error(g, "fmi2DeSerializeFMUstate: %s", msg);
    adob_free(&K);
    StateObj *o = calloc(1, sizeof *o);
    unsigned char *blob = malloc(size);
    if (o == NULL || blob == NULL) {
        free(o), free(blob);
        return adob_gate_error(g, "fmi2DeSerializeFMUstate: out of memory");
    }
    memcpy(blob, p, size);
    o->blob = blob, o->len = size;
    *payload = o;
    return fmi2OK;
}

static const AdobBackend ADOB_BACKEND = {
    be_instantiate, be_free_instance, be_setup_experiment, be_enter_init, be_exit_init, be_terminate, be_reset,
    be_get_real, be_get_integer, be_get_boolean, be_get_string, be_set_real, be_set_integer, be_set_boolean,
    be_set_string, be_do_step, be_get_state, be_set_state, be_free_state, be_state_bytes, be_deserialize,
    be_last_time, be_damaged, "the controller failed; the instance cannot be used any more (only fmi2FreeInstance is "
    "allowed)",
};

#include "adob_gate.c"
