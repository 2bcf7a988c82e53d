/* python_boot.c -- the loader's Python: the C API resolved at run time, the cfg the build recorded
 * (resources/attractor_dob_python.cfg), finding, loading and starting libpython or using the host's, the bootstrap
 * that imports the required modules, and pythonfmu's library whose fmi2 functions the backend forwards to.
 * Part of the loader's translation unit (included by attractor_dob_loader.c). */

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

/* The oldest CPython the FMU runs on (its code and the stable-ABI kernel need 3.9); newer ones are tried. */
#define ADOB_MIN_PY_MAJOR 3
#define ADOB_MIN_PY_MINOR 9
#define ADOB_SUPPORTED "CPython 3.9 or newer (tested with 3.9 to 3.13)"

/* 0 when the Python whose Py_GetVersion() is ver is supported, else -1 with "Python X.Y.Z ... is not supported"
 * in err (what names it: where) */
static int adob_check_version(const char *ver, const char *where, char *err, size_t n) {
    int major = 0, minor = 0;
    if (ver != NULL && sscanf(ver, "%d.%d", &major, &minor) == 2 &&
        (major > ADOB_MIN_PY_MAJOR || (major == ADOB_MIN_PY_MAJOR && minor >= ADOB_MIN_PY_MINOR)))
        return 0;
    char v[32];
    size_t k = 0;
    while (ver != NULL && ver[k] != '\0' && ver[k] != ' ' && k + 1 < sizeof v) v[k] = ver[k], ++k;
    v[k] = '\0';
    snprintf(err, n, "attractor-dob loader: Python %s (%s) is not supported: this FMU runs on " ADOB_SUPPORTED
             "; nothing was started.", k ? v : "of unknown version", where);
    return -1;
}

/* 1. Python already runs in the host process: bootstrap in it. 0 on success, else fills err. */
static int adob_use_host_python(char *err, size_t n) {
    char e[ADOB_MSG] = "";
    if (adob_resolve_python(RTLD_DEFAULT, e, sizeof e) != 0) {
        snprintf(err, n, "attractor-dob loader: the host runs Python but %s.", e);
        g_failure_is_final = 1;
        return -1;
    }
    if (adob_check_version(py.GetVersion(), "the host process's Python", err, n) != 0) {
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
    if (adob_load_python(&c, err, n) != 0) return -1;
    char where[2 * PATH_MAX + 160];
    snprintf(where, sizeof where, "interpreter %s, %s; libpython %s, %s", c.exe, c.exe_src, c.lib, c.lib_src);
    if (adob_check_version(py.GetVersion(), where, err, n) != 0) {
        adob_hint(err, n);
        dlclose(g_libpython); /* loaded, never initialised: another Python may be chosen by the next attempt */
        g_libpython = NULL;
        return -1;
    }
    if (adob_start_loaded_python(&c, err, n) != 0) return -1;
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
