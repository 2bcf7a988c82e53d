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

/* shape: one three-line wrapper per FMI function (adob_busy_take, the gate_ function, adob_busy_release) */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    AdobGate *g = adob_busy_take(c, "fmi2SetDebugLogging");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetDebugLogging(c, loggingOn, nCategories, categories));
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    AdobGate *g = adob_busy_take(c, "fmi2SetupExperiment");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetupExperiment(c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    AdobGate *g = adob_busy_take(c, "fmi2EnterInitializationMode");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_EnterInitializationMode(c));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    AdobGate *g = adob_busy_take(c, "fmi2ExitInitializationMode");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_ExitInitializationMode(c));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    AdobGate *g = adob_busy_take(c, "fmi2Terminate");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_Terminate(c));
}

fmi2Status fmi2Reset(fmi2Component c) {
    AdobGate *g = adob_busy_take(c, "fmi2Reset");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_Reset(c));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2SetReal");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetReal(c, vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2SetInteger");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetInteger(c, vr, nvr, value));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2SetBoolean");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetBoolean(c, vr, nvr, value));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2SetString");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetString(c, vr, nvr, value));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    AdobGate *g = adob_busy_take(c, "fmi2GetFMUstate");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetFMUstate(c, s));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    AdobGate *g = adob_busy_take(c, "fmi2SetFMUstate");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetFMUstate(c, s));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    AdobGate *g = adob_busy_take(c, "fmi2FreeFMUstate");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_FreeFMUstate(c, s));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    AdobGate *g = adob_busy_take(c, "fmi2SerializedFMUstateSize");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SerializedFMUstateSize(c, s, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    AdobGate *g = adob_busy_take(c, "fmi2SerializeFMUstate");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SerializeFMUstate(c, s, bytes, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    AdobGate *g = adob_busy_take(c, "fmi2DeSerializeFMUstate");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_DeSerializeFMUstate(c, bytes, size, s));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    AdobGate *g = adob_busy_take(c, "fmi2DoStep");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_DoStep(c, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    AdobGate *g = adob_busy_take(c, "fmi2CancelStep");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_CancelStep(c));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    AdobGate *g = adob_busy_take(c, "fmi2GetDirectionalDerivative");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetDirectionalDerivative(c, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown));
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2SetRealInputDerivatives");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_SetRealInputDerivatives(c, vr, nvr, order, value));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2GetRealOutputDerivatives");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetRealOutputDerivatives(c, vr, nvr, order, value));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    AdobGate *g = adob_busy_take(c, "fmi2GetStatus");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetStatus(c, s, value));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    AdobGate *g = adob_busy_take(c, "fmi2GetRealStatus");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetRealStatus(c, s, value));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    AdobGate *g = adob_busy_take(c, "fmi2GetIntegerStatus");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetIntegerStatus(c, s, value));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    AdobGate *g = adob_busy_take(c, "fmi2GetBooleanStatus");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetBooleanStatus(c, s, value));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    AdobGate *g = adob_busy_take(c, "fmi2GetStringStatus");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetStringStatus(c, s, value));
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2GetReal");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetReal(c, vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2GetInteger");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetInteger(c, vr, nvr, value));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2GetBoolean");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetBoolean(c, vr, nvr, value));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    AdobGate *g = adob_busy_take(c, "fmi2GetString");
    return g == NULL ? fmi2Error : adob_busy_release(g, gate_GetString(c, vr, nvr, value));
}
