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
 *                                   environment directory containing bin/python3; its environment must have
 *                                   the packages listed as "require" in the cfg (numpy, scipy)
 *          ATTRACTOR_DOB_LIBPYTHON  path of the matching libpython3.X.so (optional: derived from the
 *                                   interpreter's installation when not given)
 *      dlopens libpython with RTLD_GLOBAL and initialises it with an isolated PyConfig whose executable is the
 *      environment's interpreter (so a venv's pyvenv.cfg is honoured and its site-packages are on sys.path);
 *      PYTHON* environment variables of the host are ignored, signal handlers are not installed, and the GIL is
 *      released afterwards (pythonfmu takes it with PyGILState_Ensure in every call and does not initialise or
 *      finalise an interpreter it finds running). The interpreter lives until the process exits.
 *   3. checks that the required modules import, dlopens <id>_pythonfmu.so and forwards every fmi2 function.
 *
 * Error status: after fmi2SetupExperiment, fmi2EnterInitializationMode, fmi2ExitInitializationMode and
 * fmi2Set{Real,Integer,Boolean,String} when pythonfmu returned fmi2OK/fmi2Warning, and after fmi2DoStep when it
 * returned fmi2Discard (the slave's do_step returns False on failure), and when the cfg names the slave's
 * error flag (error_status_vr=<value reference>), the loader reads that Integer and returns fmi2Error when it is
 * nonzero (then clears it); fmi2Set* calls are checked when they touch a value reference listed in
 * error_status_set_vrs=<lo-hi,...> (the parameters), or always when that key is absent; see adob_checked below.
 *
 * Exchange buffer: when the cfg has exchange_module=<module> (the controller: dobcore.exchange), right after
 * fmi2Instantiate and fmi2Reset the loader calls <module>.take() in the same thread and parses the line the new
 * slave published there (its inputs' and outputs' float64 buffer: address, size, value reference -> slot; see
 * dobcore/exchange.py). fmi2SetReal of inputs only and fmi2GetReal/GetBoolean of exchange variables only are then
 * answered from that memory without entering Python; any other call is forwarded as before. The component the
 * host sees is the loader's own small struct around pythonfmu's.
 *
 * fmi2GetTypesPlatform and fmi2GetVersion answer without Python. When Python cannot be found or started,
 * fmi2Instantiate returns NULL after logging (fmi2Error) what was looked for and how to point the FMU elsewhere.
 *
 * Build (done by harness/build_controller.py):
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmpy>/c-code [-I<python include> -DADOB_HAVE_PYCONFIG]
 *       attractor_dob_loader.c -o <id>.so -ldl -lpthread
 * With ADOB_HAVE_PYCONFIG the PyConfig structure of the build Python's headers is used when the runtime Python
 * has the same major.minor version; otherwise the legacy Py_SetProgramName + Py_InitializeEx path is taken.
 */
#ifdef ADOB_HAVE_PYCONFIG
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* types only (PyConfig, PyStatus); no Python function is called directly */
#endif

#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <dlfcn.h>
#include <glob.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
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
    /* value references whose fmi2Set* can fail (ranges lo..hi); n_set_ranges < 0: every fmi2Set* is checked */
    unsigned long set_lo[ADOB_MAX_LIST], set_hi[ADOB_MAX_LIST];
    int n_set_ranges;
    char exchange_module[128]; /* module whose take() returns the slave's exchange line; "" = none */
} adob_cfg;

/* what the host holds: pythonfmu's component and, when the slave published one, its exchange buffer */
#define ADOB_EX_VRS 256 /* value references below this can be served from the buffer */
typedef struct {
    fmi2Component real;
    double *x;                   /* the slave's buffer, NULL: forward everything */
    size_t nx;
    short real_slot[ADOB_EX_VRS]; /* -1: not in the buffer */
    unsigned char real_writable[ADOB_EX_VRS];
    short bool_slot[ADOB_EX_VRS];
} adob_inst;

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

/* resources/attractor_dob_python.cfg: key=value lines, '#' comments; site and require may repeat. */
static void adob_read_cfg(const char *self, adob_cfg *cfg) {
    memset(cfg, 0, sizeof *cfg);
    cfg->error_status_vr = -1;
    cfg->n_set_ranges = -1;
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
        if (line[0] == '#' || line[0] == '\0') continue;
        char *eq = strchr(line, '=');
        if (eq == NULL) continue;
        *eq = '\0';
        const char *key = line, *val = eq + 1;
        if (strcmp(key, "python_executable") == 0) adob_strlcpy(cfg->python_executable, val, PATH_MAX);
        else if (strcmp(key, "libpython") == 0) adob_strlcpy(cfg->libpython, val, PATH_MAX);
        else if (strcmp(key, "python_version") == 0) adob_strlcpy(cfg->python_version, val, 32);
        else if (strcmp(key, "site") == 0 && cfg->n_site < ADOB_MAX_LIST) adob_strlcpy(cfg->site[cfg->n_site++], val, PATH_MAX);
        else if (strcmp(key, "require") == 0 && cfg->n_require < ADOB_MAX_LIST) adob_strlcpy(cfg->require[cfg->n_require++], val, 128);
        else if (strcmp(key, "exchange_module") == 0) adob_strlcpy(cfg->exchange_module, val, sizeof cfg->exchange_module);
        else if (strcmp(key, "error_status_vr") == 0) {
            char *end = NULL;
            long v = strtol(val, &end, 10);
            cfg->error_status_vr = (end != val && *end == '\0' && v >= 0 && v <= 0xFFFFFFFFL) ? v : -1;
        } else if (strcmp(key, "error_status_set_vrs") == 0) {
            /* "lo-hi,lo-hi,v,...": anything malformed falls back to checking every fmi2Set* */
            int n = 0, ok = 1;
            const char *q = val;
            while (*q != '\0' && ok) {
                char *end = NULL;
                unsigned long lo = strtoul(q, &end, 10), hi = lo;
                if (end == q) { ok = 0; break; }
                q = end;
                if (*q == '-') {
                    hi = strtoul(q + 1, &end, 10);
                    if (end == q + 1 || hi < lo) { ok = 0; break; }
                    q = end;
                }
                if (n == ADOB_MAX_LIST) { ok = 0; break; }
                cfg->set_lo[n] = lo;
                cfg->set_hi[n] = hi;
                ++n;
                if (*q == ',') ++q;
                else if (*q != '\0') ok = 0;
            }
            cfg->n_set_ranges = ok ? n : -1;
        }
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
#undef R
    adob_resolve(h, 0, "Py_SetProgramName", (void **)&py.SetProgramName, err, n);
    return 0;
}

/* Bootstrap run in the interpreter (with the GIL held): add the build environment's site directories when the
 * running Python is the recorded version and they are missing, then import the required modules. */
static const char *adob_bootstrap_src =
    "def _adob():\n"
    "    import sys, os, site\n"
    "    if adob_version == '%d.%d' % sys.version_info[:2]:\n"
    "        for p in [s for s in adob_site.split('\\n') if s]:\n"
    "            if p not in sys.path and os.path.isdir(p):\n"
    "                site.addsitedir(p)\n"
    "    bad = []\n"
    "    for m in [s for s in adob_require.split('\\n') if s]:\n"
    "        try:\n"
    "            __import__(m)\n"
    "        except BaseException as e:\n"
    "            bad.append('%s (%s: %s)' % (m, type(e).__name__, e))\n"
    "    info = 'Python %s, executable %s, prefix %s' % (sys.version.split()[0], sys.executable, sys.prefix)\n"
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
static int adob_bootstrap(int use_recorded_site, char *err, size_t n) {
    static char site[ADOB_MAX_LIST * (PATH_MAX + 1)]; /* static: called under g_lock; keep host stacks small */
    static char require[ADOB_MAX_LIST * 129];
    site[0] = require[0] = '\0';
    if (use_recorded_site)
        for (int i = 0; i < g_cfg.n_site; ++i) adob_appendf(site, sizeof site, "%s\n", g_cfg.site[i]);
    for (int i = 0; i < g_cfg.n_require; ++i) adob_appendf(require, sizeof require, "%s\n", g_cfg.require[i]);

    PyObj d = py.Dict_New();
    if (d == NULL) { snprintf(err, n, "PyDict_New failed"); return -1; }
    int rc = -1;
    if (py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) != 0 ||
        adob_set_str(d, "adob_version", g_cfg.python_version) != 0 || adob_set_str(d, "adob_site", site) != 0 ||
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

/* Start an interpreter in this process. Returns 0 on success. */
static int adob_start_python(const char *exe, char *err, size_t n) {
    const char *ver = py.GetVersion();
#ifdef ADOB_HAVE_PYCONFIG
    char want[16];
    snprintf(want, sizeof want, "%d.%d.", PY_MAJOR_VERSION, PY_MINOR_VERSION);
    if (strncmp(ver, want, strlen(want)) == 0) {
        void (*PreConfig_InitIsolatedConfig)(PyPreConfig *) = dlsym(g_libpython, "PyPreConfig_InitIsolatedConfig");
        PyStatus (*PreInitialize)(const PyPreConfig *) = dlsym(g_libpython, "Py_PreInitialize");
        void (*Config_InitIsolatedConfig)(PyConfig *) = dlsym(g_libpython, "PyConfig_InitIsolatedConfig");
        PyStatus (*Config_SetBytesString)(PyConfig *, wchar_t **, const char *) =
            dlsym(g_libpython, "PyConfig_SetBytesString");
        PyStatus (*InitializeFromConfig)(const PyConfig *) = dlsym(g_libpython, "Py_InitializeFromConfig");
        void (*Config_Clear)(PyConfig *) = dlsym(g_libpython, "PyConfig_Clear");
        int (*Status_Exception)(PyStatus) = dlsym(g_libpython, "PyStatus_Exception");
        if (PreConfig_InitIsolatedConfig && PreInitialize && Config_InitIsolatedConfig && Config_SetBytesString &&
            InitializeFromConfig && Config_Clear && Status_Exception) {
            PyStatus st;
            PyPreConfig pre;
            PreConfig_InitIsolatedConfig(&pre);
            pre.utf8_mode = 1; /* file names and stdio as UTF-8 whatever the host's locale; no locale coercion */
            st = PreInitialize(&pre);
            if (Status_Exception(st)) goto status_error;

            PyConfig config;
            Config_InitIsolatedConfig(&config); /* no PYTHON* env vars, no user site, no signal handlers */
            config.site_import = 1;
            config.install_signal_handlers = 0;
            config.configure_c_stdio = 0;
            config.parse_argv = 0;
            st = Config_SetBytesString(&config, &config.program_name, exe);
            if (!Status_Exception(st)) st = Config_SetBytesString(&config, &config.executable, exe);
            if (!Status_Exception(st)) st = InitializeFromConfig(&config);
            Config_Clear(&config);
            if (Status_Exception(st)) goto status_error;
            return 0;
        status_error:
            snprintf(err, n, "Python initialisation failed: %s%s%s", st.func ? st.func : "", st.func ? ": " : "",
                     st.err_msg ? st.err_msg : (st.exitcode ? "exit requested" : "unknown error"));
            return -1;
        }
    }
#endif
    /* legacy path: any Python 3 (Py_SetProgramName where it still exists) */
    if (py.SetProgramName != NULL) {
        static wchar_t *wexe = NULL; /* must outlive the interpreter */
        if (wexe == NULL) wexe = py.DecodeLocale(exe, NULL);
        if (wexe != NULL) py.SetProgramName(wexe);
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

/* Make Python and pythonfmu's library ready. Called with g_lock held. */
static int adob_prepare(char *err, size_t n) {
    char self[PATH_MAX];
    err[0] = '\0';
    if (adob_self_path(self, sizeof self) != 0) {
        snprintf(err, n, "attractor-dob loader: cannot determine the path of its own library (dladdr failed).");
        return -1;
    }
    adob_read_cfg(self, &g_cfg);

    /* 1. Python already running in the host process? */
    void *isinit = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (isinit != NULL && ((int (*)(void))isinit)()) {
        char e[ADOB_MSG] = "";
        if (adob_resolve_python(RTLD_DEFAULT, e, sizeof e) != 0) {
            snprintf(err, n, "attractor-dob loader: the host runs Python but %s.", e);
            g_failure_is_final = 1;
            return -1;
        }
        int gil = py.GILState_Ensure();
        int rc = adob_bootstrap(1, e, sizeof e);
        py.GILState_Release(gil);
        if (rc != 0) {
            snprintf(err, n, "attractor-dob loader: using the Python of the host process: %s.", e);
            g_failure_is_final = 1;
            return -1;
        }
        char info[ADOB_MSG];
        snprintf(info, sizeof info, "using the host process's Python (%s)", g_info);
        adob_strlcpy(g_info, info, sizeof g_info);
    } else {
        /* 2. find the recorded or the configured Python */
        char exe[PATH_MAX] = "", lib[PATH_MAX] = "", exe_src[PATH_MAX + 64], lib_src[PATH_MAX + 64];
        const char *env_exe = getenv(ADOB_ENV_PYTHON), *env_lib = getenv(ADOB_ENV_LIBPYTHON);
        int exe_from_env = env_exe != NULL && env_exe[0] != '\0';
        if (exe_from_env) {
            adob_strlcpy(exe, env_exe, sizeof exe);
            snprintf(exe_src, sizeof exe_src, "from " ADOB_ENV_PYTHON);
            if (adob_is_dir(exe)) {
                static const char *names[] = {"bin/python3", "bin/python", NULL};
                for (int i = 0; names[i]; ++i) {
                    char c[PATH_MAX + 16];
                    snprintf(c, sizeof c, "%s/%s", env_exe, names[i]);
                    if (adob_is_file(c)) { adob_strlcpy(exe, c, sizeof exe); break; }
                }
            }
        } else {
            adob_strlcpy(exe, g_cfg.python_executable, sizeof exe);
            snprintf(exe_src, sizeof exe_src, "recorded at build time in %s%s", g_cfg.path,
                     g_cfg.found ? "" : ", which is missing");
        }
        if (env_lib != NULL && env_lib[0] != '\0') {
            adob_strlcpy(lib, env_lib, sizeof lib);
            snprintf(lib_src, sizeof lib_src, "from " ADOB_ENV_LIBPYTHON);
        } else if (!exe_from_env) {
            adob_strlcpy(lib, g_cfg.libpython, sizeof lib);
            snprintf(lib_src, sizeof lib_src, "recorded at build time");
        } else if (adob_derive_libpython(exe, lib, sizeof lib) == 0) {
            snprintf(lib_src, sizeof lib_src, "found from the interpreter's installation");
        } else {
            snprintf(lib_src, sizeof lib_src, "searched as libpython3*.so* in the interpreter's <prefix>/lib");
        }
        if (!adob_is_file(exe) || !adob_is_file(lib)) {
            snprintf(err, n,
                     "attractor-dob loader: no usable Python found. Looked for the interpreter '%s' (%s): %s; "
                     "and libpython '%s' (%s): %s.",
                     exe[0] ? exe : "<none>", exe_src, adob_is_file(exe) ? "found" : "NOT FOUND",
                     lib[0] ? lib : "<none>", lib_src, adob_is_file(lib) ? "found" : "NOT FOUND");
            adob_hint(err, n);
            return -1;
        }
        g_libpython = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
        if (g_libpython == NULL) {
            snprintf(err, n, "attractor-dob loader: cannot load libpython '%s' (%s): %s.", lib, lib_src, dlerror());
            adob_hint(err, n);
            return -1;
        }
        char e[ADOB_MSG] = "";
        if (adob_resolve_python(g_libpython, e, sizeof e) != 0) {
            snprintf(err, n, "attractor-dob loader: '%s' is not a usable libpython: %s.", lib, e);
            adob_hint(err, n);
            return -1;
        }
        if (py.IsInitialized()) {
            /* the host had loaded this libpython privately and started it: use it */
            int gil = py.GILState_Ensure();
            int rc = adob_bootstrap(1, e, sizeof e);
            py.GILState_Release(gil);
            if (rc != 0) {
                snprintf(err, n, "attractor-dob loader: using the Python already started in this process: %s.", e);
                g_failure_is_final = 1;
                return -1;
            }
        } else {
            if (adob_start_python(exe, e, sizeof e) != 0) {
                snprintf(err, n, "attractor-dob loader: interpreter '%s' (%s), libpython '%s' (%s): %s.", exe,
                         exe_src, lib, lib_src, e);
                adob_hint(err, n);
                g_failure_is_final = 1; /* a failed initialisation cannot be retried safely */
                return -1;
            }
            /* we hold the GIL as the interpreter's main thread */
            int rc = adob_bootstrap(!exe_from_env, e, sizeof e);
            py.Eval_SaveThread(); /* release the GIL for good: pythonfmu uses PyGILState_Ensure/Release */
            if (rc != 0) {
                snprintf(err, n, "attractor-dob loader: Python started from '%s' (%s) but %s.", exe, exe_src, e);
                adob_hint(err, n);
                g_failure_is_final = 1;
                return -1;
            }
        }
        char info[ADOB_MSG];
        snprintf(info, sizeof info, "started %s (interpreter %s, %s; libpython %s, %s)", g_info, exe, exe_src, lib,
                 lib_src);
        adob_strlcpy(g_info, info, sizeof g_info);
    }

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
/* exchange buffer                                                                                              */
/* ------------------------------------------------------------------------------------------------------------ */

/* "vr:slot[:w],..." into the table; returns -1 on a malformed list or a slot outside the buffer */
static int adob_parse_slots(const char *p, const char *stop, size_t nx, short *slot, unsigned char *writable) {
    while (p < stop && *p != '\0' && *p != ';') {
        char *end = NULL;
        unsigned long vr = strtoul(p, &end, 10);
        if (end == p || *end != ':' || vr >= ADOB_EX_VRS) return -1;
        p = end + 1;
        unsigned long sl = strtoul(p, &end, 10);
        if (end == p || sl >= nx) return -1;
        p = end;
        int w = 0;
        if (p[0] == ':' && p[1] == 'w') { w = 1; p += 2; }
        slot[vr] = (short)sl;
        if (writable != NULL) writable[vr] = (unsigned char)w;
        if (*p == ',') ++p;
    }
    return 0;
}

/* Parse "addr=<hex>;n=<doubles>;real=...;bool=..." (dobcore/exchange.py) into w; 0 on success. */
static int adob_parse_exchange(adob_inst *w, const char *line) {
    const char *a = strstr(line, "addr="), *n = strstr(line, ";n="), *r = strstr(line, ";real="),
               *b = strstr(line, ";bool=");
    if (a == NULL || n == NULL || r == NULL || b == NULL) return -1;
    char *end = NULL;
    unsigned long long addr = strtoull(a + 5, &end, 16);
    if (end == a + 5 || addr == 0) return -1;
    unsigned long nx = strtoul(n + 3, &end, 10);
    if (end == n + 3 || nx == 0 || nx > 4096) return -1;
    for (int i = 0; i < ADOB_EX_VRS; ++i) w->real_slot[i] = w->bool_slot[i] = -1;
    memset(w->real_writable, 0, sizeof w->real_writable);
    if (adob_parse_slots(r + 6, b, nx, w->real_slot, w->real_writable) != 0) return -1;
    if (adob_parse_slots(b + 6, b + strlen(b), nx, w->bool_slot, NULL) != 0) return -1;
    w->nx = nx;
    w->x = (double *)(uintptr_t)addr;
    return 0;
}

/* After fmi2Instantiate/fmi2Reset (g_lock held): fetch the line the new slave published in this thread. Any
 * failure leaves w->x NULL, i.e. every call is forwarded to pythonfmu. */
static void adob_take_exchange(adob_inst *w) {
    w->x = NULL;
    if (g_cfg.exchange_module[0] == '\0') return;
    char src[512];
    snprintf(src, sizeof src,
             "try:\n"
             "    import importlib\n"
             "    adob_line = importlib.import_module('%s').take()\n"
             "except Exception as e:\n"
             "    adob_line = ''\n",
             g_cfg.exchange_module);
    int gil = py.GILState_Ensure();
    PyObj d = py.Dict_New();
    if (d != NULL && py.Dict_SetItemString(d, "__builtins__", py.Eval_GetBuiltins()) == 0) {
        PyObj res = py.Run_StringFlags(src, ADOB_PY_FILE_INPUT, d, d, NULL);
        if (res == NULL) {
            py.Err_Print();
        } else {
            py.DecRef(res);
            PyObj line = py.Dict_GetItemString(d, "adob_line");
            const char *ls = line ? py.Unicode_AsUTF8(line) : NULL;
            if (ls != NULL && ls[0] != '\0' && adob_parse_exchange(w, ls) != 0) w->x = NULL;
        }
    }
    if (d != NULL) py.DecRef(d);
    py.GILState_Release(gil);
}

/* every value reference has a slot (and, with writable, may be set there) */
static int adob_served(const short *slot, const unsigned char *writable, const fmi2ValueReference vr[], size_t nvr) {
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= ADOB_EX_VRS || slot[vr[i]] < 0) return 0;
        if (writable != NULL && !writable[vr[i]]) return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------------------------------------------ */
/* FMI 2.0 functions                                                                                            */
/* ------------------------------------------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    char err[ADOB_MSG];
    int state;
    pthread_mutex_lock(&g_lock);
    if (g_state != ADOB_READY && !(g_state == ADOB_FAILED && g_failure_is_final)) {
        g_state = adob_prepare(g_error, sizeof g_error) == 0 ? ADOB_READY : ADOB_FAILED;
    }
    state = g_state;
    adob_strlcpy(err, g_error, sizeof err);
    pthread_mutex_unlock(&g_lock);
    if (state != ADOB_READY) {
        adob_log(functions, instanceName, fmi2Error, "logStatusError", err);
        return NULL;
    }
    if (loggingOn) adob_log(functions, instanceName, fmi2OK, "logAll", g_info);
    /* pythonfmu keeps a global std::shared_ptr<PyState> that both its static destructor and its
     * __attribute__((destructor)) reset at process exit: the second reset touches freed memory and corrupts the
     * heap (abort "free(): corrupted unsorted chunks" at exit). Its PyState does nothing when Python is already
     * running, as it always is here, so drop it right away through pythonfmu's own finalizePythonInterpreter():
     * the global is then empty and both exit-time resets are no-ops. Serialised with g_lock because pythonfmu
     * touches that global without a lock. */
    adob_inst *w = calloc(1, sizeof *w);
    if (w == NULL) {
        adob_log(functions, instanceName, fmi2Error, "logStatusError", "attractor-dob loader: out of memory");
        return NULL;
    }
    pthread_mutex_lock(&g_lock);
    w->real = real.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn);
    if (g_real_finalize != NULL) g_real_finalize();
    if (w->real != NULL) adob_take_exchange(w);
    pthread_mutex_unlock(&g_lock);
    if (w->real == NULL) {
        free(w);
        return NULL;
    }
    return w;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c == NULL) return;
    adob_inst *w = (adob_inst *)c;
    w->x = NULL;
    if (real.FreeInstance != NULL) real.FreeInstance(w->real);
    free(w);
}

/* c is the loader's adob_inst; from here on c names pythonfmu's component (its library is loaded whenever the
 * instance exists) and w_ the loader's struct */
#define ADOB_GUARD                                                                                              \
    if (c == NULL) return fmi2Error;                                                                            \
    adob_inst *w_ = (adob_inst *)c;                                                                             \
    c = w_->real;                                                                                               \
    (void)w_;

/* Error status mapping. pythonfmu returns fmi2OK for every call whose Python code does not raise, and turns a
 * raised exception into fmi2Fatal; the slave therefore reports what a user can cause (bad parameter, non-finite
 * input, step at the wrong time, parameter set after initialisation) by logging it with status error and setting
 * its hidden Integer variable error_status to 1. After the calls that can fail that way, when pythonfmu said
 * fmi2OK or fmi2Warning, the loader reads error_status (value reference from the cfg key error_status_vr,
 * written by the build step from dobcore.fmu_variables; absent: no check) and returns fmi2Error when it is
 * nonzero. It then clears the flag, so that each call reports its own failure only (the slave itself clears it
 * only at the start of fmi2ExitInitializationMode and fmi2DoStep). Cost: one forwarded fmi2GetInteger per
 * checked call (~7 us with pythonfmu 0.7); a successful doStep and an fmi2Set* of inputs only are not checked
 * (see fmi2DoStep and adob_set_can_fail); one more fmi2SetInteger on the error path. */
/* fmi2Set* of these value references can fail (the cfg's error_status_set_vrs: the parameters, which refuse to
 * change after initialisation); a set of inputs only is not checked, so the usual step (set inputs, doStep)
 * costs one check. Without the key every fmi2Set* is checked. */
static int adob_set_can_fail(const fmi2ValueReference vr[], size_t nvr) {
    if (g_cfg.n_set_ranges < 0) return 1;
    for (size_t i = 0; i < nvr; ++i)
        for (int r = 0; r < g_cfg.n_set_ranges; ++r)
            if (vr[i] >= g_cfg.set_lo[r] && vr[i] <= g_cfg.set_hi[r]) return 1;
    return 0;
}

/* fmi2Error when the slave's error flag is set (then cleared), else st; st when the cfg names no flag. */
static fmi2Status adob_flagged(fmi2Component c, fmi2Status st) {
    if (g_cfg.error_status_vr < 0) return st;
    const fmi2ValueReference vr = (fmi2ValueReference)g_cfg.error_status_vr;
    fmi2Integer flag = 0;
    fmi2Status gs = real.GetInteger(c, &vr, 1, &flag);
    if (gs != fmi2OK && gs != fmi2Warning) return gs > st ? gs : st;
    if (flag == 0) return st;
    const fmi2Integer zero = 0;
    real.SetInteger(c, &vr, 1, &zero);
    return fmi2Error;
}

static fmi2Status adob_checked(fmi2Component c, fmi2Status st) {
    if (st != fmi2OK && st != fmi2Warning) return st;
    return adob_flagged(c, st);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ADOB_GUARD return real.SetDebugLogging(c, loggingOn, nCategories, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ADOB_GUARD return adob_checked(
        c, real.SetupExperiment(c, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ADOB_GUARD return adob_checked(c, real.EnterInitializationMode(c));
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ADOB_GUARD return adob_checked(c, real.ExitInitializationMode(c));
}
fmi2Status fmi2Terminate(fmi2Component c) { ADOB_GUARD return real.Terminate(c); }
/* pythonfmu's reset makes a new Python slave, which publishes a new buffer */
fmi2Status fmi2Reset(fmi2Component c) {
    ADOB_GUARD
    pthread_mutex_lock(&g_lock);
    w_->x = NULL;
    fmi2Status st = real.Reset(c);
    adob_take_exchange(w_);
    pthread_mutex_unlock(&g_lock);
    return st;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ADOB_GUARD
    if (w_->x != NULL && adob_served(w_->real_slot, NULL, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) value[i] = w_->x[w_->real_slot[vr[i]]];
        return fmi2OK;
    }
    return real.GetReal(c, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ADOB_GUARD return real.GetInteger(c, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ADOB_GUARD
    if (w_->x != NULL && adob_served(w_->bool_slot, NULL, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) value[i] = w_->x[w_->bool_slot[vr[i]]] != 0.0 ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return real.GetBoolean(c, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ADOB_GUARD return real.GetString(c, vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ADOB_GUARD
    if (w_->x != NULL && adob_served(w_->real_slot, w_->real_writable, vr, nvr)) {
        for (size_t i = 0; i < nvr; ++i) w_->x[w_->real_slot[vr[i]]] = value[i];
        return fmi2OK;
    }
    fmi2Status st = real.SetReal(c, vr, nvr, value);
    return adob_set_can_fail(vr, nvr) ? adob_checked(c, st) : st;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ADOB_GUARD fmi2Status st = real.SetInteger(c, vr, nvr, value);
    return adob_set_can_fail(vr, nvr) ? adob_checked(c, st) : st;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ADOB_GUARD fmi2Status st = real.SetBoolean(c, vr, nvr, value);
    return adob_set_can_fail(vr, nvr) ? adob_checked(c, st) : st;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ADOB_GUARD fmi2Status st = real.SetString(c, vr, nvr, value);
    return adob_set_can_fail(vr, nvr) ? adob_checked(c, st) : st;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { ADOB_GUARD return real.GetFMUstate(c, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { ADOB_GUARD return real.SetFMUstate(c, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { ADOB_GUARD return real.FreeFMUstate(c, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    ADOB_GUARD return real.SerializedFMUstateSize(c, s, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    ADOB_GUARD return real.SerializeFMUstate(c, s, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    ADOB_GUARD return real.DeSerializeFMUstate(c, bytes, size, s);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    ADOB_GUARD return real.GetDirectionalDerivative(c, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                                    dvUnknown);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ADOB_GUARD return real.SetRealInputDerivatives(c, vr, nvr, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ADOB_GUARD return real.GetRealOutputDerivatives(c, vr, nvr, order, value);
}

/* fmi2DoStep: the slave's do_step returns False when it failed (pythonfmu then says fmi2Discard), so the
 * successful step costs no check; a Discard is turned into fmi2Error when error_status is set (a failure a user
 * caused, logged by the slave), and stays fmi2Discard otherwise. */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ADOB_GUARD fmi2Status st = real.DoStep(c, currentCommunicationPoint, communicationStepSize,
                                           noSetFMUStatePriorToCurrentPoint);
    if (st != fmi2Discard) return st;
    return adob_flagged(c, st);
}
fmi2Status fmi2CancelStep(fmi2Component c) { ADOB_GUARD return real.CancelStep(c); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ADOB_GUARD return real.GetStatus(c, s, value);
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ADOB_GUARD return real.GetRealStatus(c, s, value);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    ADOB_GUARD return real.GetIntegerStatus(c, s, value);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ADOB_GUARD return real.GetBooleanStatus(c, s, value);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    ADOB_GUARD return real.GetStringStatus(c, s, value);
}
