/* adob_gate_calls.c -- the gate's fmi2* entry points (part of adob_gate.c's translation unit, included at its end):
 * one call at a time per instance. Each takes the instance's busy flag, runs the gate_ function of adob_gate.c and
 * releases the flag; a call that finds the flag taken is refused without touching the running call. */

/* the instance for entry point f, marked busy; NULL (fmi2Error) for an unknown handle or while another call on it
 * runs (from another thread, or from the host's logger during that call), which is told without touching the
 * running call's state */
static AdobGate *adob_busy_take(fmi2Component c, const char *f) {
    AdobGate *g = (AdobGate *)c;
    if (g == NULL || g->magic != ADOB_GATE_MAGIC) return NULL;
    if (__atomic_exchange_n(&g->busy, 1, __ATOMIC_ACQUIRE) == 0) return g;
    if (!g->refusing) {
        char msg[256];
        g->refusing = 1;
        snprintf(msg, sizeof msg, "%s: called concurrently: another call on this instance is running (from another "
                 "thread, or from the logger during that call); FMI 2.0 allows one call at a time", f);
        adob_deliver(g, fmi2Error, "logStatusError", msg);
        g->refusing = 0;
    }
    return NULL;
}

/* end of the call that took g: not busy; an fmi2FreeInstance that came during it is done now */
static fmi2Status adob_busy_release(AdobGate *g, fmi2Status st) {
    __atomic_store_n(&g->busy, 0, __ATOMIC_RELEASE);
    if (g->free_pending) adob_free_gate(g);
    else if (g->deferred != NULL) adob_gate_flush(g);
    return st;
}

/* ---------------------------------------------------------------- the entry points: one call at a time per instance */

/* fmi2<name>(params): the instance taken, gate_<name>(args), released */
#define ADOB_CALL(name, params, args)                                                                           \
    fmi2Status fmi2##name params {                                                                              \
        AdobGate *g = adob_busy_take(c, "fmi2" #name);                                                          \
        return g == NULL ? fmi2Error : adob_busy_release(g, gate_##name args);                                  \
    }
ADOB_CALL(SetDebugLogging, (fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[]),
          (c, loggingOn, nCategories, categories))
ADOB_CALL(SetupExperiment, (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                    fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime),
          (c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
ADOB_CALL(EnterInitializationMode, (fmi2Component c), (c))
ADOB_CALL(ExitInitializationMode, (fmi2Component c), (c))
ADOB_CALL(Terminate, (fmi2Component c), (c))
ADOB_CALL(Reset, (fmi2Component c), (c))
ADOB_CALL(SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]),
          (c, vr, nvr, value))
ADOB_CALL(SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]),
          (c, vr, nvr, value))
ADOB_CALL(SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]),
          (c, vr, nvr, value))
ADOB_CALL(SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]),
          (c, vr, nvr, value))
ADOB_CALL(GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
ADOB_CALL(SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
ADOB_CALL(FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
ADOB_CALL(SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size))
ADOB_CALL(SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size), (c, s, bytes, size))
ADOB_CALL(DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s),
          (c, bytes, size, s))
ADOB_CALL(DoStep, (fmi2Component c, fmi2Real currentCommunicationPoint,
                    fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint),
          (c, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint))
ADOB_CALL(CancelStep, (fmi2Component c), (c))
ADOB_CALL(GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                     const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                     fmi2Real dvUnknown[]),
          (c, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown))
ADOB_CALL(SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[],
                    size_t nvr, const fmi2Integer order[], const fmi2Real value[]),
          (c, vr, nvr, order, value))
ADOB_CALL(GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[],
                    size_t nvr, const fmi2Integer order[], fmi2Real value[]),
          (c, vr, nvr, order, value))
ADOB_CALL(GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *value), (c, s, value))
ADOB_CALL(GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *value), (c, s, value))
ADOB_CALL(GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *value), (c, s, value))
ADOB_CALL(GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value), (c, s, value))
ADOB_CALL(GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *value), (c, s, value))
ADOB_CALL(GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]), (c, vr, nvr, value))
ADOB_CALL(GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]),
          (c, vr, nvr, value))
ADOB_CALL(GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]),
          (c, vr, nvr, value))
ADOB_CALL(GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]),
          (c, vr, nvr, value))
