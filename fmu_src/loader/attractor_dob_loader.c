/*
 * attractor_dob_loader.c -- native FMI 2.0 binary that makes a pythonfmu FMU load in hosts that are not Python.
 *
 * A pythonfmu binary leaves the Python C API unresolved (undefined _Py_NoneStruct at dlopen, pythonfmu issues
 * 202 and 206). This loader is installed as the FMU's binaries/linux64/<id>.so; pythonfmu's own library ships
 * beside it as binaries/linux64/<id>_pythonfmu.so. The loader links no Python at all. On the first
 * fmi2Instantiate it:
 *
 *   1. uses the Python already running in the host process, if any (Py_IsInitialized found by
 *      dlsym(RTLD_DEFAULT) and true), otherwise
 *   2. finds the Python recorded at build time in resources/attractor_dob_python.cfg, or the one named by the
 *      environment variables
 *          ATTRACTOR_DOB_PYTHON     path of a Python interpreter (e.g. /path/to/venv/bin/python) or of an
 *                                   environment directory containing bin/python3, any CPython 3.9+ shared
 *                                   build; its environment must have the packages listed as "require" in the cfg
 *                                   (none for the controller)
 *          ATTRACTOR_DOB_LIBPYTHON  path of the matching libpython3.X.so (optional: derived from the
 *                                   interpreter's installation when not given)
 *      dlopens libpython with RTLD_GLOBAL and initialises it isolated, with the environment's interpreter as its
 *      program name (so a venv's pyvenv.cfg is honoured and its site-packages are on sys.path); PYTHON*
 *      environment variables of the host and the user site directory are ignored, file names and stdio are
 *      UTF-8, signal handlers are not installed, and the GIL is released afterwards (pythonfmu takes it with
 *      PyGILState_Ensure in every call and does not initialise or finalise an interpreter it finds running). The
 *      interpreter lives until the process exits. The initialisation is the same for every Python version (see
 *      adob_start_python): the loader is compiled without Python's headers and depends on no version.
 *      In a host that already runs Python, ATTRACTOR_DOB_PYTHON is ignored (one interpreter per process); the
 *      log at fmi2Instantiate (logging on) says so.
 *   3. checks that the required modules import, dlopens <id>_pythonfmu.so and forwards every fmi2 function.
 *
 * The gate: the host talks to the FMI 2.0 gate of fmu_src/fmi2/ (adob_gate.c, compiled into this translation unit,
 * the same code as in the native controller FMU), which enters Python only for valid calls: it keeps each
 * instance's FMI state and checks every call against it and against the generated variable table (adob_vars.h,
 * written by harness/build/controller.py); this file is the gate's backend, the pythonfmu forwarder. At
 * fmi2Instantiate the backend also checks the resource location (a file URI, percent-decoded). A refused call
 * returns fmi2Error, logs why and changes nothing.
 *
 * Errors and logging: pythonfmu gets the loader's own logger (adob_trampoline) with logging always on; the gate
 * forwards warnings and errors to the host's logger whatever the host's logging setting, the rest by category. An
 * error the slave logs during a call (it never raises: pythonfmu would turn an exception into fmi2Fatal and
 * release its objects) makes the call fmi2Error; the slave's Integer error_status (cfg error_status_vr=) then
 * tells whether the instance's state is damaged (2: the error state) or the call was only refused (1).
 *
 * Pooling: pythonfmu re-executes the slave script at every fmi2Instantiate and leaks the class it makes; a freed
 * pythonfmu component is therefore reset and reused by the next fmi2Instantiate of the same resources
 * (adob_acquire, fmi2FreeInstance).
 *
 * FMU states: with state_module= in the cfg (the controller), a state is the bytes of the slave's documented
 * format, serialized by the loader and validated by <state_module>.check(blob) at fmi2DeSerializeFMUstate; the
 * host holds the loader's own small handle around it (adob_state).
 *
 * Exchange buffer: when the cfg has exchange_module=<module> (the controller: dobcore.fmu.exchange), right after
 * fmi2Instantiate and fmi2Reset the loader calls <module>.take() in the same thread, which gives the address and
 * length of the float64 block the new slave published there (its inputs and outputs, then a versioned header with
 * the value reference -> slot table; see dobcore/fmu/exchange.py). The loader checks the header against its own
 * variable table (adob_check_exchange); fmi2SetReal of inputs only and fmi2GetReal/GetBoolean of the described
 * variables only are then answered from that memory without entering Python; any other call is forwarded as
 * before. The component the
 * host sees is the loader's own small struct around pythonfmu's.
 *
 * fmi2GetTypesPlatform and fmi2GetVersion answer without Python. When Python cannot be found or started,
 * fmi2Instantiate returns NULL after logging (fmi2Error) what was looked for and how to point the FMU elsewhere.
 *
 * Sections: python_boot.c (finding and starting Python, pythonfmu's library), exchange_block.c (the fast path),
 * this file (instances and pooling, the backend). One translation unit.
 *
 * Build (done by harness/build/controller.py; no Python headers; adob_vars.h and fmu_src/fmi2/ on the path):
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmpy>/c-code -I<gate> -I<vars> attractor_dob_loader.c -o <id>.so
 *       -ldl -lpthread
 */

#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <dlfcn.h>
#include <glob.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <wchar.h>

#include "adob_gate.h"

#define ADOB_ENV_PYTHON "ATTRACTOR_DOB_PYTHON"
#define ADOB_ENV_LIBPYTHON "ATTRACTOR_DOB_LIBPYTHON"
#define ADOB_CFG_NAME "attractor_dob_python.cfg"
#define ADOB_REAL_SUFFIX "_pythonfmu.so"
#define ADOB_MAX_LIST 32

#include "python_boot.c"

/* ------------------------------------------------------------------------------------------------------------ */
/* instances: pythonfmu's components (pooled), the logger trampoline                                            */
/* ------------------------------------------------------------------------------------------------------------ */

#define ADOB_EX_VRS 256 /* value references that can be served from the exchange buffer */

/* One pythonfmu component, the backend's instance (AdobGate.be). pythonfmu re-executes the slave script at every
 * fmi2Instantiate and leaks the class it makes there (about 50 KB a time); fmi2Reset only makes a new slave
 * object. So a freed component is reset and kept for the next fmi2Instantiate of the same resources: the number
 * of pythonfmu instantiations is the peak number of live instances. pythonfmu logs through cb, whose environment
 * is this struct, to whichever host instance owns it. */
typedef struct adob_real_s {
    fmi2Component c;
    fmi2CallbackFunctions cb;
    AdobGate *owner; /* NULL while pooled */
    char resources[PATH_MAX + 8];
    struct adob_real_s *next;
    double *x; /* the slave's exchange buffer, NULL: forward everything */
    size_t nx;
    short real_slot[ADOB_EX_VRS]; /* -1: not in the buffer */
    unsigned char real_writable[ADOB_EX_VRS];
    short bool_slot[ADOB_EX_VRS];
    char exchange_refused[ADOB_MSG + 96]; /* why the slave's block was refused ("": taken, or none offered) */
    unsigned char *scratch; /* pythonfmu's own serialized state (no state_module), for the gate to copy */
    double time;            /* fmi2LastSuccessfulTime (with state_module: the state format tells a state's time) */
    size_t scratch_len;
} adob_real;

#define REAL(g) ((adob_real *)(g)->be)

/* the slave's error_status values: 1 = the call was refused and changed nothing, 2 = the state is damaged */
#define ADOB_DAMAGED 2

static adob_real *g_pool = NULL; /* freed components, ready for reuse (g_lock) */

/* pythonfmu's logger: its message is already formatted (it passes no arguments) */
static void adob_trampoline(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                            fmi2String message, ...) {
    (void)name;
    adob_real *r = (adob_real *)env;
    AdobGate *w = r ? r->owner : NULL;
    if (w == NULL) return;
    adob_gate_log(w, status, category, message ? message : "");
}

#include "exchange_block.c"

/* ---------------------------------------------------------------- resource location */

static int adob_hex(int ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* the path part of a file URI (file:///path, file:/path, file://localhost/path) or an absolute path; NULL if none */
static const char *adob_uri_path_part(const char *p) {
    if (strncmp(p, "file://localhost/", 17) == 0) return p + 16;
    if (strncmp(p, "file:///", 8) == 0) return p + 7;
    if (strncmp(p, "file:/", 6) == 0) return p + 5;
    return p[0] == '/' ? p : NULL;
}

/* fmuResourceLocation (a file URI, percent-encoded as RFC 3986 wants) -> a plain path; 0 on success */
static int adob_uri_to_path(const char *uri, char *out, size_t n) {
    const char *p = adob_uri_path_part(uri);
    if (p == NULL) return -1;
    size_t j = 0;
    for (; *p != '\0'; ++p) {
        int ch = (unsigned char)*p;
        if (ch == '%') {
            int hi = adob_hex((unsigned char)p[1]), lo = hi < 0 ? -1 : adob_hex((unsigned char)p[2]);
            if (hi < 0 || lo < 0) return -1;
            ch = hi * 16 + lo;
            p += 2;
            if (ch == 0) return -1;
        }
        if (j + 1 >= n) return -1;
        out[j++] = (char)ch;
    }
    out[j] = '\0';
    while (j > 1 && out[j - 1] == '/') out[--j] = '\0';
    return 0;
}

/* A location pythonfmu reads correctly: it strips "file://" and turns "%20" into a space, nothing else. A path
 * holding "%20" itself is reached through a symbolic link in a private temporary folder. */
static int adob_location_for_pythonfmu(const char *path, char *out, size_t n) {
    if (strstr(path, "%20") == NULL) {
        snprintf(out, n, "file://%s", path);
        return 0;
    }
    char dir[] = "/tmp/adob-resources-XXXXXX";
    if (mkdtemp(dir) == NULL) return -1;
    char link[sizeof dir + 16];
    snprintf(link, sizeof link, "%s/resources", dir);
    if (symlink(path, link) != 0) return -1;
    snprintf(out, n, "file://%s", link);
    return 0;
}

/* ---------------------------------------------------------------- life cycle */

/* the FMU's resources folder from fmuResourceLocation into path; 0, or -1 after logging why */
static int adob_resource_path(AdobGate *g, fmi2String location, char *path, size_t n) {
    /* a proper URI is percent-decoded; some hosts pass the path unencoded: then a '%' in it is literal */
    struct stat st;
    int found = location != NULL && adob_uri_to_path(location, path, n) == 0 && stat(path, &st) == 0 &&
                S_ISDIR(st.st_mode);
    const char *raw = location ? adob_uri_path_part(location) : NULL;
    if (!found && raw != NULL && strlen(raw) < n && stat(raw, &st) == 0 && S_ISDIR(st.st_mode)) {
        adob_strlcpy(path, raw, n);
        found = 1;
    }
    if (!found) {
        adob_gate_error(g, "fmi2Instantiate: fmuResourceLocation '%s' is not a file URI of an existing folder "
                        "(the FMU's resources)", location ? location : "(null)");
        return -1;
    }
    return 0;
}

/* A pythonfmu component for w: a pooled one of the same resources (reset when it was freed), else a new one.
 * g_lock held. */
static adob_real *adob_acquire(AdobGate *w, const char *path, fmi2String guid, fmi2Boolean visible) {
    for (adob_real **pp = &g_pool; *pp != NULL; pp = &(*pp)->next) {
        if (strcmp((*pp)->resources, path) == 0) {
            adob_real *r = *pp;
            *pp = r->next;
            r->next = NULL;
            r->owner = w;
            /* made by the reset at the last fmi2FreeInstance, when no host instance could be told */
            if (r->exchange_refused[0] != '\0') adob_gate_log(w, fmi2Warning, "logStatusWarning", r->exchange_refused);
            return r;
        }
    }
    char location[PATH_MAX + 64];
    if (adob_location_for_pythonfmu(path, location, sizeof location) != 0) {
        adob_gate_error(w, "fmi2Instantiate: cannot make a temporary link to the resources '%s'", path);
        return NULL;
    }
    adob_real *r = calloc(1, sizeof *r);
    if (r == NULL) return NULL;
    r->cb.logger = adob_trampoline;
    r->cb.allocateMemory = calloc;
    r->cb.freeMemory = free;
    r->cb.componentEnvironment = r;
    r->owner = w;
    adob_strlcpy(r->resources, path, sizeof r->resources);
    /* pythonfmu logs only with logging on: keep it on and filter here (errors always reach the host) */
    r->c = real.Instantiate(w->name, fmi2CoSimulation, guid, location, &r->cb, visible, fmi2True);
    /* pythonfmu keeps a global std::shared_ptr<PyState> that both its static destructor and its
     * __attribute__((destructor)) reset at process exit: the second reset touches freed memory. Its PyState does
     * nothing when Python is already running, as it always is here, so drop it right away through pythonfmu's own
     * finalizePythonInterpreter(): both exit-time resets are then no-ops. */
    if (g_real_finalize != NULL) g_real_finalize();
    if (r->c == NULL) {
        free(r);
        return NULL;
    }
    adob_take_exchange(r);
    return r;
}

/* Python ready (started once, under g_lock), the resources found, a new or pooled pythonfmu component */
static int lb_instantiate(AdobGate *g, fmi2String location, fmi2Boolean visible) {
    char err[ADOB_MSG], path[PATH_MAX];
    int state;
    pthread_mutex_lock(&g_lock);
    if (g_state != ADOB_READY && !(g_state == ADOB_FAILED && g_failure_is_final)) {
        g_state = adob_prepare(g_error, sizeof g_error) == 0 ? ADOB_READY : ADOB_FAILED;
    }
    state = g_state;
    adob_strlcpy(err, g_error, sizeof err);
    pthread_mutex_unlock(&g_lock);
    if (adob_resource_path(g, location, path, sizeof path) != 0) return -1;
    if (state != ADOB_READY) {
        adob_gate_error(g, "%s", err);
        return -1;
    }
    adob_gate_log(g, fmi2OK, "logEvents", g_info);
    g->defer++; /* no lock held while the host's logger runs: it may call any FMI function */
    pthread_mutex_lock(&g_lock);
    g->be = adob_acquire(g, path, ADOB_GUID, visible);
    pthread_mutex_unlock(&g_lock);
    g->defer--;
    adob_gate_flush(g);
    if (g->be != NULL) REAL(g)->time = 0.0;
    return g->be != NULL ? 0 : -1;
}

/* A freed component is reset (a new, empty slave) and pooled; one whose Python side failed is dropped without
 * pythonfmu's fmi2FreeInstance, which would release objects pythonfmu already released. */
static void lb_free_instance(AdobGate *g) {
    adob_real *r = REAL(g);
    pthread_mutex_lock(&g_lock);
    r->owner = NULL;
    if (g->mode != S_FATAL) {
        r->x = NULL;
        if (real.Reset(r->c) == fmi2OK) {
            adob_take_exchange(r);
            r->next = g_pool;
            g_pool = r;
        }
    }
    pthread_mutex_unlock(&g_lock);
}

static fmi2Status lb_setup_experiment(AdobGate *g, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stop_defined, fmi2Real stop) {
    fmi2Status st = real.SetupExperiment(REAL(g)->c, tol_defined, tol, start, stop_defined, stop);
    if (st <= fmi2Warning && !g->call_error) REAL(g)->time = start;
    return st;
}

static fmi2Status lb_enter_init(AdobGate *g) { return real.EnterInitializationMode(REAL(g)->c); }
static fmi2Status lb_exit_init(AdobGate *g) { return real.ExitInitializationMode(REAL(g)->c); }
static fmi2Status lb_terminate(AdobGate *g) { return real.Terminate(REAL(g)->c); }

/* pythonfmu's reset makes a new Python slave, which publishes a new buffer */
static fmi2Status lb_reset(AdobGate *g) {
    adob_real *r = REAL(g);
    g->defer++; /* no lock held while the host's logger runs */
    pthread_mutex_lock(&g_lock);
    r->x = NULL;
    fmi2Status st = real.Reset(r->c);
    if (st <= fmi2Warning) adob_take_exchange(r);
    pthread_mutex_unlock(&g_lock);
    g->defer--;
    adob_gate_flush(g);
    if (st <= fmi2Warning) r->time = 0.0;
    return st;
}

/* the slave's error_status after a call that failed: ADOB_DAMAGED puts the instance in the error state */
static int lb_damaged(AdobGate *g) {
    if (g_cfg.error_status_vr < 0) return 0;
    const fmi2ValueReference vr = (fmi2ValueReference)g_cfg.error_status_vr;
    fmi2Integer flag = 0;
    fmi2Status st = real.GetInteger(REAL(g)->c, &vr, 1, &flag);
    return st <= fmi2Warning && flag == ADOB_DAMAGED;
}

/* ---------------------------------------------------------------- values (checked by the gate) */

/* every value reference has a slot (and, with writable, may be set there) */
static int adob_served(const short *slot, const unsigned char *writable, const fmi2ValueReference vr[], size_t nvr) {
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= ADOB_EX_VRS || slot[vr[i]] < 0) return 0;
        if (writable != NULL && !writable[vr[i]]) return 0;
    }
    return 1;
}

static fmi2Status lb_get_real(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    adob_real *r = REAL(g);
    if (r->x != NULL && adob_served(r->real_slot, NULL, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) value[i] = r->x[r->real_slot[vr[i]]];
        return fmi2OK;
    }
    return real.GetReal(r->c, vr, nvr, value);
}

static fmi2Status lb_get_integer(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return real.GetInteger(REAL(g)->c, vr, nvr, value);
}

static fmi2Status lb_get_boolean(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    adob_real *r = REAL(g);
    if (r->x != NULL && adob_served(r->bool_slot, NULL, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) value[i] = r->x[r->bool_slot[vr[i]]] != 0.0 ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return real.GetBoolean(r->c, vr, nvr, value);
}

static fmi2Status lb_get_string(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return real.GetString(REAL(g)->c, vr, nvr, value);
}

/* inputs were checked by the gate; parameters are checked by the slave against the same table */
static fmi2Status lb_set_real(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    adob_real *r = REAL(g);
    if (r->x != NULL && adob_served(r->real_slot, r->real_writable, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) r->x[r->real_slot[vr[i]]] = value[i];
        return fmi2OK;
    }
    return real.SetReal(r->c, vr, nvr, value);
}

static fmi2Status lb_set_integer(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return real.SetInteger(REAL(g)->c, vr, nvr, value);
}

static fmi2Status lb_set_boolean(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return real.SetBoolean(REAL(g)->c, vr, nvr, value);
}

static fmi2Status lb_set_string(AdobGate *g, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return real.SetString(REAL(g)->c, vr, nvr, value);
}

static fmi2Status lb_do_step(AdobGate *g, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    fmi2Status st = real.DoStep(REAL(g)->c, t, h, no_set_prior);
    if (st <= fmi2Warning && !g->call_error) REAL(g)->time = t + h;
    return st;
}

/* the time the loader keeps (the controller), else pythonfmu's answer */
static fmi2Status lb_last_time(AdobGate *g, fmi2Real *t) {
    if (g_cfg.state_module[0] == '\0') return real.GetRealStatus(REAL(g)->c, fmi2LastSuccessfulTime, t);
    *t = REAL(g)->time;
    return fmi2OK;
}

/* ---------------------------------------------------------------- FMU states: the slave's state object */

static void lb_free_state(void *obj) {
    if (obj == NULL) return;
    int gil = py.GILState_Ensure();
    py.DecRef((PyObj)obj);
    py.GILState_Release(gil);
}

static fmi2Status lb_get_state(AdobGate *g, void **payload) {
    fmi2FMUstate obj = NULL;
    fmi2Status st = real.GetFMUstate(REAL(g)->c, &obj);
    if (st > fmi2Warning || g->call_error) {
        if (st != fmi2Fatal) lb_free_state(obj);
        return st == fmi2Fatal ? fmi2Fatal : fmi2Error;
    }
    *payload = obj;
    return st;
}

/* the FMI state a dobcore.fmu.state_format blob was saved in (its phase byte) and its time (f64 LE after the 72-byte
 * header and the start time) */
static int adob_mode_of_blob(PyObj obj, double *time) {
    static const int modes[] = {0, S_INSTANTIATED, S_INIT, S_STEP_COMPLETE, S_TERMINATED};
    char *p = NULL;
    long len = 0;
    int mode = 0;
    int gil = py.GILState_Ensure();
    if (py.Bytes_AsStringAndSize(obj, &p, &len) == 0 && len >= 88 && (unsigned char)p[10] <= 4) {
        uint64_t u = 0;
        for (int i = 7; i >= 0; --i) u = (u << 8) | (unsigned char)p[80 + i];
        memcpy(time, &u, sizeof *time);
        mode = modes[(unsigned char)p[10]];
    } else {
        py.Err_Clear();
    }
    py.GILState_Release(gil);
    return mode;
}

static fmi2Status lb_set_state(AdobGate *g, void *payload, int *mode) {
    fmi2Status st = real.SetFMUstate(REAL(g)->c, (fmi2FMUstate)payload);
    if (st <= fmi2Warning && !g->call_error && g_cfg.state_module[0] != '\0')
        *mode = adob_mode_of_blob(payload, &REAL(g)->time);
    return st;
}

/* pythonfmu's own serialization (no state_module), kept in r->scratch */
static int adob_pythonfmu_bytes(AdobGate *g, const char *f, void *payload) {
    adob_real *r = REAL(g);
    size_t size = 0;
    if (adob_leave(g, real.SerializedFMUstateSize(r->c, payload, &size)) > fmi2Warning) return -1;
    unsigned char *buf = realloc(r->scratch, size ? size : 1);
    if (buf == NULL) return adob_gate_error(g, "%s: out of memory", f), -1;
    r->scratch = buf;
    r->scratch_len = size;
    return adob_leave(g, real.SerializeFMUstate(r->c, payload, (fmi2Byte *)buf, size)) > fmi2Warning ? -1 : 0;
}

/* the blob of a state: for the controller (state_module set) the state object is the blob itself */
static int lb_state_bytes(AdobGate *g, const char *f, void *payload, const unsigned char **bytes, size_t *size) {
    if (g_cfg.state_module[0] == '\0') {
        if (adob_pythonfmu_bytes(g, f, payload) != 0) return -1;
        *bytes = REAL(g)->scratch, *size = REAL(g)->scratch_len;
        return 0;
    }
    char *p;
    long len;
    int gil = py.GILState_Ensure();
    int rc = py.Bytes_AsStringAndSize((PyObj)payload, &p, &len);
    if (rc != 0) py.Err_Clear();
    py.GILState_Release(gil);
    if (rc != 0) return adob_gate_error(g, "%s: the state holds no serializable data", f), -1;
    *bytes = (const unsigned char *)p, *size = (size_t)len;
    return 0;
}

/* dobcore.fmu.state_format's header: magic "ADOBSTAT", version (u16 LE) ADOB_BLOB_VERSION, payload length (u64 LE at 16) */
#define ADOB_BLOB_VERSION 4 /* dobcore.fmu.state_format.FORMAT_VERSION (4: output_delay = auto; 3, 2, 1 refused) */
static int adob_blob_envelope(AdobGate *g, const unsigned char *bytes, size_t size) {
    if (size < 72 || memcmp(bytes, "ADOBSTAT", 8) != 0) {
        adob_gate_error(g, "fmi2DeSerializeFMUstate: %zu bytes are not a serialized AttractorDOB state (no ADOBSTAT "
                        "header)", size);
        return -1;
    }
    unsigned version = bytes[8] | ((unsigned)bytes[9] << 8);
    unsigned long long len = 0;
    for (int i = 7; i >= 0; --i) len = (len << 8) | bytes[16 + i];
    if (version != ADOB_BLOB_VERSION || len != size - 72) {
        adob_gate_error(g, "fmi2DeSerializeFMUstate: state format version %u with a payload of %llu bytes in a blob "
                        "of %zu bytes: this FMU reads version %d with the payload filling the blob", version, len,
                        size, ADOB_BLOB_VERSION);
        return -1;
    }
    return 0;
}

/* the blob as a Python bytes object, checked by <state_module>.check(blob); NULL after logging why */
static PyObj adob_checked_blob(AdobGate *g, const unsigned char *bytes, size_t size) {
    char src[512], why[ADOB_MSG];
    snprintf(src, sizeof src,
             "try:\n"
             "    import importlib\n"
             "    adob_why = importlib.import_module('%s').check(blob)\n"
             "except Exception as e:\n"
             "    adob_why = 'the state check failed: %%r' %% (e,)\n",
             g_cfg.state_module);
    int gil = py.GILState_Ensure();
    PyObj obj = py.Bytes_FromStringAndSize((const char *)bytes, (long)size);
    int rc = obj == NULL ? -1 : adob_run_for_str(src, "adob_why", obj, why, sizeof why);
    if (obj == NULL) py.Err_Clear();
    if (rc != 0 || why[0] != '\0') {
        if (obj != NULL) py.DecRef(obj);
        obj = NULL;
    }
    py.GILState_Release(gil);
    if (obj == NULL)
        adob_gate_error(g, "fmi2DeSerializeFMUstate: %s", rc != 0 ? "the state could not be checked" : why);
    return obj;
}

static fmi2Status lb_deserialize(AdobGate *g, const unsigned char *bytes, size_t size, void **payload) {
    if (g_cfg.state_module[0] == '\0') {
        fmi2FMUstate obj = NULL;
        fmi2Status st = adob_leave(g, real.DeSerializeFMUstate(REAL(g)->c, (const fmi2Byte *)bytes, size, &obj));
        if (st > fmi2Warning) return fmi2Error;
        *payload = obj;
        return fmi2OK;
    }
    if (adob_blob_envelope(g, bytes, size) != 0) return fmi2Error;
    PyObj obj = adob_checked_blob(g, bytes, size);
    if (obj == NULL) return fmi2Error;
    *payload = obj;
    return fmi2OK;
}

static const AdobBackend ADOB_BACKEND = {
    lb_instantiate, lb_free_instance, lb_setup_experiment, lb_enter_init, lb_exit_init, lb_terminate, lb_reset,
    lb_get_real, lb_get_integer, lb_get_boolean, lb_get_string, lb_set_real, lb_set_integer, lb_set_boolean,
    lb_set_string, lb_do_step, lb_get_state, lb_set_state, lb_free_state, lb_state_bytes, lb_deserialize,
    lb_last_time, lb_damaged, "the controller's Python side failed; the instance cannot be used any more (only "
    "fmi2FreeInstance is allowed)",
};

#include "adob_gate.c"
