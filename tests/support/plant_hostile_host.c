/* A hostile host of the plant FMU (DoublePendulum): compiled into one program with the FMU's own sources
 * (sources/fmi2_glue.c of the built FMU, which includes variables.c and model.c) by
 * tests/plant/test_hostile_host.py, plainly and with -fsanitize=address,undefined. Each scenario
 * (argv[1]) does what an FMI 2.0 host must not do or what fmpy cannot express (another instance's or a freed
 * FMU-state handle, a double free, states left at fmi2FreeInstance) or what the plant must refuse (crafted
 * state blobs, resealed with this file's own FNV-1a; steps at large t; Model Exchange derivatives that
 * overflow; a state moved between the plant's ME and CS instances), and checks every answer: a line
 * "FAIL <what>" per broken expectation, exit status 1 if any, 0 and "PASS <scenario>" otherwise.
 *
 * Only the public fmi2 functions, the value references of variables.h, the Snapshot type and
 * SERIAL_HEADER of fmi2_glue.c are used (they exist in every build since the state format v1), so the
 * same program runs against an older build and shows its defects. */
#include "fmi2_glue.c"
#include <pthread.h>

static int failures = 0;
static char last_message[2048];
static int messages = 0;

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String cat, fmi2String m, ...) {
    (void)e, (void)n, (void)s, (void)cat;
    snprintf(last_message, sizeof last_message, "%s", m);
    messages++;
}

static void expect(int cond, const char *what, const char *detail, int line) {
    if (cond) return;
    printf("FAIL %s%s (line %d; last message: %s)\n", what, detail, line, last_message);
    failures++;
}

#define EXPECT(cond, what) expect((cond) != 0, (what), "", __LINE__)

/* the call returned fmi2Error and logged a message containing fragment */
#define REFUSED(status, fragment, what)                                                             \
    do {                                                                                            \
        int before_ = messages;                                                                     \
        last_message[0] = '\0';                                                                     \
        fmi2Status st_ = (status);                                                                  \
        expect(st_ == fmi2Error, (what), ": fmi2Error", __LINE__);                                  \
        expect(messages > before_ && strstr(last_message, (fragment)) != NULL, (what), ": message", __LINE__); \
    } while (0)

static fmi2CallbackFunctions CB = {logger, calloc, free, NULL, NULL};

static fmi2Component instance(const char *name, fmi2Type type) {
    fmi2Component c = fmi2Instantiate(name, type, MODEL_GUID, "", &CB, fmi2False, fmi2False);
    if (!c) { printf("FAIL fmi2Instantiate %s\n", name); exit(1); }
    return c;
}

static void set1(fmi2Component c, fmi2ValueReference vr, double v) {
    if (fmi2SetReal(c, &vr, 1, &v) != fmi2OK) { printf("FAIL setting %u = %g: %s\n", vr, v, last_message); exit(1); }
}

static double get1(fmi2Component c, fmi2ValueReference vr) {
    double v = -12345.0;
    fmi2GetReal(c, &vr, 1, &v);
    return v;
}

static void init(fmi2Component c, double start) {
    fmi2SetupExperiment(c, fmi2False, 0.0, start, fmi2False, 0.0);
    fmi2EnterInitializationMode(c);
    set1(c, vr_theta1_0, 0.4);
    if (fmi2ExitInitializationMode(c) != fmi2OK) { printf("FAIL init: %s\n", last_message); exit(1); }
}

/* an initialised CS instance after k steps of 0.01 s */
static fmi2Component stepped(const char *name, int k) {
    fmi2Component c = instance(name, fmi2CoSimulation);
    init(c, 0.0);
    for (int i = 0; i < k; i++) fmi2DoStep(c, i * 0.01, 0.01, fmi2True);
    return c;
}

/* ---------------------------------------------------------------- handles */

static void scenario_foreign_handles(void) {
    fmi2Component a = stepped("a", 10), b = stepped("b", 20), me = instance("me", fmi2ModelExchange);
    fmi2FMUstate sa = NULL, sb = NULL, sme = NULL;
    EXPECT(fmi2GetFMUstate(a, &sa) == fmi2OK && fmi2GetFMUstate(b, &sb) == fmi2OK, "own states");
    EXPECT(fmi2GetFMUstate(me, &sme) == fmi2OK, "ME state");
    /* another FMU's state object: 24 bytes, as the controllers' handles are */
    unsigned char *other = calloc(1, 24), copy[24];
    memset(other, 0x5a, 24);
    memcpy(copy, other, 24);
    fmi2FMUstate h = other;
    REFUSED(fmi2GetFMUstate(b, &h), "not an FMU state of this instance", "GetFMUstate into another FMU's object");
    EXPECT(h == other && memcmp(other, copy, 24) == 0, "another FMU's object left untouched");
    REFUSED(fmi2SetFMUstate(b, other), "not an FMU state of this instance", "SetFMUstate of another FMU's object");
    h = other;
    REFUSED(fmi2FreeFMUstate(b, &h), "not an FMU state of this instance", "FreeFMUstate of another FMU's object");
    EXPECT(h == other, "the host's pointer kept");
    size_t size = 0;
    REFUSED(fmi2SerializedFMUstateSize(b, other, &size), "not an FMU state", "SerializedFMUstateSize of a foreign");
    fmi2Byte buf[4096];
    REFUSED(fmi2SerializeFMUstate(b, other, buf, sizeof buf), "not an FMU state", "SerializeFMUstate of a foreign");
    free(other); /* still ours: the FMU did not free it */
    /* another instance's state: refused in b and in the ME instance; a and b keep their own */
    double tb = -1.0, ta = -1.0;
    fmi2GetRealStatus(b, fmi2LastSuccessfulTime, &tb);
    REFUSED(fmi2SetFMUstate(b, sa), "not an FMU state of this instance", "SetFMUstate of another instance's");
    REFUSED(fmi2SetFMUstate(me, sa), "not an FMU state of this instance", "ME: SetFMUstate of a CS instance's");
    REFUSED(fmi2SetFMUstate(a, sme), "not an FMU state of this instance", "CS: SetFMUstate of an ME instance's");
    h = sa;
    REFUSED(fmi2GetFMUstate(b, &h), "not an FMU state of this instance", "GetFMUstate into another instance's");
    h = sa;
    REFUSED(fmi2FreeFMUstate(b, &h), "not an FMU state of this instance", "FreeFMUstate of another instance's");
    double tb2 = -2.0;
    fmi2GetRealStatus(b, fmi2LastSuccessfulTime, &tb2);
    EXPECT(tb2 == tb, "b's time unchanged by the refused calls");
    EXPECT(fmi2DoStep(a, 0.1, 0.01, fmi2True) == fmi2OK, "a steps on");
    EXPECT(fmi2SetFMUstate(a, sa) == fmi2OK, "a's own state still good");
    fmi2GetRealStatus(a, fmi2LastSuccessfulTime, &ta);
    EXPECT(fabs(ta - 0.1) < 1e-12, "a back at t = 0.1 s");
    /* freed handles */
    fmi2FMUstate freed = sa;
    EXPECT(fmi2FreeFMUstate(a, &sa) == fmi2OK && sa == NULL, "free a's state");
    REFUSED(fmi2SetFMUstate(a, freed), "already freed", "SetFMUstate of a freed state");
    REFUSED(fmi2SerializedFMUstateSize(a, freed, &size), "already freed", "SerializedFMUstateSize of a freed state");
    h = freed;
    REFUSED(fmi2GetFMUstate(a, &h), "already freed", "GetFMUstate into a freed state");
    fmi2FreeFMUstate(b, &sb);
    fmi2FreeFMUstate(me, &sme);
    fmi2FreeInstance(a), fmi2FreeInstance(b), fmi2FreeInstance(me);
}

static void scenario_double_free(void) {
    fmi2Component a = stepped("a", 5);
    fmi2FMUstate s = NULL;
    fmi2GetFMUstate(a, &s);
    fmi2FMUstate again = s;
    EXPECT(fmi2FreeFMUstate(a, &s) == fmi2OK, "first free");
    REFUSED(fmi2FreeFMUstate(a, &again), "already freed", "second free of the same handle");
    fmi2FMUstate none = NULL;
    EXPECT(fmi2FreeFMUstate(a, &none) == fmi2OK, "freeing NULL is a no-op");
    EXPECT(fmi2DoStep(a, 0.05, 0.01, fmi2True) == fmi2OK, "the instance steps on");
    fmi2FreeInstance(a);
}

/* teardown orders: states left at fmi2FreeInstance (freed with it: no leak under LeakSanitizer), states
 * outliving fmi2Reset, states freed in another order than taken */
static void scenario_teardown(void) {
    fmi2Component a = stepped("a", 3), b = stepped("b", 3);
    fmi2FMUstate s[4] = {NULL, NULL, NULL, NULL};
    for (int i = 0; i < 4; i++) fmi2GetFMUstate(a, &s[i]);
    EXPECT(fmi2FreeFMUstate(a, &s[2]) == fmi2OK && fmi2FreeFMUstate(a, &s[0]) == fmi2OK, "free out of order");
    EXPECT(fmi2Reset(a) == fmi2OK, "reset");
    EXPECT(fmi2SetFMUstate(a, s[3]) == fmi2OK, "a state outlives fmi2Reset");
    EXPECT(fmi2DoStep(a, 0.03, 0.01, fmi2True) == fmi2OK, "steps on from the state");
    fmi2FreeInstance(a); /* s[1], s[3] still held: freed with the instance */
    fmi2FMUstate t = NULL;
    fmi2GetFMUstate(b, &t);
    fmi2Terminate(b);
    EXPECT(fmi2SetFMUstate(b, t) == fmi2OK, "set after terminate");
    fmi2FreeInstance(b);
}

/* ---------------------------------------------------------------- Model Exchange */

static void me_running(fmi2Component c) {
    fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    fmi2EnterInitializationMode(c);
}

static void scenario_me_derivatives(void) {
    double dx[N_STATES];
    fmi2Component c = instance("me", fmi2ModelExchange);
    me_running(c);
    set1(c, vr_tau1, 1e308);
    set1(c, vr_d_ext1, 1e308); /* tau1 + d_ext1 = inf */
    EXPECT(fmi2ExitInitializationMode(c) == fmi2Error, "exit with overflowing inputs refused");
    REFUSED(fmi2GetDerivatives(c, dx, N_STATES), "not both finite", "derivatives with tau1 = d_ext1 = 1e308");
    REFUSED(fmi2GetReal(c, (fmi2ValueReference[]){vr_alpha1}, 1, dx), "alpha1", "alpha1 with tau1 + d_ext1 = inf");
    set1(c, vr_d_ext1, -1e308);
    EXPECT(fmi2ExitInitializationMode(c) == fmi2OK, "exit with finite net torque");
    EXPECT(fmi2GetDerivatives(c, dx, N_STATES) == fmi2OK && isfinite(dx[2]), "finite derivatives");
    fmi2FreeInstance(c);

    c = instance("me", fmi2ModelExchange);
    me_running(c);
    set1(c, vr_b1, 1e306);
    set1(c, vr_omega1_0, 999.0); /* b1 omega1 = 1e309 */
    REFUSED(fmi2GetDerivatives(c, dx, N_STATES), "not both finite", "derivatives with b1 omega1 = 1e309 (init)");
    EXPECT(fmi2ExitInitializationMode(c) == fmi2Error, "exit refused");
    set1(c, vr_omega1_0, 0.0);
    EXPECT(fmi2ExitInitializationMode(c) == fmi2OK, "exit at omega1 = 0");
    fmi2EnterContinuousTimeMode(c);
    double x[N_STATES] = {0.0, 0.0, 999.0, 0.0};
    EXPECT(fmi2SetContinuousStates(c, x, N_STATES) == fmi2OK, "set omega1 = 999");
    REFUSED(fmi2GetDerivatives(c, dx, N_STATES), "not both finite", "derivatives with b1 omega1 = 1e309");
    x[2] = 1.0;
    fmi2SetContinuousStates(c, x, N_STATES);
    EXPECT(fmi2GetDerivatives(c, dx, N_STATES) == fmi2OK && isfinite(dx[2]), "finite again at omega1 = 1");
    fmi2FreeInstance(c);

    /* singular mass matrix at theta2 = 0 in initialization mode (lc1 = I1 = Jm1 = I2 = Jm2 = 0: det J =
     * m2^2 lc2^2 l1^2 sin^2 theta2, exactly 0 with these binary fractions), before the exit checks it */
    c = instance("me", fmi2ModelExchange);
    me_running(c);
    const fmi2ValueReference zero[] = {vr_lc1, vr_I1, vr_Jm1, vr_I2, vr_Jm2};
    const double zeros[] = {0, 0, 0, 0, 0};
    fmi2SetReal(c, zero, 5, zeros);
    set1(c, vr_m2, 1.0), set1(c, vr_l1, 1.0), set1(c, vr_l2, 1.0), set1(c, vr_lc2, 0.5), set1(c, vr_theta1_0, 0.3);
    REFUSED(fmi2GetDerivatives(c, dx, N_STATES), "singular mass matrix", "derivatives with a singular J in init");
    REFUSED(fmi2ExitInitializationMode(c), "singular", "exit with a singular J");
    set1(c, vr_I1, 0.01);
    EXPECT(fmi2GetDerivatives(c, dx, N_STATES) == fmi2OK && isfinite(dx[2]) && isfinite(dx[3]), "regular again");
    fmi2FreeInstance(c);
}

/* ---------------------------------------------------------------- state blobs */

static uint64_t host_fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 14695981039346656037u;
    for (size_t i = 0; i < n; i++) h = (h ^ p[i]) * 1099511628211u;
    return h;
}

/* a blob with the double at payload offset off replaced by v, resealed when the format has a checksum */
static size_t crafted(const fmi2Byte *blob, size_t n, fmi2Byte *out, size_t off, const void *v, size_t width) {
    memcpy(out, blob, n);
    memcpy(out + SERIAL_HEADER + off, v, width);
    if (memcmp(blob, "DPENDv1", 8) != 0) { /* v2 on: FNV-1a of everything before the last 8 bytes */
        uint64_t sum = host_fnv1a((const unsigned char *)out, n - 8);
        memcpy(out + n - 8, &sum, 8);
    }
    return n;
}

/* blob refused by fmi2DeSerializeFMUstate, or, if accepted, by fmi2SetFMUstate; never an fmi2OK doStep
 * without integrating */
static void refused_blob(fmi2Component c, const fmi2Byte *blob, size_t n, const char *fragment, const char *what) {
    fmi2FMUstate s = NULL;
    REFUSED(fmi2DeSerializeFMUstate(c, blob, n, &s), fragment, what);
    if (s) {
        fmi2SetFMUstate(c, s);
        fmi2FreeFMUstate(c, &s);
    }
}

static void scenario_crafted_blobs(void) {
    fmi2Component a = stepped("a", 10), b = stepped("b", 0);
    fmi2FMUstate s = NULL;
    size_t n = 0;
    fmi2GetFMUstate(a, &s);
    fmi2SerializedFMUstateSize(a, s, &n);
    fmi2Byte *blob = malloc(n), *bad = malloc(n);
    fmi2SerializeFMUstate(a, s, blob, n);
    const double nan = NAN, minus1 = -1.0, minus5 = -5.0, huge = 1e300, l_short = 0.01;
    const int32_t mode3 = M_INIT | M_STEP_COMPLETE;
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, md.x[0]), &nan, 8), "theta1 = nan", "theta1 = NaN");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, md.solver_step), &minus1, 8), "solver_step = -1",
                 "solver_step = -1");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, md.solver_step), &nan, 8), "solver_step = nan",
                 "solver_step = NaN");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, md.m1), &minus5, 8), "m1 = -5", "m1 = -5");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, md.tau2), &nan, 8), "tau2 = nan", "input NaN");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, md.l1), &l_short, 8), "lc1", "lc1 > l1");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, time), &huge, 8), "time = 1", "time = 1e300");
    refused_blob(b, bad, crafted(blob, n, bad, offsetof(Snapshot, mode), &mode3, 4), "mode", "two mode bits");
    /* a changed byte without resealing: the checksum */
    memcpy(bad, blob, n);
    bad[SERIAL_HEADER + offsetof(Snapshot, md.x[0])] ^= 1;
    refused_blob(b, bad, n, "checksum", "a flipped bit");
    /* the real blob still restores in another instance, bit for bit */
    fmi2FMUstate r = NULL;
    EXPECT(fmi2DeSerializeFMUstate(b, blob, n, &r) == fmi2OK && fmi2SetFMUstate(b, r) == fmi2OK, "real blob");
    EXPECT(get1(b, vr_theta1) == get1(a, vr_theta1), "theta1 restored bit for bit");
    /* solver_step = -1 accepted would make every doStep return fmi2OK without integrating: b must move */
    double before = get1(b, vr_omega1);
    EXPECT(fmi2DoStep(b, 0.1, 0.01, fmi2True) == fmi2OK && get1(b, vr_omega1) != before, "b integrates");
    fmi2FreeFMUstate(b, &r);
    fmi2FreeFMUstate(a, &s);
    free(blob), free(bad);
    fmi2FreeInstance(a), fmi2FreeInstance(b);
}

/* a state moved between the ME and the CS instance, through serialization */
static void scenario_me_cs_move(void) {
    fmi2Component cs = stepped("cs", 5), me = instance("me", fmi2ModelExchange);
    init(me, 0.0);
    fmi2FMUstate s = NULL, t = NULL;
    size_t n = 0, m = 0;
    fmi2GetFMUstate(cs, &s), fmi2SerializedFMUstateSize(cs, s, &n);
    fmi2GetFMUstate(me, &t), fmi2SerializedFMUstateSize(me, t, &m);
    fmi2Byte *bcs = malloc(n), *bme = malloc(m);
    fmi2SerializeFMUstate(cs, s, bcs, n), fmi2SerializeFMUstate(me, t, bme, m);
    fmi2FMUstate x = NULL, y = NULL;
    fmi2Status rx = fmi2DeSerializeFMUstate(me, bcs, n, &x);
    if (rx == fmi2OK) rx = fmi2SetFMUstate(me, x);
    EXPECT(rx == fmi2Error && strstr(last_message, "Co-Simulation"), "a CS state refused by the ME instance");
    REFUSED(fmi2DoStep(me, 0.05, 0.01, fmi2True), "not allowed", "the ME instance refuses fmi2DoStep");
    fmi2Status ry = fmi2DeSerializeFMUstate(cs, bme, m, &y);
    if (ry == fmi2OK) ry = fmi2SetFMUstate(cs, y);
    EXPECT(ry == fmi2Error && strstr(last_message, "Model Exchange"), "an ME state refused by the CS instance");
    double xs[N_STATES] = {0.1, 0.2, 0.3, 0.4};
    REFUSED(fmi2SetContinuousStates(cs, xs, N_STATES), "not allowed", "the CS instance refuses SetContinuousStates");
    EXPECT(fmi2DoStep(cs, 0.05, 0.01, fmi2True) == fmi2OK, "the CS instance steps on");
    if (x) fmi2FreeFMUstate(me, &x);
    if (y) fmi2FreeFMUstate(cs, &y);
    fmi2FreeFMUstate(cs, &s), fmi2FreeFMUstate(me, &t);
    free(bcs), free(bme);
    fmi2FreeInstance(cs), fmi2FreeInstance(me);
}

/* ---------------------------------------------------------------- time */

static double now(fmi2Component c) {
    double t = NAN;
    fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t);
    return t;
}

static void scenario_large_time(void) {
    const double h = 0.001;
    /* from t = 1e7 s: a step that skips one step is refused; 100 steps advance time by 0.1 s */
    fmi2Component c = instance("t7", fmi2CoSimulation);
    init(c, 1e7);
    EXPECT(fmi2DoStep(c, 1e7, h, fmi2True) == fmi2OK, "first step at 1e7 s");
    REFUSED(fmi2DoStep(c, 1e7 + 2 * h, h, fmi2True), "current time", "a step that skips one at 1e7 s");
    for (int k = 1; k < 100; k++) fmi2DoStep(c, 1e7 + k * h, h, fmi2True);
    EXPECT(fabs(now(c) - (1e7 + 0.1)) < 1e-6, "time advanced by 0.1 s from 1e7 s");
    fmi2FreeInstance(c);
    /* from t = 1e15 s (and 1e11 s, where h is below 64 ulp): refused with a message, or time advances */
    const double starts[] = {1e15, 1e11, 1e9};
    for (int i = 0; i < 3; i++) {
        c = instance("big", fmi2CoSimulation);
        last_message[0] = '\0';
        fmi2Status st = fmi2SetupExperiment(c, fmi2False, 0.0, starts[i], fmi2False, 0.0);
        if (st != fmi2OK) {
            EXPECT(strstr(last_message, "startTime") != NULL, "the refused start time is named");
        } else {
            fmi2EnterInitializationMode(c);
            fmi2ExitInitializationMode(c);
            double t = starts[i];
            int refused = 0;
            for (int k = 0; k < 10 && !refused; k++) {
                double before = now(c);
                st = fmi2DoStep(c, t, h, fmi2True);
                if (st != fmi2OK) {
                    refused = 1;
                    EXPECT(strstr(last_message, "resolution") != NULL, "a step below the resolution is named");
                } else {
                    EXPECT(now(c) > before, "an fmi2OK step advances time");
                    t = now(c);
                }
            }
            if (starts[i] == 1e9) EXPECT(!refused, "1 ms steps from 1e9 s work");
            if (starts[i] == 1e11) EXPECT(refused, "1 ms steps from 1e11 s are refused (64 ulp > 62.5 us)");
        }
        fmi2FreeInstance(c);
    }
}

/* ---------------------------------------------------------------- threads */

/* Two threads on one instance (FMI 2.0 forbids it; hosts do it): each takes, sets and frees its own states
 * while the other does. Calls may be refused ("called while another FMU-state function ... runs"), but
 * nothing crashes, leaks or corrupts the list of states. */
static fmi2Component shared;
static int thread_bad_status = 0;

static void *state_churn(void *arg) {
    (void)arg;
    for (int i = 0; i < 20000; i++) {
        fmi2FMUstate s = NULL;
        fmi2Status r = fmi2GetFMUstate(shared, &s);
        if (r != fmi2OK && r != fmi2Error) thread_bad_status = 1;
        if (r == fmi2OK) {
            fmi2SetFMUstate(shared, s);
            while (fmi2FreeFMUstate(shared, &s) != fmi2OK) continue; /* refused while the other thread is in */
        }
    }
    return NULL;
}

static void scenario_two_threads(void) {
    shared = stepped("shared", 3);
    pthread_t a, b;
    pthread_create(&a, NULL, state_churn, NULL);
    pthread_create(&b, NULL, state_churn, NULL);
    pthread_join(a, NULL);
    pthread_join(b, NULL);
    EXPECT(!thread_bad_status, "only fmi2OK or fmi2Error");
    fmi2FMUstate s = NULL;
    EXPECT(fmi2GetFMUstate(shared, &s) == fmi2OK && fmi2FreeFMUstate(shared, &s) == fmi2OK, "states work after");
    EXPECT(fmi2DoStep(shared, 0.03, 0.01, fmi2True) == fmi2OK, "the instance steps after");
    fmi2FreeInstance(shared);
}

int main(int argc, char **argv) {
    static const struct { const char *name; void (*run)(void); } SCENARIOS[] = {
        {"foreign_handles", scenario_foreign_handles}, {"double_free", scenario_double_free},
        {"teardown", scenario_teardown}, {"me_derivatives", scenario_me_derivatives},
        {"crafted_blobs", scenario_crafted_blobs}, {"me_cs_move", scenario_me_cs_move},
        {"large_time", scenario_large_time}, {"two_threads", scenario_two_threads}};
    for (size_t i = 0; i < sizeof SCENARIOS / sizeof SCENARIOS[0]; i++) {
        if (argc > 1 && strcmp(argv[1], "all") != 0 && strcmp(argv[1], SCENARIOS[i].name) != 0) continue;
        SCENARIOS[i].run();
        printf("%s %s\n", failures ? "FAILED" : "PASS", SCENARIOS[i].name);
        fflush(stdout);
    }
    return failures ? 1 : 0;
}
