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
 * The gate: the loader is the FMI 2.0 layer the host talks to, and enters Python only for valid calls. It keeps
 * each instance's FMI state (instantiated, initialisation mode, step complete, step failed, terminated, error,
 * fatal) and checks every call against it; it checks value references, types and settability against the
 * variable table of the cfg (var= lines, written from the modelDescription), NULL arrays, the min/max of Real
 * inputs and the UTF-8 of strings; at fmi2Instantiate the GUID (cfg guid=), the fmuType, the instance name, the
 * callbacks and the resource location (a file URI, percent-decoded). A refused call returns fmi2Error, logs why
 * and changes nothing.
 *
 * Errors and logging: pythonfmu gets the loader's own logger (adob_trampoline) with logging always on; the loader
 * forwards errors to the host's logger whatever the host's logging setting, the rest only with logging on. An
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
 * Build (done by harness/build/controller.py; no Python headers):
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmpy>/c-code attractor_dob_loader.c -o <id>.so -ldl -lpthread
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

#include "fmi2Functions.h"

#define ADOB_ENV_PYTHON "ATTRACTOR_DOB_PYTHON"
#define ADOB_ENV_LIBPYTHON "ATTRACTOR_DOB_LIBPYTHON"
#define ADOB_CFG_NAME "attractor_dob_python.cfg"
#define ADOB_REAL_SUFFIX "_pythonfmu.so"
#define ADOB_MSG 8192
#define ADOB_MAX_LIST 32

/* ------------------------------------------------------------------------------------------------------------ */
/* Python C API, resolved at run time                                                                           */
/* ------------------------------------------------------------------------------------------------------------ */

typedef void *PyObj;

static struct {
    int (*IsInitialized)(void);
    const char *(*GetVersion)(void);
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    void *(*Eval_SaveThread)(void);
    PyObj (*Dict_New)(void);
    int (*Dict_SetItemString)(PyObj, const char *, PyObj);
    PyObj (*Dict_GetItemString)(PyObj, const char *);
    PyObj (*Eval_GetBuiltins)(void);
    PyObj (*Run_StringFlags)(const char *, int, PyObj, PyObj, void *);
    PyObj (*Unicode_DecodeFSDefault)(const char *);
    const char *(*Unicode_AsUTF8)(PyObj);
    void (*DecRef)(PyObj);
    void (*Err_Print)(void);
    void (*InitializeEx)(int);                      /* legacy path */
    wchar_t *(*DecodeLocale)(const char *, size_t *); /* legacy path */
    void (*SetProgramName)(const wchar_t *);        /* legacy path, optional (removed in newer Pythons) */
    PyObj (*Bytes_FromStringAndSize)(const char *, long);
    int (*Bytes_AsStringAndSize)(PyObj, char **, long *);
    void (*Err_Clear)(void);
    unsigned long long (*Long_AsUnsignedLongLong)(PyObj);
} py;

#define ADOB_PY_FILE_INPUT 257 /* Py_file_input, stable since Python 2 */

/* ------------------------------------------------------------------------------------------------------------ */
/* pythonfmu's fmi2 functions                                                                                   */
/* ------------------------------------------------------------------------------------------------------------ */

#define ADOB_FMI_FUNCTIONS(X)                                                                                   \
    X(SetDebugLogging) X(Instantiate) X(FreeInstance) X(SetupExperiment) X(EnterInitializationMode)             \
    X(ExitInitializationMode) X(Terminate) X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString)          \
    X(SetReal) X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate)            \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate) X(GetDirectionalDerivative)           \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep) X(CancelStep) X(GetStatus)                 \
    X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)

static struct {
#define ADOB_FIELD(name) fmi2##name##TYPE *name;
    ADOB_FMI_FUNCTIONS(ADOB_FIELD)
#undef ADOB_FIELD
} real;

/* ------------------------------------------------------------------------------------------------------------ */
/* loader state                                                                                                 */
/* ------------------------------------------------------------------------------------------------------------ */

enum { ADOB_NOT_TRIED = 0, ADOB_READY = 1, ADOB_FAILED = -1 };
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_state = ADOB_NOT_TRIED;
static int g_failure_is_final = 0; /* Python was started but is unusable: do not try again */
static char g_error[ADOB_MSG];
static char g_info[ADOB_MSG];
static void *g_libpython = NULL;
static void *g_real = NULL;
static void (*g_real_finalize)(void) = NULL; /* pythonfmu's extern "C" finalizePythonInterpreter, if exported */

/* one variable of the modelDescription: type R/I/B/S, causality i(nput)/o(utput)/p(arameter)/l(ocal)/x(other),
 * and the min/max of Real inputs (checked by the loader's fmi2SetReal) */
#define ADOB_MAX_VARS 256
typedef struct {
    char type;      /* 0: no variable has this value reference */
    char causality;
    double min, max;
    char name[64];
} adob_var;

typedef struct {
    char path[PATH_MAX];
    char python_executable[PATH_MAX];
    char libpython[PATH_MAX];
    char python_version[32];
    char site[ADOB_MAX_LIST][PATH_MAX];
    int n_site;
    char require[ADOB_MAX_LIST][128];
    int n_require;
    int found;
    long error_status_vr; /* value reference of the slave's Integer error flag, -1: none (no check) */
    char exchange_module[128]; /* module whose take() gives the slave's exchange block; "" = none */
    char state_module[128];    /* module whose check(blob) validates a serialized state; "" = pythonfmu's path */
    char slave_module[128];    /* the slave's module (slavemodule.txt), for the log; "" = not named */
    char guid[128];            /* the modelDescription's guid; "" = not checked */
    /* the variable table, from the modelDescription (cfg "var=" lines): index = value reference */
    adob_var vars[ADOB_MAX_VARS];
    int n_vars; /* 0: no table (no value reference checks) */
} adob_cfg;

static adob_cfg g_cfg;

static void adob_strlcpy(char *dst, const char *src, size_t n) {
    if (n == 0) return;
    snprintf(dst, n, "%s", src ? src : "");
}

static void adob_appendf(char *buf, size_t n, const char *fmt, ...) {
    size_t len = strlen(buf);
    if (len + 1 >= n) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf + len, n - len, fmt, ap);
    va_end(ap);
}

static int adob_is_file(const char *p) {
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

static int adob_is_dir(const char *p) {
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static void adob_dirname(char *p) {
    char *s = strrchr(p, '/');
    if (s == NULL) strcpy(p, ".");
    else if (s == p) p[1] = '\0';
    else *s = '\0';
}

static void adob_trim(char *s) {
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t')) s[--n] = '\0';
}

/* Path of this shared object (the FMU's binaries/<platform>/<id>.so). */
static int adob_self_path(char *out, size_t n) {
    Dl_info info;
    if (dladdr((void *)&adob_self_path, &info) == 0 || info.dli_fname == NULL) return -1;
    char resolved[PATH_MAX];
    if (realpath(info.dli_fname, resolved) != NULL) adob_strlcpy(out, resolved, n);
    else adob_strlcpy(out, info.dli_fname, n);
    return 0;
}

/* "var=<vr> <type> <causality> <min> <max> <name>" ("-" for no bound); a malformed line is ignored */
static void adob_parse_var(adob_cfg *cfg, const char *val) {
    char type = 0, caus = 0, lo[64] = "", hi[64] = "", name[64] = "";
    unsigned vr = 0;
    if (sscanf(val, "%u %c %c %63s %63s %63s", &vr, &type, &caus, lo, hi, name) != 6 || vr >= ADOB_MAX_VARS) return;
    adob_var *v = &cfg->vars[vr];
    v->type = type;
    v->causality = caus;
    v->min = strcmp(lo, "-") == 0 ? -HUGE_VAL : strtod(lo, NULL);
    v->max = strcmp(hi, "-") == 0 ? HUGE_VAL : strtod(hi, NULL);
    adob_strlcpy(v->name, name, sizeof v->name);
    if ((int)vr + 1 > cfg->n_vars) cfg->n_vars = (int)vr + 1;
}

/* the cfg's single-valued text keys and where they go */
static const struct {
    const char *key;
    size_t offset, size;
} adob_cfg_texts[] = {
    {"python_executable", offsetof(adob_cfg, python_executable), sizeof(((adob_cfg *)0)->python_executable)},
    {"libpython", offsetof(adob_cfg, libpython), sizeof(((adob_cfg *)0)->libpython)},
    {"python_version", offsetof(adob_cfg, python_version), sizeof(((adob_cfg *)0)->python_version)},
    {"exchange_module", offsetof(adob_cfg, exchange_module), sizeof(((adob_cfg *)0)->exchange_module)},
    {"state_module", offsetof(adob_cfg, state_module), sizeof(((adob_cfg *)0)->state_module)},
    {"slave_module", offsetof(adob_cfg, slave_module), sizeof(((adob_cfg *)0)->slave_module)},
    {"guid", offsetof(adob_cfg, guid), sizeof(((adob_cfg *)0)->guid)},
};

/* one "key=value" line of the cfg; unknown keys are ignored */
static void adob_cfg_line(adob_cfg *cfg, const char *key, const char *val) {
    for (size_t i = 0; i < sizeof adob_cfg_texts / sizeof adob_cfg_texts[0]; ++i)
        if (strcmp(key, adob_cfg_texts[i].key) == 0) {
            adob_strlcpy((char *)cfg + adob_cfg_texts[i].offset, val, adob_cfg_texts[i].size);
            return;
        }
    if (strcmp(key, "site") == 0 && cfg->n_site < ADOB_MAX_LIST) {
        adob_strlcpy(cfg->site[cfg->n_site++], val, PATH_MAX);
    } else if (strcmp(key, "require") == 0 && cfg->n_require < ADOB_MAX_LIST) {
        adob_strlcpy(cfg->require[cfg->n_require++], val, 128);
    } else if (strcmp(key, "var") == 0) {
        adob_parse_var(cfg, val);
    } else if (strcmp(key, "error_status_vr") == 0) {
        char *end = NULL;
        long v = strtol(val, &end, 10);
        cfg->error_status_vr = (end != val && *end == '\0' && v >= 0 && v <= 0xFFFFFFFFL) ? v : -1;
    }
}

/* resources/attractor_dob_python.cfg: key=value lines, '#' comments; site and require may repeat. */
static void adob_read_cfg(const char *self, adob_cfg *cfg) {
    memset(cfg, 0, sizeof *cfg);
    cfg->error_status_vr = -1;
    char dir[PATH_MAX];
    adob_strlcpy(dir, self, sizeof dir);
    adob_dirname(dir); /* binaries/linux64 */
    adob_dirname(dir); /* binaries */
    adob_dirname(dir); /* FMU root */
    snprintf(cfg->path, sizeof cfg->path, "%s/resources/%s", dir, ADOB_CFG_NAME);
    FILE *f = fopen(cfg->path, "r");
    if (f == NULL) return;
    cfg->found = 1;
    char line[PATH_MAX + 64];
    while (fgets(line, sizeof line, f) != NULL) {
        adob_trim(line);
        char *eq = strchr(line, '=');
        if (line[0] == '#' || eq == NULL) continue;
        *eq = '\0';
        adob_cfg_line(cfg, line, eq + 1);
    }
    fclose(f);
}

/* Find libpython3*.so* of the installation an interpreter belongs to (venv: via pyvenv.cfg "home"). */
static int adob_glob_lib(const char *libdir, char *out, size_t n) {
    static const char *patterns[] = {"libpython3.*.so.1.0", "libpython3.*.so", "libpython3.so", NULL};
    for (int i = 0; patterns[i] != NULL; ++i) {
        char pat[PATH_MAX + 64];
        snprintf(pat, sizeof pat, "%s/%s", libdir, patterns[i]);
        glob_t g;
        if (glob(pat, 0, NULL, &g) == 0 && g.gl_pathc > 0) {
            adob_strlcpy(out, g.gl_pathv[g.gl_pathc - 1], n);
            globfree(&g);
            return 0;
        }
        globfree(&g);
    }
    return -1;
}

static int adob_derive_libpython(const char *exe, char *out, size_t n) {
    char dir[PATH_MAX], cfgp[PATH_MAX + 32], libdir[PATH_MAX + 8];
    /* 1. venv: pyvenv.cfg beside the interpreter or one level up, "home = <base bin dir>" */
    adob_strlcpy(dir, exe, sizeof dir);
    adob_dirname(dir);
    for (int up = 0; up < 2; ++up) {
        snprintf(cfgp, sizeof cfgp, "%s/pyvenv.cfg", dir);
        FILE *f = fopen(cfgp, "r");
        if (f != NULL) {
            char line[PATH_MAX + 64];
            while (fgets(line, sizeof line, f) != NULL) {
                adob_trim(line);
                char *eq = strchr(line, '=');
                if (eq == NULL) continue;
                char *k = line, *v = eq + 1;
                *eq = '\0';
                adob_trim(k);
                while (*v == ' ') ++v;
                if (strcmp(k, "home") == 0) {
                    char home[PATH_MAX];
                    adob_strlcpy(home, v, sizeof home);
                    adob_dirname(home);
                    snprintf(libdir, sizeof libdir, "%s/lib", home);
                    if (adob_glob_lib(libdir, out, n) == 0) { fclose(f); return 0; }
                }
            }
            fclose(f);
        }
        adob_dirname(dir);
    }
    /* 2. the real interpreter's prefix: <prefix>/bin/python3 -> <prefix>/lib */
    char resolved[PATH_MAX];
    if (realpath(exe, resolved) != NULL) {
        adob_dirname(resolved);
        adob_dirname(resolved);
        snprintf(libdir, sizeof libdir, "%s/lib", resolved);
        if (adob_glob_lib(libdir, out, n) == 0) return 0;
    }
    return -1;
}

static void adob_hint(char *msg, size_t n) {
    adob_appendf(msg, n,
                 " To use another Python, set " ADOB_ENV_PYTHON "=/path/to/env/bin/python (an interpreter, or an "
                 "environment directory, whose environment has the packages");
    for (int i = 0; i < g_cfg.n_require; ++i) adob_appendf(msg, n, "%s %s", i ? "," : "", g_cfg.require[i]);
    adob_appendf(msg, n,
                 ") and, if its libpython is not in <prefix>/lib, " ADOB_ENV_LIBPYTHON
                 "=/path/to/libpython3.X.so.1.0. The Python must be built with --enable-shared.");
}

static int adob_resolve(void *h, int required, const char *name, void **slot, char *err, size_t n) {
    *slot = dlsym(h, name);
    if (*slot == NULL && required) {
        snprintf(err, n, "symbol %s not found in the Python library", name);
        return -1;
    }
    return 0;
}

static int adob_resolve_python(void *h, char *err, size_t n) {
#define R(field, name) if (adob_resolve(h, 1, name, (void **)&py.field, err, n)) return -1;
    R(IsInitialized, "Py_IsInitialized")
    R(GetVersion, "Py_GetVersion")
    R(GILState_Ensure, "PyGILState_Ensure")
    R(GILState_Release, "PyGILState_Release")
    R(Eval_SaveThread, "PyEval_SaveThread")
    R(Dict_New, "PyDict_New")
    R(Dict_SetItemString, "PyDict_SetItemString")
    R(Dict_GetItemString, "PyDict_GetItemString")
    R(Eval_GetBuiltins, "PyEval_GetBuiltins")
    R(Run_StringFlags, "PyRun_StringFlags")
    R(Unicode_DecodeFSDefault, "PyUnicode_DecodeFSDefault")
    R(Unicode_AsUTF8, "PyUnicode_AsUTF8")
    R(DecRef, "Py_DecRef")
    R(Err_Print, "PyErr_Print")
    R(InitializeEx, "Py_InitializeEx")
    R(DecodeLocale, "Py_DecodeLocale")
    R(Bytes_FromStringAndSize, "PyBytes_FromStringAndSize")
    R(Bytes_AsStringAndSize, "PyBytes_AsStringAndSize")
    R(Err_Clear, "PyErr_Clear")
    R(Long_AsUnsignedLongLong, "PyLong_AsUnsignedLongLong")
#undef R
    adob_resolve(h, 0, "Py_SetProgramName", (void **)&py.SetProgramName, err, n);
    return 0;
}

/* Bootstrap run in the interpreter (with the GIL held): import the required modules. It never adds another
 * environment's site directories to sys.path: the FMU carries its own Python code, and a host's Python keeps
 * the packages of its own environment. */
static const char *adob_bootstrap_src =
    "def _adob():\n"
    "    import sys\n"
    "    bad = []\n"
    "    for m in [s for s in adob_require.split('\\n') if s]:\n"
    "        try:\n"
    "            __import__(m)\n"
    "        except BaseException as e:\n"
    "            bad.append('%s (%s: %s)' % (m, type(e).__name__, e))\n"
    "    info = 'Python %s, executable %s, prefix %s' % (sys.version.split()[0], sys.executable, sys.prefix)\n"
    "    if adob_version and '%d.%d' % sys.version_info[:2] != adob_version:\n"
    "        info += '; the FMU was built with Python ' + adob_version\n"
    "    if bad:\n"
    "        return info, 'required modules failed to import: ' + '; '.join(bad) + '; sys.path = ' + repr(sys.path)\n"
    "    return info, ''\n"
    "try:\n"
    "    adob_info, adob_error = _adob()\n"
    "except BaseException as e:\n"
    "    adob_info, adob_error = '', 'loader bootstrap failed: %r' % (e,)\n";

static int adob_set_str(PyObj d, const char *key, const char *val) {
    PyObj s = py.Unicode_DecodeFSDefault(val);
    if (s == NULL) return -1;
    int rc = py.Dict_SetItemString(d, key, s);
    py.DecRef(s);
    return rc;
}

/* Must be called with the GIL held. Returns 0 on success, else fills err. */
static int adob_bootstrap(char *err, size_t n) {
    static char require[ADOB_MAX_LIST * 129]; /* static: called under g_lock; keep host stacks small */
    require[0] = '\0';
    for (int i = 0; i < g_cfg.n_require; ++i) adob_appendf(require, sizeof require, "%s\n", g_cfg.require[i]);

    PyObj d = py.Dict_New();
    if (d == NULL) { snprintf(err, n, "PyDict_New failed"); return -1; }
    int rc = -1;
    if (py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) != 0 ||
        adob_set_str(d, "adob_version", g_cfg.python_version) != 0 ||
        adob_set_str(d, "adob_require", require) != 0) {
        py.Err_Print();
        snprintf(err, n, "could not prepare the loader bootstrap");
        goto done;
    }
    PyObj r = py.Run_StringFlags(adob_bootstrap_src, ADOB_PY_FILE_INPUT, d, d, NULL);
    if (r == NULL) {
        py.Err_Print();
        snprintf(err, n, "the loader bootstrap raised (traceback on stderr)");
        goto done;
    }
    py.DecRef(r);
    PyObj info = py.Dict_GetItemString(d, "adob_info");
    PyObj e = py.Dict_GetItemString(d, "adob_error");
    const char *is = info ? py.Unicode_AsUTF8(info) : NULL;
    const char *es = e ? py.Unicode_AsUTF8(e) : NULL;
    adob_strlcpy(g_info, is ? is : "", sizeof g_info);
    if (es == NULL) { snprintf(err, n, "the loader bootstrap gave no result"); goto done; }
    if (es[0] != '\0') { snprintf(err, n, "%s (%s)", es, g_info); goto done; }
    rc = 0;
done:
    py.DecRef(d);
    return rc;
}

static size_t adob_utf8_seq(const unsigned char *s); /* argument checks, below */

/* exe as the wide string Py_SetProgramName takes: decoded from UTF-8 (Python runs in UTF-8 mode here, so it encodes
 * the name back to the same bytes whatever the host's locale); a byte that is not part of valid UTF-8 becomes
 * U+DC80 + byte, as Python's surrogateescape does, so any path round-trips. Must outlive the interpreter. */
static wchar_t *adob_program_name(const char *exe) {
    size_t len = strlen(exe);
    wchar_t *w = calloc(len + 1, sizeof *w);
    if (w == NULL) return NULL;
    const unsigned char *p = (const unsigned char *)exe;
    size_t j = 0;
    while (*p != 0) {
        size_t m = adob_utf8_seq(p);
        if (m == 0) { w[j++] = (wchar_t)(0xDC00 + *p); ++p; continue; }
        unsigned long c = m == 1 ? p[0] : m == 2 ? (p[0] & 0x1Fu) : m == 3 ? (p[0] & 0x0Fu) : (p[0] & 0x07u);
        for (size_t k = 1; k < m; ++k) c = (c << 6) | (p[k] & 0x3Fu);
        w[j++] = (wchar_t)c;
        p += m;
    }
    w[j] = 0;
    return w;
}

/* what adob_start_python could not set (a Python that no longer exports a flag); said in the instantiate log */
static char g_init_note[256];

/* Start an interpreter in this process. Returns 0 on success.
 *
 * One initialisation for every Python version: the pre-PyConfig embedding API (Py_SetProgramName, the Py_*Flag
 * globals, Py_InitializeEx), which CPython 3.9 to 3.13 all export with the same meaning, reached by dlsym alone.
 * The loader is compiled without Python's headers, so the PyConfig structure, whose layout changes from one
 * version to the next, is never touched. The flags give what PyConfig_InitIsolatedConfig gives an embedded
 * interpreter: Py_IsolatedFlag and Py_IgnoreEnvironmentFlag (none of the host's PYTHON* variables, no script
 * directory on sys.path), Py_NoUserSiteDirectory, Py_UTF8Mode (file names and stdio in UTF-8 whatever the host's
 * locale), Py_FrozenFlag (no path-configuration warnings on stderr); Py_InitializeEx(0) installs no signal
 * handlers and leaves the C stdio alone. site is imported (the interpreter's own site-packages, or a venv's: the
 * program name is the environment's interpreter, so its pyvenv.cfg is found). */
static int adob_start_python(const char *exe, char *err, size_t n) {
    static const char *flags[] = {"Py_IsolatedFlag", "Py_IgnoreEnvironmentFlag", "Py_NoUserSiteDirectory",
                                  "Py_UTF8Mode", "Py_FrozenFlag", NULL};
    const char *ver = py.GetVersion();
    g_init_note[0] = '\0';
    for (int i = 0; flags[i] != NULL; ++i) {
        int *flag = (int *)dlsym(g_libpython, flags[i]);
        if (flag != NULL) *flag = 1;
        else adob_appendf(g_init_note, sizeof g_init_note, "%s%s", g_init_note[0] ? ", " : "", flags[i]);
    }
    if (py.SetProgramName != NULL) {
        static wchar_t *wexe = NULL; /* must outlive the interpreter */
        if (wexe == NULL) wexe = adob_program_name(exe);
        if (wexe != NULL) py.SetProgramName(wexe);
    } else {
        adob_appendf(g_init_note, sizeof g_init_note, "%sPy_SetProgramName", g_init_note[0] ? ", " : "");
    }
    py.InitializeEx(0);
    if (!py.IsInitialized()) {
        snprintf(err, n, "Py_InitializeEx did not initialise Python %s", ver);
        return -1;
    }
    return 0;
}

static int adob_load_real(const char *self, char *err, size_t n) {
    char path[PATH_MAX + 32];
    adob_strlcpy(path, self, sizeof path);
    size_t len = strlen(path);
    if (len > 3 && strcmp(path + len - 3, ".so") == 0) path[len - 3] = '\0';
    adob_appendf(path, sizeof path, "%s", ADOB_REAL_SUFFIX);
    g_real = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (g_real == NULL) {
        snprintf(err, n, "cannot load pythonfmu's library %s: %s", path, dlerror());
        return -1;
    }
#define ADOB_LOAD(name)                                                                                         \
    real.name = (fmi2##name##TYPE *)dlsym(g_real, "fmi2" #name);                                                \
    if (real.name == NULL) {                                                                                    \
        snprintf(err, n, "fmi2" #name " not found in %s", path);                                                \
        return -1;                                                                                              \
    }
    ADOB_FMI_FUNCTIONS(ADOB_LOAD)
#undef ADOB_LOAD
    *(void **)&g_real_finalize = dlsym(g_real, "finalizePythonInterpreter");
    return 0;
}

/* 1. Python already runs in the host process: bootstrap in it. 0 on success, else fills err. */
static int adob_use_host_python(char *err, size_t n) {
    char e[ADOB_MSG] = "";
    if (adob_resolve_python(RTLD_DEFAULT, e, sizeof e) != 0) {
        snprintf(err, n, "attractor-dob loader: the host runs Python but %s.", e);
        g_failure_is_final = 1;
        return -1;
    }
    int gil = py.GILState_Ensure();
    int rc = adob_bootstrap(e, sizeof e);
    py.GILState_Release(gil);
    if (rc != 0) {
        snprintf(err, n, "attractor-dob loader: using the Python of the host process: %s.", e);
        g_failure_is_final = 1;
        return -1;
    }
    char info[ADOB_MSG];
    snprintf(info, sizeof info, "using the host process's Python (%s)", g_info);
    const char *env_exe = getenv(ADOB_ENV_PYTHON);
    if (env_exe != NULL && env_exe[0] != '\0')
        adob_appendf(info, sizeof info,
                     "; " ADOB_ENV_PYTHON "=%s is ignored: this process already runs Python, and a process has one "
                     "interpreter, which every Python FMU in it shares",
                     env_exe);
    adob_strlcpy(g_info, info, sizeof g_info);
    return 0;
}

/* where the Python to start is, and how it was found (for the messages) */
typedef struct {
    char exe[PATH_MAX], lib[PATH_MAX], exe_src[PATH_MAX + 64], lib_src[PATH_MAX + 64];
} adob_python_choice;

/* the interpreter: from ADOB_ENV_PYTHON (an interpreter or an environment folder), else the recorded one;
 * returns 1 when it came from the environment variable */
static int adob_choose_exe(adob_python_choice *c) {
    const char *env_exe = getenv(ADOB_ENV_PYTHON);
    if (env_exe == NULL || env_exe[0] == '\0') {
        adob_strlcpy(c->exe, g_cfg.python_executable, sizeof c->exe);
        snprintf(c->exe_src, sizeof c->exe_src, "recorded at build time in %s%s", g_cfg.path,
                 g_cfg.found ? "" : ", which is missing");
        return 0;
    }
    adob_strlcpy(c->exe, env_exe, sizeof c->exe);
    snprintf(c->exe_src, sizeof c->exe_src, "from " ADOB_ENV_PYTHON);
    if (adob_is_dir(c->exe)) {
        static const char *names[] = {"bin/python3", "bin/python", NULL};
        for (int i = 0; names[i]; ++i) {
            char cand[PATH_MAX + 16];
            snprintf(cand, sizeof cand, "%s/%s", env_exe, names[i]);
            if (adob_is_file(cand)) { adob_strlcpy(c->exe, cand, sizeof c->exe); break; }
        }
    }
    return 1;
}

/* libpython: from ADOB_ENV_LIBPYTHON, else the recorded one (recorded interpreter), else derived from the
 * interpreter's installation */
static void adob_choose_lib(adob_python_choice *c, int exe_from_env) {
    const char *env_lib = getenv(ADOB_ENV_LIBPYTHON);
    if (env_lib != NULL && env_lib[0] != '\0') {
        adob_strlcpy(c->lib, env_lib, sizeof c->lib);
        snprintf(c->lib_src, sizeof c->lib_src, "from " ADOB_ENV_LIBPYTHON);
    } else if (!exe_from_env) {
        adob_strlcpy(c->lib, g_cfg.libpython, sizeof c->lib);
        snprintf(c->lib_src, sizeof c->lib_src, "recorded at build time");
    } else if (adob_derive_libpython(c->exe, c->lib, sizeof c->lib) == 0) {
        snprintf(c->lib_src, sizeof c->lib_src, "found from the interpreter's installation");
    } else {
        snprintf(c->lib_src, sizeof c->lib_src, "searched as libpython3*.so* in the interpreter's <prefix>/lib");
    }
}

/* load the chosen libpython and resolve the functions the loader calls; 0 on success, else fills err */
static int adob_load_python(const adob_python_choice *c, char *err, size_t n) {
    if (!adob_is_file(c->exe) || !adob_is_file(c->lib)) {
        snprintf(err, n,
                 "attractor-dob loader: no usable Python found. Looked for the interpreter '%s' (%s): %s; "
                 "and libpython '%s' (%s): %s.",
                 c->exe[0] ? c->exe : "<none>", c->exe_src, adob_is_file(c->exe) ? "found" : "NOT FOUND",
                 c->lib[0] ? c->lib : "<none>", c->lib_src, adob_is_file(c->lib) ? "found" : "NOT FOUND");
        adob_hint(err, n);
        return -1;
    }
    g_libpython = dlopen(c->lib, RTLD_NOW | RTLD_GLOBAL);
    if (g_libpython == NULL) {
        snprintf(err, n, "attractor-dob loader: cannot load libpython '%s' (%s): %s.", c->lib, c->lib_src, dlerror());
        adob_hint(err, n);
        return -1;
    }
    char e[ADOB_MSG] = "";
    if (adob_resolve_python(g_libpython, e, sizeof e) != 0) {
        snprintf(err, n, "attractor-dob loader: '%s' is not a usable libpython: %s.", c->lib, e);
        adob_hint(err, n);
        return -1;
    }
    return 0;
}

/* start the loaded libpython (or use it, when the host had loaded it privately and started it) and bootstrap */
static int adob_start_loaded_python(const adob_python_choice *c, char *err, size_t n) {
    char e[ADOB_MSG] = "";
    if (py.IsInitialized()) {
        int gil = py.GILState_Ensure();
        int rc = adob_bootstrap(e, sizeof e);
        py.GILState_Release(gil);
        if (rc != 0) {
            snprintf(err, n, "attractor-dob loader: using the Python already started in this process: %s.", e);
            g_failure_is_final = 1;
            return -1;
        }
        return 0;
    }
    if (adob_start_python(c->exe, e, sizeof e) != 0) {
        snprintf(err, n, "attractor-dob loader: interpreter '%s' (%s), libpython '%s' (%s): %s.", c->exe,
                 c->exe_src, c->lib, c->lib_src, e);
        adob_hint(err, n);
        g_failure_is_final = 1; /* a failed initialisation cannot be retried safely */
        return -1;
    }
    /* we hold the GIL as the interpreter's main thread */
    int rc = adob_bootstrap(e, sizeof e);
    py.Eval_SaveThread(); /* release the GIL for good: pythonfmu uses PyGILState_Ensure/Release */
    if (rc != 0) {
        snprintf(err, n, "attractor-dob loader: Python started from '%s' (%s) but %s.", c->exe, c->exe_src, e);
        adob_hint(err, n);
        g_failure_is_final = 1;
        return -1;
    }
    return 0;
}

/* 2. find the recorded or the configured Python, load it, start it. 0 on success, else fills err. */
static int adob_use_own_python(char *err, size_t n) {
    static adob_python_choice c; /* static: called under g_lock; keep host stacks small */
    memset(&c, 0, sizeof c);
    adob_choose_lib(&c, adob_choose_exe(&c));
    if (adob_load_python(&c, err, n) != 0 || adob_start_loaded_python(&c, err, n) != 0) return -1;
    char info[ADOB_MSG];
    snprintf(info, sizeof info, "started %s (interpreter %s, %s; libpython %s, %s)", g_info, c.exe, c.exe_src, c.lib,
             c.lib_src);
    if (g_init_note[0] != '\0')
        adob_appendf(info, sizeof info, "; not exported by this Python, so not set: %s", g_init_note);
    adob_strlcpy(g_info, info, sizeof g_info);
    return 0;
}

/* Make Python and pythonfmu's library ready. Called with g_lock held. */
static int adob_prepare(char *err, size_t n) {
    char self[PATH_MAX];
    err[0] = '\0';
    if (adob_self_path(self, sizeof self) != 0) {
        snprintf(err, n, "attractor-dob loader: cannot determine the path of its own library (dladdr failed).");
        return -1;
    }
    adob_read_cfg(self, &g_cfg);
    void *isinit = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int host_runs_python = isinit != NULL && ((int (*)(void))isinit)();
    if ((host_runs_python ? adob_use_host_python(err, n) : adob_use_own_python(err, n)) != 0) return -1;
    /* 3. pythonfmu's implementation */
    char e[ADOB_MSG] = "";
    if (adob_load_real(self, e, sizeof e) != 0) {
        snprintf(err, n, "attractor-dob loader: %s.", e);
        g_failure_is_final = 1;
        return -1;
    }
    return 0;
}

/* The FMI logger takes a printf format: make the message safe to pass as one. */
static void adob_log(const fmi2CallbackFunctions *f, fmi2String instanceName, fmi2Status status,
                     const char *category, const char *msg) {
    if (f == NULL || f->logger == NULL) {
        fprintf(stderr, "[%s] %s\n", instanceName ? instanceName : "?", msg);
        return;
    }
    char safe[2 * ADOB_MSG];
    size_t j = 0;
    for (size_t i = 0; msg[i] != '\0' && j + 2 < sizeof safe; ++i) {
        if (msg[i] == '%') safe[j++] = '%';
        safe[j++] = msg[i];
    }
    safe[j] = '\0';
    f->logger(f->componentEnvironment, instanceName, status, category, safe);
}

/* ------------------------------------------------------------------------------------------------------------ */
/* instances: the host's handle, pythonfmu's components (pooled), the logger trampoline                         */
/* ------------------------------------------------------------------------------------------------------------ */

/* FMI 2.0 Co-Simulation states (bits, so that each function names the set it is allowed in) */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3, /* never entered: the controller's doStep does not discard */
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
    S_FATAL = 1 << 6
};
#define S_ALIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_READABLE S_ALIVE
#define S_STATEFUL (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)

/* the slave's error_status values: 1 = the call was refused and changed nothing, 2 = the state is damaged */
#define ADOB_DAMAGED 2

#define ADOB_EX_VRS ADOB_MAX_VARS /* value references that can be served from the exchange buffer */
struct adob_inst_s;

/* One pythonfmu component. pythonfmu re-executes the slave script at every fmi2Instantiate and leaks the class it
 * makes there (about 50 KB a time); fmi2Reset only makes a new slave object. So a freed component is reset and
 * kept for the next fmi2Instantiate of the same resources: the number of pythonfmu instantiations is the peak
 * number of live instances. pythonfmu logs through cb, whose environment is this struct, to whichever host
 * instance owns it. */
typedef struct adob_real_s {
    fmi2Component c;
    fmi2CallbackFunctions cb;
    struct adob_inst_s *owner; /* NULL while pooled */
    char resources[PATH_MAX + 8];
    struct adob_real_s *next;
    double *x; /* the slave's exchange buffer, NULL: forward everything */
    size_t nx;
    short real_slot[ADOB_EX_VRS]; /* -1: not in the buffer */
    unsigned char real_writable[ADOB_EX_VRS];
    short bool_slot[ADOB_EX_VRS];
    char exchange_refused[ADOB_MSG + 96]; /* why the slave's block was refused ("": taken, or none offered) */
} adob_real;

/* What the host holds. */
typedef struct adob_inst_s {
    unsigned magic;
    adob_real *r;
    int mode;
    int logging_on;
    int call_error; /* an error message was logged during the current call */
    fmi2CallbackFunctions host;
    char *name;
} adob_inst;

#define ADOB_INST_MAGIC 0xAD0B1257u
#define ADOB_STATE_MAGIC 0xAD0B57A7u

/* an FMU state handed to the host: the slave's state object (bytes of dobcore.fmu.state_format for the controller) */
typedef struct {
    unsigned magic;
    PyObj obj;
} adob_state;

static adob_real *g_pool = NULL; /* freed components, ready for reuse (g_lock) */

static const char *adob_mode_name(int mode) {
    switch (mode) {
    case S_INSTANTIATED: return "the instantiated state";
    case S_INIT: return "initialization mode";
    case S_STEP_COMPLETE: return "the step-complete state";
    case S_STEP_FAILED: return "the step-failed state";
    case S_TERMINATED: return "the terminated state";
    case S_ERROR: return "the error state (call fmi2Reset or fmi2SetFMUstate)";
    default: return "the fatal state (only fmi2FreeInstance is allowed)";
    }
}

/* Send a message to the host: errors always (FMI allows the error categories with logging off), the rest only
 * with logging on. */
static void adob_emit(adob_inst *w, fmi2Status status, const char *category, const char *msg) {
    if (w == NULL) return;
    if (status < fmi2Error && !w->logging_on) return;
    adob_log(&w->host, w->name, status, category ? category : "logAll", msg);
}

static void adob_errorf(adob_inst *w, const char *fmt, ...) {
    char msg[ADOB_MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    adob_emit(w, fmi2Error, "logStatusError", msg);
}

/* pythonfmu's logger: its message is already formatted (it passes no arguments) */
static void adob_trampoline(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                            fmi2String message, ...) {
    (void)name;
    adob_real *r = (adob_real *)env;
    adob_inst *w = r ? r->owner : NULL;
    if (w == NULL) return;
    if (status >= fmi2Error) w->call_error = 1;
    adob_emit(w, status, category, message ? message : "");
}

/* ---------------------------------------------------------------- exchange buffer (dobcore/fmu/exchange.py) */

/* The exchange block (dobcore/fmu/exchange.py, "Block layout"): n_doubles float64 at base: the values, a header
 * describing them, a trailer (u64 header offset, magic). Checked against the loader's own variable table before
 * any of it is used: magic, version, sizes, and each entry's value reference (a variable of the table, of the
 * entry's type; writable only for an input), slot (inside the values) and uniqueness. 0, and r set up; or -1 with
 * the reason in why (r unchanged). */
#define ADOB_EX_MAGIC "ADOBXCH1"
#define ADOB_EX_VERSION 1u
typedef struct {
    uint32_t version, n_values, n_entries, entry_size;
} adob_ex_head;
typedef struct {
    uint32_t vr, slot, kind, writable;
} adob_ex_entry;

/* shape: a flat list of independent checks of one entry, each with its own message */
static int adob_check_entry(const adob_ex_entry *e, uint32_t n_values, const short *real_slot,
                            const short *bool_slot, char *why, size_t n) {
    if (e->vr >= ADOB_EX_VRS || (g_cfg.n_vars > 0 && (int)e->vr >= g_cfg.n_vars)) {
        snprintf(why, n, "value reference %u is not in the variable table", e->vr);
        return -1;
    }
    if (e->slot >= n_values || (e->kind != 1 && e->kind != 2) || e->writable > 1) {
        snprintf(why, n, "entry of value reference %u: slot %u (of %u values), kind %u, writable %u is not allowed",
                 e->vr, e->slot, n_values, e->kind, e->writable);
        return -1;
    }
    if (real_slot[e->vr] >= 0 || bool_slot[e->vr] >= 0) {
        snprintf(why, n, "value reference %u is described twice", e->vr);
        return -1;
    }
    const adob_var *v = &g_cfg.vars[e->vr];
    const char want = e->kind == 1 ? 'R' : 'B';
    if (g_cfg.n_vars > 0 && (v->type != want || (e->writable && v->causality != 'i') ||
                             (v->causality != 'i' && v->causality != 'o' && v->causality != 'l'))) {
        snprintf(why, n, "value reference %u (%s, type %c, causality %c) does not match the entry (kind %u, "
                 "writable %u)", e->vr, v->name, v->type ? v->type : '-', v->causality ? v->causality : '-', e->kind,
                 e->writable);
        return -1;
    }
    return 0;
}

/* the block's trailer and header: where the header is and that it describes this layout; 0 with *off, *h set */
static int adob_check_block_head(uintptr_t base, uint64_t n_doubles, uint64_t *off_out, adob_ex_head *h_out,
                                 char *why, size_t n) {
    const size_t trailer = 16;
    if (base == 0 || base % sizeof(double) != 0 || n_doubles < 4 || n_doubles > 65536) {
        snprintf(why, n, "block at %#lx of %llu float64 is not a block", (unsigned long)base,
                 (unsigned long long)n_doubles);
        return -1;
    }
    const unsigned char *p = (const unsigned char *)base;
    const size_t size = (size_t)n_doubles * sizeof(double);
    uint64_t off;
    memcpy(&off, p + size - trailer, sizeof off);
    if (memcmp(p + size - 8, ADOB_EX_MAGIC, 8) != 0) {
        snprintf(why, n, "no %s trailer (another version of dobcore.fmu.exchange)", ADOB_EX_MAGIC);
        return -1;
    }
    adob_ex_head h;
    if (off % sizeof(double) != 0 || off + sizeof h > size - trailer) {
        snprintf(why, n, "header offset %llu is outside the block of %zu bytes", (unsigned long long)off, size);
        return -1;
    }
    memcpy(&h, p + off, sizeof h);
    if (h.version != ADOB_EX_VERSION || h.entry_size != sizeof(adob_ex_entry) || off != h.n_values * 8ull ||
        h.n_entries > ADOB_EX_VRS || off + sizeof h + (uint64_t)h.n_entries * sizeof(adob_ex_entry) != size - trailer) {
        snprintf(why, n, "header version %u, %u values, %u entries of %u bytes at offset %llu is not layout version "
                 "%u filling the block", h.version, h.n_values, h.n_entries, h.entry_size, (unsigned long long)off,
                 ADOB_EX_VERSION);
        return -1;
    }
    *off_out = off;
    *h_out = h;
    return 0;
}

static int adob_check_exchange(adob_real *r, uintptr_t base, uint64_t n_doubles, char *why, size_t n) {
    uint64_t off;
    adob_ex_head h;
    if (adob_check_block_head(base, n_doubles, &off, &h, why, n) != 0) return -1;
    const unsigned char *p = (const unsigned char *)base;
    short real_slot[ADOB_EX_VRS], bool_slot[ADOB_EX_VRS];
    unsigned char writable[ADOB_EX_VRS];
    for (int i = 0; i < ADOB_EX_VRS; ++i) real_slot[i] = bool_slot[i] = -1;
    memset(writable, 0, sizeof writable);
    for (uint32_t i = 0; i < h.n_entries; ++i) {
        adob_ex_entry e;
        memcpy(&e, p + off + sizeof h + i * sizeof e, sizeof e);
        if (adob_check_entry(&e, h.n_values, real_slot, bool_slot, why, n) != 0) return -1;
        if (e.kind == 1) real_slot[e.vr] = (short)e.slot;
        else bool_slot[e.vr] = (short)e.slot;
        writable[e.vr] = (unsigned char)e.writable;
    }
    memcpy(r->real_slot, real_slot, sizeof real_slot);
    memcpy(r->bool_slot, bool_slot, sizeof bool_slot);
    memcpy(r->real_writable, writable, sizeof writable);
    r->nx = h.n_values;
    r->x = (double *)base;
    return 0;
}

/* Run Python source with the GIL; the result is the str variable `name` copied into out ("" when absent).
 * extra: an optional bytes object bound to `blob` in the namespace. Returns 0 on success. */
static int adob_run_for_str(const char *src, const char *name, PyObj extra, char *out, size_t n) {
    out[0] = '\0';
    int rc = -1;
    PyObj d = py.Dict_New();
    if (d != NULL && py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) == 0 &&
        (extra == NULL || py.Dict_SetItemString(d, "blob", extra) == 0)) {
        PyObj res = py.Run_StringFlags(src, ADOB_PY_FILE_INPUT, d, d, NULL);
        if (res == NULL) {
            py.Err_Clear();
        } else {
            py.DecRef(res);
            PyObj v = py.Dict_GetItemString(d, name);
            const char *vs = v ? py.Unicode_AsUTF8(v) : NULL;
            if (vs != NULL) { adob_strlcpy(out, vs, n); rc = 0; }
            else py.Err_Clear();
        }
    }
    if (d != NULL) py.DecRef(d);
    return rc;
}

/* (address, length) of the block <exchange_module>.take() returns, as two Python ints; 0 on success */
static int adob_take_block(uint64_t *addr, uint64_t *len) {
    char src[512];
    snprintf(src, sizeof src,
             "try:\n"
             "    import importlib\n"
             "    adob_addr, adob_len = importlib.import_module('%s').take()\n"
             "except Exception as e:\n"
             "    adob_addr, adob_len = 0, 0\n",
             g_cfg.exchange_module);
    int rc = -1;
    PyObj d = py.Dict_New();
    if (d != NULL && py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) == 0) {
        PyObj res = py.Run_StringFlags(src, ADOB_PY_FILE_INPUT, d, d, NULL);
        if (res != NULL) {
            py.DecRef(res);
            PyObj a = py.Dict_GetItemString(d, "adob_addr"), l = py.Dict_GetItemString(d, "adob_len");
            if (a != NULL && l != NULL) {
                *addr = py.Long_AsUnsignedLongLong(a);
                *len = py.Long_AsUnsignedLongLong(l);
                rc = 0;
            }
        }
    }
    py.Err_Clear(); /* an int out of range gives (unsigned long long)-1 and an exception: refused below */
    if (d != NULL) py.DecRef(d);
    return rc;
}

/* After pythonfmu made a new slave (fmi2Instantiate, fmi2Reset; g_lock held, same thread): take the exchange block
 * it published and check it. Any failure leaves r->x NULL, i.e. every call is forwarded to pythonfmu; a block that
 * was offered but refused is reported to the owner as a warning (the FMU works, slower). With logging on, the owner
 * is told which files the slave's code was imported from (the FMU's private modules, see
 * harness/build/controller.py private_layout), e.g. "Python code: adob_<tag>.dobcore.fmu.exchange from
 * <resources>/adob_<tag>/dobcore/fmu/exchange.py". */
static void adob_take_exchange(adob_real *r) {
    r->x = NULL;
    if (g_cfg.exchange_module[0] == '\0') return;
    char src[1024], where[ADOB_MSG] = "", why[ADOB_MSG] = "";
    uint64_t addr = 0, len = 0;
    int gil = py.GILState_Ensure();
    int rc = adob_take_block(&addr, &len);
    if (r->owner != NULL && r->owner->logging_on) {
        snprintf(src, sizeof src,
                 "import sys\n"
                 "def _f(n):\n"
                 "    m = sys.modules.get(n)\n"
                 "    return '%%s from %%s' %% (n, getattr(m, '__file__', None) or '(not imported)')\n"
                 "adob_where = 'Python code: ' + '; '.join(_f(n) for n in ('%s', '%s') if n)\n",
                 g_cfg.slave_module, g_cfg.exchange_module);
        if (adob_run_for_str(src, "adob_where", NULL, where, sizeof where) != 0) where[0] = '\0';
    }
    py.GILState_Release(gil);
    if (where[0] != '\0') adob_emit(r->owner, fmi2OK, "logAll", where);
    r->exchange_refused[0] = '\0';
    if (rc == 0 && addr != 0 && adob_check_exchange(r, (uintptr_t)addr, len, why, sizeof why) != 0) {
        snprintf(r->exchange_refused, sizeof r->exchange_refused,
                 "exchange block refused (%s); every call goes through Python", why);
        adob_emit(r->owner, fmi2Warning, "logStatusWarning", r->exchange_refused);
    }
}

/* ---------------------------------------------------------------- argument and variable checks */

static int adob_null_args(adob_inst *w, const char *f, const void *a, size_t n, const char *what) {
    if (n > 0 && a == NULL) {
        adob_errorf(w, "%s: %s is NULL for %zu values", f, what, n);
        return 1;
    }
    return 0;
}

static const char *adob_type_name(char t) {
    switch (t) {
    case 'R': return "Real";
    case 'I': return "Integer";
    case 'B': return "Boolean";
    case 'S': return "String";
    default: return "unknown";
    }
}

/* every value reference is a variable of type t; for setters also settable in the current mode */
static int adob_check_vrs(adob_inst *w, const char *f, const fmi2ValueReference vr[], size_t nvr, char t,
                          int setting) {
    if (g_cfg.n_vars == 0) return 0;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= (fmi2ValueReference)g_cfg.n_vars || g_cfg.vars[vr[i]].type == 0) {
            adob_errorf(w, "%s: unknown value reference %u (the variables have 0..%d)", f, (unsigned)vr[i],
                        g_cfg.n_vars - 1);
            return 1;
        }
        const adob_var *v = &g_cfg.vars[vr[i]];
        if (v->type != t) {
            adob_errorf(w, "%s: %s (value reference %u) is a %s variable, not %s", f, v->name, (unsigned)vr[i],
                        adob_type_name(v->type), adob_type_name(t));
            return 1;
        }
        if (!setting) continue;
        if (v->causality != 'i' && v->causality != 'p') {
            adob_errorf(w, "%s: %s is an %s; only inputs and parameters can be set", f, v->name,
                        v->causality == 'o' ? "output" : "internal variable");
            return 1;
        }
        if (v->causality == 'p' && !(w->mode & (S_INSTANTIATED | S_INIT))) {
            adob_errorf(w, "%s: parameter %s cannot be set after initialisation (it is fixed); call fmi2Reset first",
                        f, v->name);
            return 1;
        }
    }
    return 0;
}

/* Real values within the table's min/max (and finite) before any is stored */
static int adob_check_reals(adob_inst *w, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    if (g_cfg.n_vars == 0) return 0;
    for (size_t i = 0; i < nvr; ++i) {
        const adob_var *v = &g_cfg.vars[vr[i]];
        if (!isfinite(value[i]) || value[i] < v->min || value[i] > v->max) {
            adob_errorf(w, "fmi2SetReal: %s = %.17g is not allowed: a finite number within [%g, %g] (the "
                        "modelDescription's min/max)", v->name, value[i], v->min, v->max);
            return 1;
        }
    }
    return 0;
}

/* length of the well-formed UTF-8 sequence at s (RFC 3629: no overlong forms, no surrogates, <= U+10FFFF), or 0
 * shape: the well-formed byte sequences of RFC 3629 (table 3-7 of Unicode), one condition a row */
static size_t adob_utf8_seq(const unsigned char *s) {
    unsigned c = s[0];
    if (c < 0x80) return 1;
    size_t n;
    unsigned lo = 0x80, hi = 0xBF; /* allowed range of the second byte */
    if (c >= 0xC2 && c <= 0xDF) n = 2;
    else if (c >= 0xE0 && c <= 0xEF) { n = 3; if (c == 0xE0) lo = 0xA0; if (c == 0xED) hi = 0x9F; }
    else if (c >= 0xF0 && c <= 0xF4) { n = 4; if (c == 0xF0) lo = 0x90; if (c == 0xF4) hi = 0x8F; }
    else return 0;
    if (s[1] < lo || s[1] > hi) return 0;
    for (size_t j = 2; j < n; ++j)
        if ((s[j] & 0xC0) != 0x80) return 0;
    return n;
}

/* strings: not NULL, well-formed UTF-8 (what Python's decoder accepts), at most 64 KiB (the slave applies its own,
 * tighter limits) */
static int adob_check_strings(adob_inst *w, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    for (size_t i = 0; i < nvr; ++i) {
        const unsigned char *s = (const unsigned char *)value[i];
        const char *name = g_cfg.n_vars ? g_cfg.vars[vr[i]].name : "?";
        if (s == NULL) { adob_errorf(w, "fmi2SetString: the value of %s is NULL", name); return 1; }
        size_t k = 0, m;
        while (s[k] != 0 && k <= 65536 && (m = adob_utf8_seq(s + k)) != 0) k += m;
        if (s[k] != 0) {
            adob_errorf(w, "fmi2SetString: the value of %s is %s", name,
                        k > 65536 ? "longer than 65536 bytes" : "not valid UTF-8");
            return 1;
        }
    }
    return 0;
}

/* ---------------------------------------------------------------- call wrapper */

/* the host's handle, checked; logs and returns NULL when the call is not allowed in the current mode */
static adob_inst *adob_enter(fmi2Component c, const char *f, int allowed) {
    adob_inst *w = (adob_inst *)c;
    if (w == NULL || w->magic != ADOB_INST_MAGIC) return NULL;
    if (!(w->mode & allowed)) {
        adob_errorf(w, "%s is not allowed in %s", f, adob_mode_name(w->mode));
        return NULL;
    }
    w->call_error = 0;
    return w;
}

/* the slave's error_status after a call that logged an error: ADOB_DAMAGED puts the instance in the error state */
static int adob_slave_flag(adob_inst *w) {
    if (g_cfg.error_status_vr < 0) return 0;
    const fmi2ValueReference vr = (fmi2ValueReference)g_cfg.error_status_vr;
    fmi2Integer flag = 0;
    fmi2Status st = real.GetInteger(w->r->c, &vr, 1, &flag);
    return st <= fmi2Warning ? flag : 0;
}

/* Map what pythonfmu returned: Fatal (a Python exception reached pythonfmu, which then destroys its objects) makes
 * the instance fatal; an error logged during the call (the slave's _fail) is fmi2Error; Discard without an error
 * message stays Discard. */
static fmi2Status adob_leave(adob_inst *w, fmi2Status st) {
    if (st == fmi2Fatal) {
        w->mode = S_FATAL;
        adob_errorf(w, "the controller's Python side failed; the instance cannot be used any more (only "
                    "fmi2FreeInstance is allowed)");
        return fmi2Fatal;
    }
    if (w->call_error || st == fmi2Error) {
        if (adob_slave_flag(w) == ADOB_DAMAGED) w->mode = S_ERROR;
        return fmi2Error;
    }
    return st;
}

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

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

static void adob_stderr(const char *name, const char *msg) {
    fprintf(stderr, "[%s] attractor-dob: %s\n", name ? name : "?", msg);
}

/* fmi2Instantiate's arguments; 0 when usable, else logs (tmp: a handle with the host's logger) */
/* shape: a flat list of independent argument checks, each with its own message */
static int adob_check_instantiate(adob_inst *tmp, fmi2String name, fmi2Type type, fmi2String guid,
                                  fmi2String location, const fmi2CallbackFunctions *functions, char *path,
                                  size_t n) {
    if (functions == NULL || functions->logger == NULL) {
        adob_stderr(name, "fmi2Instantiate: the callback functions (and their logger) must not be NULL");
        return -1;
    }
    if (name == NULL || name[0] == '\0') {
        adob_errorf(tmp, "fmi2Instantiate: instanceName must be a non-empty string");
        return -1;
    }
    if (type != fmi2CoSimulation) {
        adob_errorf(tmp, "fmi2Instantiate: fmuType %d is not supported: this FMU is Co-Simulation only (fmuType "
                    "fmi2CoSimulation = %d)", (int)type, (int)fmi2CoSimulation);
        return -1;
    }
    if (g_cfg.guid[0] != '\0' && (guid == NULL || strcmp(guid, g_cfg.guid) != 0)) {
        adob_errorf(tmp, "fmi2Instantiate: GUID %s does not match this FMU's %s (modelDescription and binary "
                    "differ)", guid ? guid : "(null)", g_cfg.guid);
        return -1;
    }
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
        adob_errorf(tmp, "fmi2Instantiate: fmuResourceLocation '%s' is not a file URI of an existing folder "
                    "(the FMU's resources)", location ? location : "(null)");
        return -1;
    }
    return 0;
}

/* A pythonfmu component for w: a pooled one of the same resources (reset when it was freed), else a new one.
 * g_lock held. */
static adob_real *adob_acquire(adob_inst *w, const char *path, fmi2String guid, fmi2Boolean visible) {
    for (adob_real **pp = &g_pool; *pp != NULL; pp = &(*pp)->next) {
        if (strcmp((*pp)->resources, path) == 0) {
            adob_real *r = *pp;
            *pp = r->next;
            r->next = NULL;
            r->owner = w;
            /* made by the reset at the last fmi2FreeInstance, when no host instance could be told */
            if (r->exchange_refused[0] != '\0') adob_emit(w, fmi2Warning, "logStatusWarning", r->exchange_refused);
            return r;
        }
    }
    char location[PATH_MAX + 64];
    if (adob_location_for_pythonfmu(path, location, sizeof location) != 0) {
        adob_errorf(w, "fmi2Instantiate: cannot make a temporary link to the resources '%s'", path);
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

/* the host's instance around a (new or pooled) pythonfmu component; NULL after logging why */
static adob_inst *adob_new_inst(const adob_inst *tmp, fmi2String instanceName, const char *path, fmi2String guid,
                                fmi2Boolean visible) {
    adob_inst *w = calloc(1, sizeof *w);
    char *name = w ? strdup(instanceName) : NULL;
    if (w == NULL || name == NULL) {
        free(w);
        adob_errorf((adob_inst *)tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    *w = *tmp;
    w->name = name;
    w->magic = ADOB_INST_MAGIC;
    w->mode = S_INSTANTIATED;
    pthread_mutex_lock(&g_lock);
    w->r = adob_acquire(w, path, guid, visible);
    pthread_mutex_unlock(&g_lock);
    if (w->r == NULL) {
        w->magic = 0;
        free(w->name);
        free(w);
        return NULL;
    }
    return w;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    adob_inst tmp;
    memset(&tmp, 0, sizeof tmp);
    if (functions != NULL) tmp.host = *functions;
    tmp.name = (char *)(instanceName && instanceName[0] ? instanceName : "?");
    tmp.logging_on = loggingOn ? 1 : 0;
    char err[ADOB_MSG];
    int state;
    pthread_mutex_lock(&g_lock);
    if (g_state != ADOB_READY && !(g_state == ADOB_FAILED && g_failure_is_final)) {
        g_state = adob_prepare(g_error, sizeof g_error) == 0 ? ADOB_READY : ADOB_FAILED;
    }
    state = g_state;
    adob_strlcpy(err, g_error, sizeof err);
    pthread_mutex_unlock(&g_lock);
    char path[PATH_MAX];
    if (adob_check_instantiate(&tmp, instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, path,
                               sizeof path) != 0)
        return NULL;
    if (state != ADOB_READY) {
        adob_errorf(&tmp, "%s", err);
        return NULL;
    }
    if (loggingOn) adob_emit(&tmp, fmi2OK, "logAll", g_info);
    return adob_new_inst(&tmp, instanceName, path, fmuGUID, visible);
}

/* A freed component is reset (a new, empty slave) and pooled; one whose Python side failed is dropped without
 * pythonfmu's fmi2FreeInstance, which would release objects pythonfmu already released. */
void fmi2FreeInstance(fmi2Component c) {
    adob_inst *w = (adob_inst *)c;
    if (w == NULL || w->magic != ADOB_INST_MAGIC) return;
    adob_real *r = w->r;
    w->magic = 0;
    pthread_mutex_lock(&g_lock);
    r->owner = NULL;
    if (w->mode != S_FATAL) {
        r->x = NULL;
        if (real.Reset(r->c) == fmi2OK) {
            adob_take_exchange(r);
            r->next = g_pool;
            g_pool = r;
        }
    }
    pthread_mutex_unlock(&g_lock);
    free(w->name);
    free(w);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    static const char *known[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal",
                                  "logAll", NULL};
    adob_inst *w = adob_enter(c, "fmi2SetDebugLogging", S_ALIVE | S_FATAL);
    if (w == NULL) return fmi2Error;
    if (adob_null_args(w, "fmi2SetDebugLogging", categories, nCategories, "categories")) return fmi2Error;
    for (size_t i = 0; i < nCategories; ++i) {
        int ok = 0;
        for (int k = 0; known[k] && categories[i]; ++k) ok |= strcmp(categories[i], known[k]) == 0;
        if (!ok) {
            adob_errorf(w, "fmi2SetDebugLogging: unknown log category \"%s\"; allowed: logStatusWarning, "
                        "logStatusDiscard, logStatusError, logStatusFatal, logAll",
                        categories[i] ? categories[i] : "(null)");
            return fmi2Error;
        }
    }
    w->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    adob_inst *w = adob_enter(c, "fmi2SetupExperiment", S_INSTANTIATED);
    if (w == NULL) return fmi2Error;
    return adob_leave(w, real.SetupExperiment(w->r->c, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                              stopTime));
}

/* a call that takes only the component, allowed in the states `allowed`, that moves to `next` on success */
static fmi2Status adob_transition(fmi2Component c, const char *f, int allowed, fmi2Status (*call)(fmi2Component),
                                  int next) {
    adob_inst *w = adob_enter(c, f, allowed);
    if (w == NULL) return fmi2Error;
    fmi2Status st = adob_leave(w, call(w->r->c));
    if (st <= fmi2Warning) w->mode = next;
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return adob_transition(c, "fmi2EnterInitializationMode", S_INSTANTIATED, real.EnterInitializationMode, S_INIT);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return adob_transition(c, "fmi2ExitInitializationMode", S_INIT, real.ExitInitializationMode, S_STEP_COMPLETE);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return adob_transition(c, "fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED, real.Terminate, S_TERMINATED);
}

/* pythonfmu's reset makes a new Python slave, which publishes a new buffer */
fmi2Status fmi2Reset(fmi2Component c) {
    adob_inst *w = adob_enter(c, "fmi2Reset", S_ALIVE);
    if (w == NULL) return fmi2Error;
    pthread_mutex_lock(&g_lock);
    w->r->x = NULL;
    fmi2Status st = real.Reset(w->r->c);
    if (st <= fmi2Warning) adob_take_exchange(w->r);
    pthread_mutex_unlock(&g_lock);
    st = adob_leave(w, st);
    if (st <= fmi2Warning) w->mode = S_INSTANTIATED;
    return st;
}

/* ---------------------------------------------------------------- values */

/* every value reference has a slot (and, with writable, may be set there) */
static int adob_served(const short *slot, const unsigned char *writable, const fmi2ValueReference vr[], size_t nvr) {
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= ADOB_EX_VRS || slot[vr[i]] < 0) return 0;
        if (writable != NULL && !writable[vr[i]]) return 0;
    }
    return 1;
}

#define ADOB_GETTER(T, t, f)                                                                                    \
    adob_inst *w = adob_enter(c, f, S_READABLE);                                                                \
    if (w == NULL) return fmi2Error;                                                                            \
    if (adob_null_args(w, f, vr, nvr, "the value reference array") ||                                           \
        adob_null_args(w, f, value, nvr, "the value array") || adob_check_vrs(w, f, vr, nvr, t, 0))            \
        return fmi2Error;

#define ADOB_SETTER(T, t, f)                                                                                    \
    adob_inst *w = adob_enter(c, f, S_INSTANTIATED | S_INIT | S_STEP_COMPLETE);                                 \
    if (w == NULL) return fmi2Error;                                                                            \
    if (adob_null_args(w, f, vr, nvr, "the value reference array") ||                                           \
        adob_null_args(w, f, value, nvr, "the value array") || adob_check_vrs(w, f, vr, nvr, t, 1))            \
        return fmi2Error;

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ADOB_GETTER(fmi2Real, 'R', "fmi2GetReal")
    adob_real *r = w->r;
    if (r->x != NULL && adob_served(r->real_slot, NULL, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) value[i] = r->x[r->real_slot[vr[i]]];
        return fmi2OK;
    }
    return adob_leave(w, real.GetReal(r->c, vr, nvr, value));
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ADOB_GETTER(fmi2Integer, 'I', "fmi2GetInteger")
    return adob_leave(w, real.GetInteger(w->r->c, vr, nvr, value));
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ADOB_GETTER(fmi2Boolean, 'B', "fmi2GetBoolean")
    adob_real *r = w->r;
    if (r->x != NULL && adob_served(r->bool_slot, NULL, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) value[i] = r->x[r->bool_slot[vr[i]]] != 0.0 ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return adob_leave(w, real.GetBoolean(r->c, vr, nvr, value));
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ADOB_GETTER(fmi2String, 'S', "fmi2GetString")
    return adob_leave(w, real.GetString(w->r->c, vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ADOB_SETTER(fmi2Real, 'R', "fmi2SetReal")
    adob_real *r = w->r;
    /* inputs: bounds checked here, before any is stored; parameters by the slave against the same table */
    for (size_t i = 0; i < nvr && g_cfg.n_vars > 0; ++i)
        if (g_cfg.vars[vr[i]].causality == 'i' && adob_check_reals(w, &vr[i], 1, &value[i])) return fmi2Error;
    if (r->x != NULL && adob_served(r->real_slot, r->real_writable, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) r->x[r->real_slot[vr[i]]] = value[i];
        return fmi2OK;
    }
    return adob_leave(w, real.SetReal(r->c, vr, nvr, value));
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ADOB_SETTER(fmi2Integer, 'I', "fmi2SetInteger")
    return adob_leave(w, real.SetInteger(w->r->c, vr, nvr, value));
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ADOB_SETTER(fmi2Boolean, 'B', "fmi2SetBoolean")
    return adob_leave(w, real.SetBoolean(w->r->c, vr, nvr, value));
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ADOB_SETTER(fmi2String, 'S', "fmi2SetString")
    if (adob_check_strings(w, vr, nvr, value)) return fmi2Error;
    return adob_leave(w, real.SetString(w->r->c, vr, nvr, value));
}

/* ---------------------------------------------------------------- FMU states */

static adob_state *adob_state_of(adob_inst *w, const char *f, fmi2FMUstate s) {
    adob_state *st = (adob_state *)s;
    if (st == NULL || st->magic != ADOB_STATE_MAGIC) {
        adob_errorf(w, "%s: %s is not an FMU state of this FMU (or was freed)", f, s ? "the state" : "NULL");
        return NULL;
    }
    return st;
}

static void adob_drop_obj(PyObj obj) {
    if (obj == NULL) return;
    int gil = py.GILState_Ensure();
    py.DecRef(obj);
    py.GILState_Release(gil);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    adob_inst *w = adob_enter(c, "fmi2GetFMUstate", S_STATEFUL);
    if (w == NULL) return fmi2Error;
    if (s == NULL) { adob_errorf(w, "fmi2GetFMUstate: NULL state pointer"); return fmi2Error; }
    adob_state *old = NULL;
    if (*s != NULL && (old = adob_state_of(w, "fmi2GetFMUstate", *s)) == NULL) return fmi2Error;
    fmi2FMUstate obj = NULL;
    fmi2Status st = adob_leave(w, real.GetFMUstate(w->r->c, &obj));
    if (st > fmi2Warning) {
        if (st != fmi2Fatal) adob_drop_obj(obj);
        return st;
    }
    adob_state *ns = old ? old : calloc(1, sizeof *ns);
    if (ns == NULL) { adob_drop_obj(obj); adob_errorf(w, "fmi2GetFMUstate: out of memory"); return fmi2Error; }
    if (old != NULL) adob_drop_obj(old->obj);
    ns->magic = ADOB_STATE_MAGIC;
    ns->obj = obj;
    *s = ns;
    return st;
}

/* the phase byte of a dobcore.fmu.state_format blob -> the FMI state it was saved in */
static int adob_mode_of_blob(PyObj obj) {
    static const int modes[] = {0, S_INSTANTIATED, S_INIT, S_STEP_COMPLETE, S_TERMINATED};
    char *p = NULL;
    long len = 0;
    int mode = 0;
    int gil = py.GILState_Ensure();
    if (py.Bytes_AsStringAndSize(obj, &p, &len) == 0 && len > 10 && (unsigned char)p[10] <= 4)
        mode = modes[(unsigned char)p[10]];
    else
        py.Err_Clear();
    py.GILState_Release(gil);
    return mode;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    adob_inst *w = adob_enter(c, "fmi2SetFMUstate", S_STATEFUL | S_ERROR);
    if (w == NULL) return fmi2Error;
    adob_state *st = adob_state_of(w, "fmi2SetFMUstate", s);
    if (st == NULL) return fmi2Error;
    fmi2Status rc = adob_leave(w, real.SetFMUstate(w->r->c, (fmi2FMUstate)st->obj));
    if (rc <= fmi2Warning && g_cfg.state_module[0] != '\0') {
        int mode = adob_mode_of_blob(st->obj);
        if (mode != 0) w->mode = mode;
    } else if (rc <= fmi2Warning && w->mode == S_ERROR) {
        w->mode = S_STEP_COMPLETE;
    }
    return rc;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    adob_inst *w = adob_enter(c, "fmi2FreeFMUstate", S_ALIVE);
    if (w == NULL) return fmi2Error;
    if (s == NULL || *s == NULL) return fmi2OK;
    adob_state *st = adob_state_of(w, "fmi2FreeFMUstate", *s);
    if (st == NULL) return fmi2Error;
    adob_drop_obj(st->obj);
    st->magic = 0;
    free(st);
    *s = NULL;
    return fmi2OK;
}

/* the blob of a state: for the controller (state_module set) the state object is the blob itself */
static int adob_blob(adob_inst *w, const char *f, adob_state *st, char **p, long *len) {
    int gil = py.GILState_Ensure();
    int rc = py.Bytes_AsStringAndSize(st->obj, p, len);
    if (rc != 0) py.Err_Clear();
    py.GILState_Release(gil);
    if (rc != 0) adob_errorf(w, "%s: the state holds no serializable data", f);
    return rc;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    adob_inst *w = adob_enter(c, "fmi2SerializedFMUstateSize", S_ALIVE);
    if (w == NULL) return fmi2Error;
    adob_state *st = adob_state_of(w, "fmi2SerializedFMUstateSize", s);
    if (st == NULL) return fmi2Error;
    if (size == NULL) { adob_errorf(w, "fmi2SerializedFMUstateSize: NULL size pointer"); return fmi2Error; }
    if (g_cfg.state_module[0] == '\0') return adob_leave(w, real.SerializedFMUstateSize(w->r->c, st->obj, size));
    char *p;
    long len;
    if (adob_blob(w, "fmi2SerializedFMUstateSize", st, &p, &len) != 0) return fmi2Error;
    *size = (size_t)len;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    adob_inst *w = adob_enter(c, "fmi2SerializeFMUstate", S_ALIVE);
    if (w == NULL) return fmi2Error;
    adob_state *st = adob_state_of(w, "fmi2SerializeFMUstate", s);
    if (st == NULL) return fmi2Error;
    if (bytes == NULL) { adob_errorf(w, "fmi2SerializeFMUstate: NULL buffer"); return fmi2Error; }
    if (g_cfg.state_module[0] == '\0') return adob_leave(w, real.SerializeFMUstate(w->r->c, st->obj, bytes, size));
    char *p;
    long len;
    if (adob_blob(w, "fmi2SerializeFMUstate", st, &p, &len) != 0) return fmi2Error;
    if ((size_t)len > size) {
        adob_errorf(w, "fmi2SerializeFMUstate: buffer of %zu bytes is too small: %ld bytes are needed", size, len);
        return fmi2Error;
    }
    memcpy(bytes, p, (size_t)len);
    return fmi2OK;
}

/* dobcore.fmu.state_format's header: magic "ADOBSTAT", version (u16 LE) ADOB_BLOB_VERSION, payload length (u64 LE at 16) */
#define ADOB_BLOB_VERSION 4 /* dobcore.fmu.state_format.FORMAT_VERSION (4: output_delay = auto; 3, 2, 1 refused) */
static int adob_blob_envelope(adob_inst *w, const fmi2Byte bytes[], size_t size) {
    if (size < 72 || memcmp(bytes, "ADOBSTAT", 8) != 0) {
        adob_errorf(w, "fmi2DeSerializeFMUstate: %zu bytes are not a serialized AttractorDOB state (no ADOBSTAT "
                    "header)", size);
        return -1;
    }
    unsigned version = (unsigned char)bytes[8] | ((unsigned)(unsigned char)bytes[9] << 8);
    unsigned long long len = 0;
    for (int i = 7; i >= 0; --i) len = (len << 8) | (unsigned char)bytes[16 + i];
    if (version != ADOB_BLOB_VERSION || len != size - 72) {
        adob_errorf(w, "fmi2DeSerializeFMUstate: state format version %u with a payload of %llu bytes in a blob of "
                    "%zu bytes: this FMU reads version %d with the payload filling the blob", version, len, size,
                    ADOB_BLOB_VERSION);
        return -1;
    }
    return 0;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    adob_inst *w = adob_enter(c, "fmi2DeSerializeFMUstate", S_ALIVE);
    if (w == NULL) return fmi2Error;
    if (bytes == NULL || s == NULL) {
        adob_errorf(w, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
        return fmi2Error;
    }
    PyObj obj = NULL;
    if (g_cfg.state_module[0] == '\0') {
        fmi2Status st = adob_leave(w, real.DeSerializeFMUstate(w->r->c, bytes, size, (fmi2FMUstate *)&obj));
        if (st > fmi2Warning) return st;
    } else {
        if (adob_blob_envelope(w, bytes, size) != 0) return fmi2Error;
        char src[512], why[ADOB_MSG];
        snprintf(src, sizeof src,
                 "try:\n"
                 "    import importlib\n"
                 "    adob_why = importlib.import_module('%s').check(blob)\n"
                 "except Exception as e:\n"
                 "    adob_why = 'the state check failed: %%r' %% (e,)\n",
                 g_cfg.state_module);
        int gil = py.GILState_Ensure();
        obj = py.Bytes_FromStringAndSize((const char *)bytes, (long)size);
        int rc = obj == NULL ? -1 : adob_run_for_str(src, "adob_why", obj, why, sizeof why);
        if (obj == NULL) py.Err_Clear();
        if (rc != 0 || why[0] != '\0') {
            if (obj != NULL) py.DecRef(obj);
            py.GILState_Release(gil);
            adob_errorf(w, "fmi2DeSerializeFMUstate: %s", rc != 0 ? "the state could not be checked" : why);
            return fmi2Error;
        }
        py.GILState_Release(gil);
    }
    adob_state *ns = calloc(1, sizeof *ns);
    if (ns == NULL) { adob_drop_obj(obj); adob_errorf(w, "fmi2DeSerializeFMUstate: out of memory"); return fmi2Error; }
    ns->magic = ADOB_STATE_MAGIC;
    ns->obj = obj;
    *s = ns;
    return fmi2OK;
}

/* ---------------------------------------------------------------- stepping and what the FMU does not provide */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    adob_inst *w = adob_enter(c, "fmi2DoStep", S_STEP_COMPLETE);
    if (w == NULL) return fmi2Error;
    return adob_leave(w, real.DoStep(w->r->c, currentCommunicationPoint, communicationStepSize,
                                     noSetFMUStatePriorToCurrentPoint));
}

static fmi2Status adob_not_provided(fmi2Component c, const char *f, const char *why) {
    adob_inst *w = adob_enter(c, f, S_ALIVE);
    if (w != NULL) adob_errorf(w, "%s is not provided by this FMU (%s)", f, why);
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return adob_not_provided(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return adob_not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return adob_not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return adob_not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

/* fmi2GetStatus & co: FMI 2.0 defines fmi2LastSuccessfulTime (Real) and fmi2Terminated (Boolean) outside a pending
 * step, and those are answered (by pythonfmu); the other kinds exist only after fmi2DoStep returned fmi2Pending,
 * which this FMU never does: fmi2Error with the reason. */
static fmi2Status adob_status_kind(adob_inst *w, const char *f, fmi2StatusKind s, fmi2StatusKind answered,
                                   const void *value) {
    if (value == NULL) { adob_errorf(w, "%s: NULL value pointer", f); return fmi2Error; }
    if (s != answered || (int)answered < 0) {
        adob_errorf(w, "%s: status kind %d is not available (only %s, and fmi2DoStep never returns fmi2Pending)",
                    f, (int)s, (int)answered < 0 ? "fmi2LastSuccessfulTime via fmi2GetRealStatus and fmi2Terminated "
                    "via fmi2GetBooleanStatus" : answered == fmi2LastSuccessfulTime ? "fmi2LastSuccessfulTime" :
                    "fmi2Terminated");
        return fmi2Error;
    }
    return fmi2OK;
}

#define ADOB_STATUS(fname, T, answered)                                                                         \
    fmi2Status fmi2##fname(fmi2Component c, const fmi2StatusKind s, T *value) {                                 \
        adob_inst *w = adob_enter(c, "fmi2" #fname, S_ALIVE);                                                   \
        if (w == NULL) return fmi2Error;                                                                        \
        if (adob_status_kind(w, "fmi2" #fname, s, (fmi2StatusKind)(answered), value) != fmi2OK) return fmi2Error; \
        return adob_leave(w, real.fname(w->r->c, s, value));                                                    \
    }
ADOB_STATUS(GetStatus, fmi2Status, -1)
ADOB_STATUS(GetRealStatus, fmi2Real, fmi2LastSuccessfulTime)
ADOB_STATUS(GetIntegerStatus, fmi2Integer, -1)
ADOB_STATUS(GetBooleanStatus, fmi2Boolean, fmi2Terminated)
ADOB_STATUS(GetStringStatus, fmi2String, -1)
