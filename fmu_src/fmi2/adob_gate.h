/* adob_gate.h -- the FMI 2.0 Co-Simulation gate of both controller FMUs: the interface between the gate
 * (adob_gate.c and adob_gate_calls.c: every fmi2* entry point, the state machine, the checks, the logger, the
 * FMU-state handles, one call at a time) and
 * its backend (the kernel in fmu_src/native/adob_fmu.c, the pythonfmu forwarder in fmu_src/loader/).
 *
 * A backend is one translation unit: it includes this header, defines its functions and the table ADOB_BACKEND,
 * then includes adob_gate.c. The variable table the gate checks calls against is ADOB_VARS of the generated
 * adob_vars.h (harness/build/native.py writes it from dobcore.fmu.variables; the loader of another pythonfmu FMU
 * gets the same header written from its modelDescription by harness/build/controller.py).
 *
 * The gate keeps each instance's FMI state and refuses, with fmi2Error and a logged message, every call that is
 * not allowed in it, every unknown value reference, wrong type, non-settable variable, NULL array, Real input
 * outside its min/max and string that is not UTF-8; only calls that pass reach the backend. After a backend call,
 * fmi2Fatal makes the instance fatal, and an error (returned, or logged during the call) moves it to the error
 * state when the backend says its state is damaged. */
#ifndef ADOB_GATE_H
#define ADOB_GATE_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "adob_vars.h"

/* one message size for every message of the gate and its backends (bytes, with the NUL) */
#define ADOB_MSG 8192

/* FMI 2.0 Co-Simulation states (bits, so that each function names the set it is allowed in) */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3, /* never entered: the controllers' doStep does not discard */
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
    S_FATAL = 1 << 6
};
#define S_ALIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_STATEFUL (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)
#define S_SETTABLE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)

/* log categories (bits of AdobGate.log_mask); warnings and errors reach the host whatever the mask */
enum { LOG_EVENTS = 1 << 0, LOG_STEPS = 1 << 1, LOG_STATUS = 1 << 2 };
#define LOG_DEFAULT (LOG_EVENTS | LOG_STATUS) /* logging on without a list, and logAll: all but logSteps */

/* an FMU state handed to the host: the backend's payload, owned by one instance (its registry) */
typedef struct AdobStateHandle {
    void *payload;
    struct AdobStateHandle *next;
} AdobStateHandle;

/* what the host holds */
typedef struct AdobGate {
    unsigned magic;
    int mode;
    int logging_on;
    unsigned log_mask;
    int call_error; /* an error message was logged during the current call */
    char *name;
    fmi2CallbackFunctions cb;
    void *be;                 /* the backend's instance */
    AdobStateHandle *states;  /* the FMU states this instance handed out and that are not freed */
    int busy;                 /* a call is running (atomic): another one is refused, "called concurrently" */
    int free_pending;         /* fmi2FreeInstance came during a call (from its logger): freed when it returns */
    int refusing;             /* delivering a "called concurrently" message (no recursion through the logger) */
    int defer;                /* > 0: messages are kept and delivered by adob_gate_flush (the backend holds a lock) */
    struct AdobDeferred *deferred;
} AdobGate;

/* The backend. Each function gets the gate instance (g->be is the backend's own); a failure logs its message
 * through adob_gate_error / adob_gate_log and returns fmi2Error. */
typedef struct {
    /* make g->be (arguments already checked by the gate); 0, or -1 after logging why */
    int (*instantiate)(AdobGate *g, fmi2String resource_location, fmi2Boolean visible);
    void (*free_instance)(AdobGate *g);
    fmi2Status (*setup_experiment)(AdobGate *g, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                                   fmi2Boolean stop_defined, fmi2Real stop);
    fmi2Status (*enter_init)(AdobGate *g);
    fmi2Status (*exit_init)(AdobGate *g);
    fmi2Status (*terminate)(AdobGate *g);
    fmi2Status (*reset)(AdobGate *g);
    fmi2Status (*get_real)(AdobGate *g, const fmi2ValueReference vr[], size_t n, fmi2Real v[]);
    fmi2Status (*get_integer)(AdobGate *g, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]);
    fmi2Status (*get_boolean)(AdobGate *g, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]);
    fmi2Status (*get_string)(AdobGate *g, const fmi2ValueReference vr[], size_t n, fmi2String v[]);
    fmi2Status (*set_real)(AdobGate *g, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]);
    fmi2Status (*set_integer)(AdobGate *g, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]);
    fmi2Status (*set_boolean)(AdobGate *g, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]);
    fmi2Status (*set_string)(AdobGate *g, const fmi2ValueReference vr[], size_t n, const fmi2String v[]);
    fmi2Status (*do_step)(AdobGate *g, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior);
    /* a new payload of the instance's state in *payload */
    fmi2Status (*get_state)(AdobGate *g, void **payload);
    /* restore payload; *mode: the FMI state it was taken in (0: keep the current one) */
    fmi2Status (*set_state)(AdobGate *g, void *payload, int *mode);
    void (*free_state)(void *payload);
    /* the serialized bytes of a payload; 0, or -1 after logging why */
    int (*state_bytes)(AdobGate *g, const char *f, void *payload, const unsigned char **bytes, size_t *size);
    /* a new payload from serialized bytes (checked); fmi2OK, or fmi2Error after logging why */
    fmi2Status (*deserialize)(AdobGate *g, const unsigned char *bytes, size_t size, void **payload);
    /* fmi2LastSuccessfulTime */
    fmi2Status (*last_time)(AdobGate *g, fmi2Real *t);
    /* after a failed call: 1 when the instance's state is damaged (the gate then enters the error state) */
    int (*damaged)(AdobGate *g);
    const char *fatal_message; /* logged when a backend call returns fmi2Fatal */
} AdobBackend;

/* the gate's services to its backend */
static void adob_gate_log(AdobGate *g, fmi2Status status, const char *category, const char *msg);
/* deliver the messages kept while g->defer was > 0 (call with no lock held: the host's logger may call any FMI
 * function of any instance) */
static void adob_gate_flush(AdobGate *g);
#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
static fmi2Status adob_gate_error(AdobGate *g, const char *fmt, ...);
/* what a backend call returned, as the gate returns it (fmi2Fatal: the fatal state; an error returned or logged:
 * fmi2Error, and the error state when the backend says its state is damaged) */
static fmi2Status adob_leave(AdobGate *g, fmi2Status st);
/* length of the well-formed UTF-8 sequence at s (RFC 3629), or 0 */
static size_t adob_utf8_seq(const unsigned char *s);
/* NULL when the k bytes at s are well-formed UTF-8, else what is wrong (Python's decoder's words) */
static const char *adob_utf8_problem(const unsigned char *s, size_t k);

#endif
