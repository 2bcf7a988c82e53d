/*
 * _ckernel.c -- the CPython binding of the controller's compiled per-sample path (adob_kernel.c).
 *
 * A CPython extension module (dobcore._ckernel) with one type, Kernel, wrapping an AdobKernel (adob_kernel.h: the
 * algorithm in plain C, also compiled into the native FMU). This file holds no algorithm: it converts arguments,
 * reaches the exchange buffer and maps the kernel's codes and messages to Python exceptions. adob_kernel.c is
 * included below, so the extension stays one translation unit (harness/build/extensions.py compiles this file
 * alone).
 *
 * Kernel(**config): the names of dobcore.kernel.config.KERNEL_CONFIG (the fields of AdobConfig, generated into
 * adob_config.h), keywords only, every one given; a missing or unknown name is a TypeError naming it. The module
 * exports CONFIG_NAMES (the names it was compiled with), INPUT_NAMES, OUTPUT_NAMES, N_INPUTS, N_OUTPUTS and MAX_Q;
 * dobcore.kernel.compiled compares them with the Python tables when it imports the module.
 *
 * Kernel methods
 *   sample(theta1, theta2, omega1, omega2, ref1_in, ref2_in) -> (tau1, tau2, d_est1, d_est2, d_fb1, d_fb2, ref1,
 *       ref2, predictor_ready): one sample k. A failed sample raises SampleError (a ValueError) whose args are
 *       (message, code), code as run returns it.
 *   run(buffer, n) -> int: n samples on a float64 buffer laid out as EXCHANGE_LAYOUT (inputs read, outputs
 *       written at each sample); returns n, or the negative code of the sample that failed (adob_sample's codes:
 *       -(i + 1) for input i not finite, -(N_IN + j + 1) for output j non-finite). Either way the failed sample is
 *       undone and its outputs are not written; the samples before it in the same call stay done.
 *   reset(); state() -> bytes; set_state(bytes): restores a state() image after checking every field of it
 *       (adob_state_read); a refused image raises ValueError naming the field and changes nothing.
 *   attributes k, predictor_ready; library_count(axis)
 *
 * The binding uses the limited API of Python 3.9 only: harness/build/extensions.py compiles this file with
 * Py_LIMITED_API=0x03090000 into _ckernel.abi3.so, one binary for every CPython 3.9 and later. Kernel is a heap type
 * (PyType_Spec), its methods take METH_VARARGS, and run() reaches the float64 exchange buffer without Py_buffer (in
 * the limited API only from 3.11): see exchange_buffer. It compiles unchanged against the full API too (the
 * sanitizer test builds it so).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "adob_kernel.c"

typedef struct {
    PyObject_HEAD
    AdobKernel k;
} Kernel;

static void Kernel_dealloc(Kernel *K) {
    PyTypeObject *tp = Py_TYPE(K);
    adob_free(&K->k);
    freefunc tp_free = (freefunc)PyType_GetSlot(tp, Py_tp_free);
    tp_free((PyObject *)K);
    Py_DECREF(tp); /* an instance of a heap type holds a reference to its type */
}

/* one field of AdobConfig from the keywords: present, and of its C type */
static int config_double(PyObject *kwds, const char *name, double *out) {
    PyObject *v = PyDict_GetItemString(kwds, name); /* borrowed */
    if (v == NULL) {
        PyErr_Format(PyExc_TypeError, "Kernel() misses the configuration field %s", name);
        return -1;
    }
    *out = PyFloat_AsDouble(v);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

static int config_long(PyObject *kwds, const char *name, long lo, long hi, long *out) {
    PyObject *v = PyDict_GetItemString(kwds, name);
    if (v == NULL) {
        PyErr_Format(PyExc_TypeError, "Kernel() misses the configuration field %s", name);
        return -1;
    }
    if (!PyLong_Check(v)) { /* bool is an int subclass: flags may come as True/False */
        PyErr_Format(PyExc_TypeError, "Kernel() field %s must be an int", name);
        return -1;
    }
    *out = PyLong_AsLong(v);
    if (*out == -1 && PyErr_Occurred()) return -1;
    if (*out < lo || *out > hi) {
        PyErr_Format(PyExc_ValueError, "Kernel() field %s = %ld is outside %ld..%ld", name, *out, lo, hi);
        return -1;
    }
    return 0;
}

static int config_int(PyObject *kwds, const char *name, int *out) {
    long v;
    if (config_long(kwds, name, INT_MIN, INT_MAX, &v) != 0) return -1;
    *out = (int)v;
    return 0;
}

#define FIELD_double(name) config_double(kwds, #name, &c.name)
#define FIELD_int(name) config_int(kwds, #name, &c.name)
#define FIELD_long(name) config_long(kwds, #name, LONG_MIN, LONG_MAX, &c.name)

/* a keyword that is not a field of AdobConfig: TypeError naming it */
static int unknown_field(PyObject *kwds) {
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (PyDict_Next(kwds, &pos, &key, &value)) {
        if (!PyUnicode_Check(key)) {
            PyErr_SetString(PyExc_TypeError, "Kernel() configuration names must be str");
            return -1;
        }
        int known = 0;
        for (int i = 0; ADOB_CONFIG_NAMES[i] != NULL && !known; ++i)
            known = PyUnicode_CompareWithASCIIString(key, ADOB_CONFIG_NAMES[i]) == 0;
        if (!known) {
            PyErr_Format(PyExc_TypeError, "Kernel() got an unknown configuration field %R", key);
            return -1;
        }
    }
    return 0;
}

/* the whole AdobConfig from the keywords: every field, nothing else */
static int read_config(PyObject *kwds, AdobConfig *out) {
    AdobConfig c;
    memset(&c, 0, sizeof c);
    if (unknown_field(kwds) != 0) return -1;
#define ADOB_READ(type, name) if (FIELD_##type(name) != 0) return -1;
    ADOB_CONFIG_FIELDS(ADOB_READ)
#undef ADOB_READ
    *out = c;
    return 0;
}

static int Kernel_init(Kernel *K, PyObject *args, PyObject *kwds) {
    if (PyTuple_Size(args) != 0 || kwds == NULL) {
        PyErr_SetString(PyExc_TypeError, "Kernel takes the configuration as keywords only (dobcore.kernel.config)");
        return -1;
    }
    AdobConfig c;
    if (read_config(kwds, &c) != 0) return -1;
    char err[200] = "";
    int rc = adob_init(&K->k, &c, err, sizeof err);
    if (rc == -2) {
        PyErr_NoMemory();
        return -1;
    }
    if (rc != 0) {
        PyErr_SetString(PyExc_ValueError, err);
        return -1;
    }
    return 0;
}

/* dobcore._ckernel.SampleError(ValueError): args (message, code), code as adob_sample returns it */
static PyObject *SampleError;

static PyObject *sample_error(const Kernel *K, int rc) {
    char msg[160];
    adob_sample_message(&K->k, rc, msg, sizeof msg);
    PyObject *args = Py_BuildValue("(si)", msg, rc);
    if (args != NULL) {
        PyErr_SetObject(SampleError, args);
        Py_DECREF(args);
    }
    return NULL;
}

static PyObject *outputs_tuple(const double *out) {
    return Py_BuildValue("(ddddddddO)", out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7],
                         out[8] != 0.0 ? Py_True : Py_False);
}

static PyObject *Kernel_sample(Kernel *K, PyObject *args) {
    Py_ssize_t nargs = PyTuple_Size(args);
    if (nargs != N_IN) {
        PyErr_Format(PyExc_TypeError, "sample() takes %d arguments (%zd given)", N_IN, nargs);
        return NULL;
    }
    double in[N_IN], out[N_OUT];
    for (int i = 0; i < N_IN; ++i) {
        in[i] = PyFloat_AsDouble(PyTuple_GetItem(args, i));
        if (in[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    int rc = adob_sample(&K->k, in, out);
    if (rc < 0) return sample_error(K, rc);
    return outputs_tuple(out);
}

/* the exchange buffer without Py_buffer (module init fills these) */
static PyObject *ArrayType;                       /* array.array */
static PyObject *str_typecode, *str_buffer_info; /* interned attribute names */
static PyObject *ctypes_from_buffer, *ctypes_addressof; /* (ctypes.c_char * EXCHANGE_BYTES).from_buffer, addressof */
#define EXCHANGE_BYTES ((Py_ssize_t)((N_IN + N_OUT) * sizeof(double)))

static int too_small(void) {
    PyErr_Format(PyExc_ValueError, "run() needs a buffer of at least %d float64", N_IN + N_OUT);
    return -1;
}

/* The address of run()'s buffer, valid until the samples are done; *hold is released after them.
 *   - an array.array of typecode 'd' (the FMU slave's buffer; exact type): address and length from its
 *     buffer_info(). The address stays valid through the call: an array's memory moves only when Python code
 *     resizes it, and none runs until the samples are done (the GIL is held throughout).
 *   - any other object (numpy arrays, bytearray, other arrays): a writable C-contiguous buffer of at least
 *     EXCHANGE_BYTES through ctypes' (c_char * EXCHANGE_BYTES).from_buffer(obj), which keeps the buffer exported
 *     (it cannot be resized or freed) until *hold is released, as PyObject_GetBuffer did. ctypes is imported on the
 *     first such call. */
/* the array.array of typecode 'd' case of exchange_buffer: 1 with *buf set, 0 when obj is not one, -1 on error */
static int array_buffer(PyObject *obj, double **buf) {
    if ((PyObject *)Py_TYPE(obj) != ArrayType) return 0;
    PyObject *tc = PyObject_GetAttr(obj, str_typecode);
    if (tc == NULL) return -1;
    int is_double = PyUnicode_CompareWithASCIIString(tc, "d") == 0;
    Py_DECREF(tc);
    if (!is_double) return 0;
    PyObject *info = PyObject_CallMethodObjArgs(obj, str_buffer_info, NULL);
    if (info == NULL) return -1;
    void *addr = NULL;
    Py_ssize_t len = -1;
    if (PyTuple_Check(info) && PyTuple_Size(info) == 2) {
        addr = PyLong_AsVoidPtr(PyTuple_GetItem(info, 0));
        if (!PyErr_Occurred()) len = PyLong_AsSsize_t(PyTuple_GetItem(info, 1));
    }
    Py_DECREF(info);
    if (PyErr_Occurred()) return -1;
    if (addr == NULL || len < N_IN + N_OUT) return too_small();
    *buf = addr;
    return 1;
}

/* ctypes' (c_char * EXCHANGE_BYTES).from_buffer and ctypes.addressof, imported once; 0, or -1 on error */
static int import_ctypes_view(void) {
    if (ctypes_from_buffer != NULL) return 0;
    PyObject *ctypes = PyImport_ImportModule("ctypes");
    if (ctypes == NULL) return -1;
    PyObject *c_char = PyObject_GetAttrString(ctypes, "c_char");
    PyObject *size = PyLong_FromSsize_t(EXCHANGE_BYTES);
    PyObject *array_type = c_char && size ? PyNumber_Multiply(c_char, size) : NULL;
    PyObject *from_buffer = array_type ? PyObject_GetAttrString(array_type, "from_buffer") : NULL;
    PyObject *addressof = from_buffer ? PyObject_GetAttrString(ctypes, "addressof") : NULL;
    Py_XDECREF(c_char);
    Py_XDECREF(size);
    Py_XDECREF(array_type);
    Py_DECREF(ctypes);
    if (addressof == NULL) {
        Py_XDECREF(from_buffer);
        return -1;
    }
    ctypes_from_buffer = from_buffer;
    ctypes_addressof = addressof;
    return 0;
}

static int exchange_buffer(PyObject *obj, double **buf, PyObject **hold) {
    *hold = NULL;
    int rc = array_buffer(obj, buf);
    if (rc != 0) return rc < 0 ? -1 : 0;
    if (import_ctypes_view() != 0) return -1;
    PyObject *view = PyObject_CallFunctionObjArgs(ctypes_from_buffer, obj, NULL);
    if (view == NULL) {
        if (PyErr_ExceptionMatches(PyExc_ValueError)) { /* ctypes: "Buffer size too small ..." */
            PyErr_Clear();
            return too_small();
        }
        return -1; /* TypeError: not a buffer, not writable or not C contiguous (ctypes' message) */
    }
    PyObject *addr = PyObject_CallFunctionObjArgs(ctypes_addressof, view, NULL);
    void *p = addr ? PyLong_AsVoidPtr(addr) : NULL;
    Py_XDECREF(addr);
    if (p == NULL) {
        Py_DECREF(view);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "run(): the buffer has no address");
        return -1;
    }
    *buf = p;
    *hold = view;
    return 0;
}

/* run(buffer, n): n samples on a float64 buffer [inputs (6) | outputs (9)]; n, or the code of the failed sample */
static PyObject *Kernel_run(Kernel *K, PyObject *args) {
    if (PyTuple_Size(args) != 2) {
        PyErr_SetString(PyExc_TypeError, "run(buffer, n) takes 2 arguments");
        return NULL;
    }
    Py_ssize_t n = PyLong_AsSsize_t(PyTuple_GetItem(args, 1));
    if (n == -1 && PyErr_Occurred()) return NULL;
    double *buf = NULL;
    PyObject *hold = NULL;
    if (exchange_buffer(PyTuple_GetItem(args, 0), &buf, &hold) != 0) return NULL;
    Py_ssize_t done = 0;
    int rc = 0;
    for (; done < n; ++done) {
        rc = adob_sample(&K->k, buf, buf + N_IN);
        if (rc < 0) break;
    }
    Py_XDECREF(hold);
    return PyLong_FromSsize_t(rc < 0 ? (Py_ssize_t)rc : done);
}

static PyObject *Kernel_reset(Kernel *K, PyObject *unused) {
    (void)unused;
    adob_reset(&K->k);
    Py_RETURN_NONE;
}

static PyObject *Kernel_state(Kernel *K, PyObject *unused) {
    (void)unused;
    PyObject *bytes = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)adob_state_size(&K->k));
    if (bytes == NULL) return NULL;
    char *p = PyBytes_AsString(bytes);
    if (p == NULL) {
        Py_DECREF(bytes);
        return NULL;
    }
    adob_state_write(&K->k, p);
    return bytes;
}

/* set_state(image): parse, check every field, then commit; a refused image changes nothing */
static PyObject *Kernel_set_state(Kernel *K, PyObject *arg) {
    char *p;
    Py_ssize_t len;
    if (PyBytes_AsStringAndSize(arg, &p, &len) != 0) return NULL;
    char err[480];
    if (adob_state_read(&K->k, p, (size_t)len, err, sizeof err) != 0) {
        PyErr_SetString(PyExc_ValueError, err);
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Kernel_get_k(Kernel *K, void *c) { (void)c; return PyLong_FromLongLong(K->k.s.k); }

static PyObject *Kernel_get_ready(Kernel *K, void *c) {
    (void)c;
    return PyBool_FromLong(adob_ready(&K->k));
}

static PyObject *Kernel_library_count(Kernel *K, PyObject *arg) {
    long ax = PyLong_AsLong(arg);
    if (ax == -1 && PyErr_Occurred()) return NULL;
    if (ax < 0 || ax > 1) {
        PyErr_Format(PyExc_ValueError, "axis %ld is not allowed: 0 or 1", ax);
        return NULL;
    }
    long count, kept;
    adob_library_count(&K->k, (int)ax, &count, &kept);
    return Py_BuildValue("(ll)", count, kept);
}

static PyObject *Kernel_get_delay(Kernel *K, void *c) {
    (void)c;
    return PyLong_FromLong(adob_delay_in_use(&K->k));
}

/* output_delay = auto: (sample, message) of the last switch, or None */
static PyObject *Kernel_get_delay_switch(Kernel *K, void *c) {
    (void)c;
    char msg[400];
    long long k = adob_delay_message(&K->k, msg, sizeof msg);
    if (k < 0) Py_RETURN_NONE;
    return Py_BuildValue("(Ls)", k, msg);
}

static PyMethodDef Kernel_methods[] = {
    {"sample", (PyCFunction)Kernel_sample, METH_VARARGS, "one sample; returns the 9 outputs"},
    {"run", (PyCFunction)Kernel_run, METH_VARARGS, "n samples on an exchange buffer"},
    {"reset", (PyCFunction)Kernel_reset, METH_NOARGS, "back to the state after construction"},
    {"state", (PyCFunction)Kernel_state, METH_NOARGS, "the whole running state as bytes"},
    {"set_state", (PyCFunction)Kernel_set_state, METH_O, "restore a state() of a kernel of the same parameters"},
    {"library_count", (PyCFunction)Kernel_library_count, METH_O, "(rows ever appended, rows kept) of an axis"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Kernel_getset[] = {
    {"k", (getter)Kernel_get_k, NULL, "index of the next sample", NULL},
    {"predictor_ready", (getter)Kernel_get_ready, NULL, "every actuated attractor predictor is on", NULL},
    {"output_delay_detected", (getter)Kernel_get_delay, NULL, "output delay compensated in the last sample", NULL},
    {"delay_switch", (getter)Kernel_get_delay_switch, NULL,
     "output_delay = auto: (sample, message) of the last switch, or None", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyType_Slot Kernel_slots[] = {
    {Py_tp_doc, (void *)"compiled per-sample path of dobcore.controller.Controller (see dobcore.kernel.compiled)"},
    {Py_tp_new, (void *)PyType_GenericNew},
    {Py_tp_init, (void *)Kernel_init},
    {Py_tp_dealloc, (void *)Kernel_dealloc},
    {Py_tp_methods, (void *)Kernel_methods},
    {Py_tp_getset, (void *)Kernel_getset},
    {0, NULL},
};

static PyType_Spec Kernel_spec = {"dobcore._ckernel.Kernel", sizeof(Kernel), 0, Py_TPFLAGS_DEFAULT, Kernel_slots};

/* adob_predict_series on len bytes of float64 (possibly unaligned) into out (len bytes) */
static int series_through(const AdobConfig *c, const char *series, size_t len, char *out, char *err, size_t n) {
    size_t count = len / sizeof(double);
    double *x = malloc(sizeof(double) * (count ? count : 1)), *y = malloc(sizeof(double) * (count ? count : 1));
    int rc = x && y ? 0 : -2;
    if (rc == 0) {
        memcpy(x, series, len); /* aligned copies of the bytes */
        rc = adob_predict_series(c, x, count, y, err, n);
        if (rc == 0) memcpy(out, y, len);
    }
    free(x);
    free(y);
    return rc;
}

/* predict_series(series, **config) -> bytes: the one-step predictions of a float64 series (bytes, native order)
 * through one predictor (adob_predict_series) */
static PyObject *predict_series(PyObject *self, PyObject *args, PyObject *kwds) {
    (void)self;
    char *series;
    Py_ssize_t len;
    if (PyTuple_Size(args) != 1 || kwds == NULL) {
        PyErr_SetString(PyExc_TypeError, "predict_series(series_bytes, **config)");
        return NULL;
    }
    if (PyBytes_AsStringAndSize(PyTuple_GetItem(args, 0), &series, &len) != 0) return NULL;
    if (len % (Py_ssize_t)sizeof(double) != 0) {
        PyErr_Format(PyExc_ValueError, "predict_series: %zd bytes are not a whole number of float64", len);
        return NULL;
    }
    AdobConfig c;
    if (read_config(kwds, &c) != 0) return NULL;
    PyObject *out = PyBytes_FromStringAndSize(NULL, len);
    char *p = out ? PyBytes_AsString(out) : NULL;
    char err[200] = "";
    int rc = p == NULL ? -3 : series_through(&c, series, (size_t)len, p, err, sizeof err);
    if (rc == 0) return out;
    Py_XDECREF(out);
    if (rc == -2) return PyErr_NoMemory();
    if (rc == -1) PyErr_SetString(PyExc_ValueError, err);
    return NULL; /* -3: the bytes object's error is set */
}

static PyMethodDef module_methods[] = {
    {"predict_series", (PyCFunction)(void (*)(void))predict_series, METH_VARARGS | METH_KEYWORDS,
     "one-step predictions of a float64 series (bytes) through one predictor of the given configuration"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "_ckernel", "compiled per-sample path of the controller (see dobcore.kernel.compiled)", -1,
    module_methods, NULL, NULL, NULL, NULL,
};

static int add_sample_error(PyObject *m) {
    SampleError = PyErr_NewExceptionWithDoc(
        "dobcore._ckernel.SampleError",
        "a sample refused by Kernel.sample: args are (message, code), code as Kernel.run returns it", PyExc_ValueError,
        NULL);
    if (SampleError == NULL) return -1;
    Py_INCREF(SampleError);
    if (PyModule_AddObject(m, "SampleError", SampleError) < 0) {
        Py_DECREF(SampleError);
        return -1;
    }
    return 0;
}

/* m.<attr> = a tuple of the n names (n < 0: up to the NULL that ends names) */
static int add_names(PyObject *m, const char *attr, const char *const *names, int n) {
    if (n < 0)
        for (n = 0; names[n] != NULL; ++n) {
        }
    PyObject *tuple = PyTuple_New(n);
    if (tuple == NULL) return -1;
    for (int j = 0; j < n; ++j) {
        PyObject *s = PyUnicode_FromString(names[j]);
        if (s == NULL || PyTuple_SetItem(tuple, j, s) < 0) { /* PyTuple_SetItem steals s */
            Py_DECREF(tuple);
            return -1;
        }
    }
    if (PyModule_AddObject(m, attr, tuple) < 0) {
        Py_DECREF(tuple);
        return -1;
    }
    return 0;
}

static const char *const INPUT_NAMES[N_IN] = ADOB_INPUT_NAME_LIST;

/* array.array and the attribute names run() uses (see exchange_buffer) */
static int init_exchange_access(void) {
    if (ArrayType != NULL) return 0;
    PyObject *array = PyImport_ImportModule("array");
    if (array == NULL) return -1;
    ArrayType = PyObject_GetAttrString(array, "array");
    Py_DECREF(array);
    str_typecode = PyUnicode_InternFromString("typecode");
    str_buffer_info = PyUnicode_InternFromString("buffer_info");
    return ArrayType && str_typecode && str_buffer_info ? 0 : -1;
}

PyMODINIT_FUNC PyInit__ckernel(void) {
    if (init_exchange_access() < 0) return NULL;
    PyObject *kernel_type = PyType_FromSpec(&Kernel_spec);
    if (kernel_type == NULL) return NULL;
    PyObject *m = PyModule_Create(&kernel_module);
    if (m == NULL) {
        Py_DECREF(kernel_type);
        return NULL;
    }
    if (PyModule_AddObject(m, "Kernel", kernel_type) < 0) { /* steals kernel_type on success */
        Py_DECREF(kernel_type);
        Py_DECREF(m);
        return NULL;
    }
    PyModule_AddIntConstant(m, "N_INPUTS", N_IN);
    PyModule_AddIntConstant(m, "N_OUTPUTS", N_OUT);
    PyModule_AddIntConstant(m, "MAX_Q", KMAX_Q);
    if (add_sample_error(m) < 0 || add_names(m, "OUTPUT_NAMES", ADOB_OUTPUT_NAMES, N_OUT) < 0 ||
        add_names(m, "INPUT_NAMES", INPUT_NAMES, N_IN) < 0 || add_names(m, "CONFIG_NAMES", ADOB_CONFIG_NAMES, -1) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
