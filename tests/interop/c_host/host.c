/*
 * Minimal FMI 2.0 Co-Simulation host: dlopen the FMU binary and call the fmi2 functions. No Python anywhere.
 * Compiles for linux64 (gcc, -ldl -lpthread) and for win64 (MinGW-w64: binaries/win64/<id>.dll, see fmu_dl.h).
 *
 * usage: host <fmu_dir> <modelIdentifier> <guid> <n_steps> <step_size>
 *             [--set VR=VALUE]... [--get VR[,VR...]] [--instances K] [--trace] [--state-check] [--logging]
 *             [--threaded] [--also DIR:IDENT:GUID:VR[,VR...]]
 *             [--inputs VR[,VR...]=FILE] [--save-state K=FILE] [--load-state K=FILE]
 *             [--int VR=INT]... [--bool VR=0|1]... [--str VR=TEXT]...   (at initialisation, like --set)
 *
 * --threaded: each instance does its doSteps in its own thread, all concurrently (instantiated in main).
 * --also: a second FMU loaded in the same process after the first one's instances exist, stepped alongside;
 *         its reals VR... are printed as "also <ident> <v1> ...".
 * --inputs: FILE holds n_steps rows of one little-endian float64 per VR (raw bytes, no text parsing); row i is set
 *         on every instance before doStep i.
 * --save-state: after K doSteps (K = the first step: right after loading), instance 0's FMU state is taken,
 *         serialized and written to FILE (raw bytes).
 * --load-state: after initialisation, every instance deserializes FILE and sets that state; stepping then starts
 *         at step K (t = K h), for the steps K .. n_steps - 1.
 *
 * Output (stdout): "LOG ..." lines from the logger; with --trace "step <k> <t> <v1> <v2> ..." after each doStep;
 * at the end "final <instance> <v1> ..." (%.17g) and "state_check <0|1>" when asked.
 * Exit code: 0 ok, 2 fmi2Instantiate returned NULL, 3 an fmi2 call failed, 4 usage/loading error.
 */
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_dl.h"

#define MAXV 64
#define MAXI 8

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char buf[16384];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    printf("LOG %s status=%d category=%s: %s\n", name ? name : "?", (int)status, category ? category : "", buf);
    fflush(stdout);
}

#define LOAD(name)                                                                                              \
    fmi2##name##TYPE *name = (fmi2##name##TYPE *)fmu_lib_sym(h, "fmi2" #name);                                       \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); return 4; }

typedef struct {
    fmi2DoStepTYPE *DoStep;
    fmi2Component c;
    int n;
    double h;
    int status;
} step_job;

static void *step_thread(void *arg) {
    step_job *j = arg;
    for (int i = 0; i < j->n && j->status <= fmi2Warning; ++i) j->status = j->DoStep(j->c, i * j->h, j->h, fmi2True);
    return NULL;
}

#define CHECK(call)                                                                                             \
    do {                                                                                                        \
        fmi2Status s_ = (call);                                                                                 \
        if (s_ > fmi2Warning) { printf("error %s -> %d\n", #call, (int)s_); fflush(stdout); return 3; }         \
    } while (0)

/* the bytes of a file (malloc'd, *n of them), NULL if it cannot be read */
static unsigned char *read_file(const char *path, size_t *n) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    unsigned char *buf = NULL;
    size_t cap = 0, len = 0, got;
    do {
        if (len == cap) {
            unsigned char *more = realloc(buf, cap = cap ? 2 * cap : 1 << 16);
            if (!more) { free(buf); fclose(f); return NULL; }
            buf = more;
        }
        got = fread(buf + len, 1, cap - len, f);
        len += got;
    } while (got > 0);
    fclose(f);
    *n = len;
    return buf;
}

static int write_file(const char *path, const void *p, size_t n) {
    FILE *f = fopen(path, "wb");
    if (!f) return -1;
    int ok = fwrite(p, 1, n, f) == n;
    return fclose(f) == 0 && ok ? 0 : -1;
}

/* "K=FILE": K and the file name; -1 if malformed */
static int step_and_file(char *arg, int *k, const char **file) {
    char *eq = strchr(arg, '=');
    if (!eq) return -1;
    *eq = '\0';
    *k = atoi(arg);
    *file = eq + 1;
    return 0;
}

/* instance c's FMU state, serialized into path */
static int save_state(fmi2Component c, fmi2GetFMUstateTYPE *Get, fmi2SerializedFMUstateSizeTYPE *Size,
                      fmi2SerializeFMUstateTYPE *Ser, fmi2FreeFMUstateTYPE *Free, const char *path) {
    fmi2FMUstate st = NULL;
    size_t sz = 0;
    CHECK(Get(c, &st));
    CHECK(Size(c, st, &sz));
    fmi2Byte *bytes = malloc(sz);
    if (!bytes) return 4;
    CHECK(Ser(c, st, bytes, sz));
    CHECK(Free(c, &st));
    int rc = write_file(path, bytes, sz);
    free(bytes);
    if (rc) { printf("cannot write %s\n", path); return 4; }
    printf("saved_state %zu\n", sz);
    return 0;
}

/* deserialize the blob in path and set it as c's state */
static int load_state(fmi2Component c, fmi2DeSerializeFMUstateTYPE *DeSer, fmi2SetFMUstateTYPE *Set,
                      fmi2FreeFMUstateTYPE *Free, const char *path) {
    size_t sz = 0;
    unsigned char *bytes = read_file(path, &sz);
    if (!bytes) { printf("cannot read %s\n", path); return 4; }
    fmi2FMUstate st = NULL;
    fmi2Status s = DeSer(c, (const fmi2Byte *)bytes, sz, &st);
    free(bytes);
    CHECK(s);
    CHECK(Set(c, st));
    CHECK(Free(c, &st));
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: see source\n"); return 4; }
    const char *dir = argv[1], *ident = argv[2], *guid = argv[3];
    int n_steps = atoi(argv[4]);
    double h_step = atof(argv[5]);
    fmi2ValueReference set_vr[MAXV], get_vr[MAXV];
    double set_val[MAXV];
    size_t n_set = 0, n_get = 0;
    int n_inst = 1, trace = 0, state_check = 0, logging = 0, threaded = 0;
    char *also = NULL;
    fmi2ValueReference in_vr[MAXV];
    size_t in_n = 0, in_bytes = 0;
    unsigned char *in_raw = NULL;
    int save_at = -1, first = 0;
    fmi2ValueReference int_vr[MAXV], bool_vr[MAXV], str_vr[MAXV];
    fmi2Integer int_val[MAXV];
    fmi2Boolean bool_val[MAXV];
    fmi2String str_val[MAXV];
    size_t n_int = 0, n_bool = 0, n_str = 0;
    const char *save_file = NULL, *load_file = NULL;
    for (int i = 6; i < argc; ++i) {
        if (strcmp(argv[i], "--set") == 0 && i + 1 < argc) {
            unsigned vr; double v;
            if (sscanf(argv[++i], "%u=%lf", &vr, &v) != 2) return 4;
            set_vr[n_set] = vr; set_val[n_set++] = v;
        } else if ((strcmp(argv[i], "--int") == 0 || strcmp(argv[i], "--bool") == 0) && i + 1 < argc) {
            unsigned vr; int x;
            int is_int = argv[i][2] == 'i';
            if (sscanf(argv[++i], "%u=%d", &vr, &x) != 2 || n_int >= MAXV || n_bool >= MAXV) return 4;
            if (is_int) int_vr[n_int] = vr, int_val[n_int++] = x;
            else bool_vr[n_bool] = vr, bool_val[n_bool++] = x ? fmi2True : fmi2False;
        } else if (strcmp(argv[i], "--str") == 0 && i + 1 < argc) {
            char *eq = strchr(argv[++i], '=');
            if (!eq || n_str >= MAXV) return 4;
            *eq = '\0';
            str_vr[n_str] = (unsigned)atoi(argv[i]), str_val[n_str++] = eq + 1;
        } else if (strcmp(argv[i], "--get") == 0 && i + 1 < argc) {
            char *s = argv[++i], *tok;
            for (tok = strtok(s, ","); tok && n_get < MAXV; tok = strtok(NULL, ",")) get_vr[n_get++] = (unsigned)atoi(tok);
        } else if (strcmp(argv[i], "--instances") == 0 && i + 1 < argc) {
            n_inst = atoi(argv[++i]);
            if (n_inst < 1 || n_inst > MAXI) return 4;
        } else if (strcmp(argv[i], "--trace") == 0) trace = 1;
        else if (strcmp(argv[i], "--state-check") == 0) state_check = 1;
        else if (strcmp(argv[i], "--logging") == 0) logging = 1;
        else if (strcmp(argv[i], "--threaded") == 0) threaded = 1;
        else if (strcmp(argv[i], "--also") == 0 && i + 1 < argc) also = argv[++i];
        else if (strcmp(argv[i], "--inputs") == 0 && i + 1 < argc) {
            char *s = argv[++i], *eq = strchr(s, '='), *tok;
            if (!eq) return 4;
            *eq = '\0';
            for (tok = strtok(s, ","); tok && in_n < MAXV; tok = strtok(NULL, ",")) in_vr[in_n++] = (unsigned)atoi(tok);
            in_raw = read_file(eq + 1, &in_bytes);
            if (!in_raw) { printf("cannot read %s\n", eq + 1); return 4; }
        } else if (strcmp(argv[i], "--save-state") == 0 && i + 1 < argc) {
            if (step_and_file(argv[++i], &save_at, &save_file)) return 4;
        } else if (strcmp(argv[i], "--load-state") == 0 && i + 1 < argc) {
            if (step_and_file(argv[++i], &first, &load_file)) return 4;
        } else { fprintf(stderr, "bad argument %s\n", argv[i]); return 4; }
    }

    if (in_n && in_bytes != (size_t)n_steps * in_n * 8) {
        printf("inputs: %zu bytes, not %d steps x %zu float64\n", in_bytes, n_steps, in_n);
        return 4;
    }
    if ((in_n || load_file) && state_check) { fprintf(stderr, "--state-check replays without inputs\n"); return 4; }
    char lib[4096], res[4200];
    snprintf(lib, sizeof lib, "%s/binaries/" FMU_PLATFORM "/%s" FMU_LIB_SUFFIX, dir, ident);
    snprintf(res, sizeof res, "file://%s/resources", dir);
    fmu_lib h = fmu_lib_open(lib);
    if (!h) { printf("dlopen failed: %s\n", fmu_lib_error()); return 4; }
    LOAD(GetTypesPlatform) LOAD(GetVersion) LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetupExperiment)
    LOAD(EnterInitializationMode) LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(DoStep) LOAD(GetReal)
    LOAD(SetReal) LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate) LOAD(SerializedFMUstateSize)
    LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(SetInteger) LOAD(SetBoolean) LOAD(SetString)
    printf("types_platform %s version %s\n", GetTypesPlatform(), GetVersion());
    fflush(stdout);

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c[MAXI];
    for (int k = 0; k < n_inst; ++k) {
        char name[32];
        snprintf(name, sizeof name, "inst%d", k);
        c[k] = Instantiate(name, fmi2CoSimulation, guid, res, &cb, fmi2False, logging ? fmi2True : fmi2False);
        if (!c[k]) { printf("instantiate returned NULL\n"); fflush(stdout); return 2; }
        CHECK(SetupExperiment(c[k], fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(EnterInitializationMode(c[k]));
        if (n_set) CHECK(SetReal(c[k], set_vr, n_set, set_val));
        if (n_int) CHECK(SetInteger(c[k], int_vr, n_int, int_val));
        if (n_bool) CHECK(SetBoolean(c[k], bool_vr, n_bool, bool_val));
        if (n_str) CHECK(SetString(c[k], str_vr, n_str, str_val));
        CHECK(ExitInitializationMode(c[k]));
        if (load_file) {
            int rc = load_state(c[k], DeSerializeFMUstate, SetFMUstate, FreeFMUstate, load_file);
            if (rc) return rc;
        }
    }
    /* optional second FMU in the same process */
    fmi2Component ac = NULL;
    fmi2DoStepTYPE *aDoStep = NULL;
    fmi2GetRealTYPE *aGetReal = NULL;
    fmi2TerminateTYPE *aTerminate = NULL;
    fmi2FreeInstanceTYPE *aFree = NULL;
    fmi2ValueReference a_vr[MAXV];
    size_t a_n = 0;
    char *a_ident = NULL;
    if (also) {
        char *a_dir = strtok(also, ":");
        a_ident = strtok(NULL, ":");
        char *a_guid = strtok(NULL, ":"), *a_vrs = strtok(NULL, ":");
        if (!a_dir || !a_ident || !a_guid || !a_vrs) return 4;
        for (char *t2 = strtok(a_vrs, ","); t2 && a_n < MAXV; t2 = strtok(NULL, ",")) a_vr[a_n++] = (unsigned)atoi(t2);
        char alib[4096], ares[4200];
        snprintf(alib, sizeof alib, "%s/binaries/" FMU_PLATFORM "/%s" FMU_LIB_SUFFIX, a_dir, a_ident);
        snprintf(ares, sizeof ares, "file://%s/resources", a_dir);
        fmu_lib ah = fmu_lib_open(alib);
        if (!ah) { printf("also dlopen failed: %s\n", fmu_lib_error()); return 4; }
        fmi2InstantiateTYPE *aInst = (fmi2InstantiateTYPE *)fmu_lib_sym(ah, "fmi2Instantiate");
        fmi2SetupExperimentTYPE *aSetup = (fmi2SetupExperimentTYPE *)fmu_lib_sym(ah, "fmi2SetupExperiment");
        fmi2EnterInitializationModeTYPE *aEnter = (fmi2EnterInitializationModeTYPE *)fmu_lib_sym(ah, "fmi2EnterInitializationMode");
        fmi2ExitInitializationModeTYPE *aExit = (fmi2ExitInitializationModeTYPE *)fmu_lib_sym(ah, "fmi2ExitInitializationMode");
        aDoStep = (fmi2DoStepTYPE *)fmu_lib_sym(ah, "fmi2DoStep");
        aGetReal = (fmi2GetRealTYPE *)fmu_lib_sym(ah, "fmi2GetReal");
        aTerminate = (fmi2TerminateTYPE *)fmu_lib_sym(ah, "fmi2Terminate");
        aFree = (fmi2FreeInstanceTYPE *)fmu_lib_sym(ah, "fmi2FreeInstance");
        if (!aInst || !aSetup || !aEnter || !aExit || !aDoStep || !aGetReal || !aTerminate || !aFree) return 4;
        ac = aInst("also", fmi2CoSimulation, a_guid, ares, &cb, fmi2False, fmi2False);
        if (!ac) { printf("also instantiate returned NULL\n"); return 2; }
        CHECK(aSetup(ac, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(aEnter(ac));
        CHECK(aExit(ac));
    }

    double v[MAXV];
    double t = first * h_step;
    if (save_at == first) {
        int rc = save_state(c[0], GetFMUstate, SerializedFMUstateSize, SerializeFMUstate, FreeFMUstate, save_file);
        if (rc) return rc;
    }
    if (threaded) {
        pthread_t th[MAXI];
        step_job jobs[MAXI];
        for (int k = 0; k < n_inst; ++k) {
            jobs[k] = (step_job){DoStep, c[k], n_steps, h_step, fmi2OK};
            pthread_create(&th[k], NULL, step_thread, &jobs[k]);
        }
        for (int k = 0; k < n_inst; ++k) {
            pthread_join(th[k], NULL);
            if (jobs[k].status > fmi2Warning) { printf("error threaded doStep -> %d\n", jobs[k].status); return 3; }
        }
        n_steps = 0; /* done */
        state_check = 0;
    }
    fmi2FMUstate mid = NULL;
    double at_end[MAXV];
    int mid_step = n_steps / 2;
    double t_mid = 0.0;
    for (int i = first; i < n_steps; ++i) {
        if (state_check && i == mid_step) { CHECK(GetFMUstate(c[0], &mid)); t_mid = t; }
        if (in_n) {
            double u[MAXV];
            memcpy(u, in_raw + (size_t)i * in_n * 8, in_n * 8); /* little-endian, as the machines here */
            for (int k = 0; k < n_inst; ++k) CHECK(SetReal(c[k], in_vr, in_n, u));
        }
        for (int k = 0; k < n_inst; ++k) CHECK(DoStep(c[k], t, h_step, fmi2True));
        if (ac) CHECK(aDoStep(ac, t, h_step, fmi2True));
        t = (i + 1) * h_step;
        if (trace) {
            for (int k = 0; k < n_inst; ++k) {
                CHECK(GetReal(c[k], get_vr, n_get, v));
                printf("step %d inst%d %.17g", i + 1, k, t);
                for (size_t j = 0; j < n_get; ++j) printf(" %.17g", v[j]);
                printf("\n");
            }
        }
        if (save_at == i + 1) {
            int rc = save_state(c[0], GetFMUstate, SerializedFMUstateSize, SerializeFMUstate, FreeFMUstate, save_file);
            if (rc) return rc;
        }
    }
    free(in_raw);
    for (int k = 0; k < n_inst; ++k) {
        CHECK(GetReal(c[k], get_vr, n_get, v));
        printf("final inst%d", k);
        for (size_t j = 0; j < n_get; ++j) printf(" %.17g", v[j]);
        printf("\n");
        if (k == 0) memcpy(at_end, v, sizeof v);
    }
    if (state_check && mid) {
        /* replay the second half from the saved state, then from a serialised copy of it */
        int ok = 1;
        for (int pass = 0; pass < 2; ++pass) {
            if (pass == 0) CHECK(SetFMUstate(c[0], mid));
            else {
                size_t sz = 0;
                CHECK(SerializedFMUstateSize(c[0], mid, &sz));
                fmi2Byte *bytes = malloc(sz);
                CHECK(SerializeFMUstate(c[0], mid, bytes, sz));
                fmi2FMUstate copy = NULL;
                CHECK(DeSerializeFMUstate(c[0], bytes, sz, &copy));
                free(bytes);
                CHECK(SetFMUstate(c[0], copy));
                CHECK(FreeFMUstate(c[0], &copy));
            }
            t = t_mid;
            for (int i = mid_step; i < n_steps; ++i) {
                CHECK(DoStep(c[0], t, h_step, fmi2False));
                t = (i + 1) * h_step;
            }
            CHECK(GetReal(c[0], get_vr, n_get, v));
            for (size_t j = 0; j < n_get; ++j) if (v[j] != at_end[j]) ok = 0;
        }
        CHECK(FreeFMUstate(c[0], &mid));
        printf("state_check %d\n", ok);
    }
    if (ac) {
        CHECK(aGetReal(ac, a_vr, a_n, v));
        printf("also %s", a_ident);
        for (size_t j = 0; j < a_n; ++j) printf(" %.17g", v[j]);
        printf("\n");
        CHECK(aTerminate(ac));
        aFree(ac);
    }
    for (int k = 0; k < n_inst; ++k) {
        CHECK(Terminate(c[k]));
        FreeInstance(c[k]);
    }
    printf("done\n");
    fflush(stdout);
    return 0;
}
