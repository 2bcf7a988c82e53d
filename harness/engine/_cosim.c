/*
 * _cosim.c -- the master's inner loop in C (harness.engine._cosim.advance), the compiled runner of harness.engine.master.
 *
 * It makes exactly the fmi2 calls of the Python runner in master.py (same order, same arguments, same records)
 * through the FMUs' own function pointers as fmpy loaded them, without a Python statement per call. It runs
 * with the GIL held: the FMUs' callbacks (the logger, pythonfmu's slave) take it again in this thread.
 *
 * advance(plan, k_stop) reads what it needs from the loop plan (harness.engine.master._LoopPlan) BY ATTRIBUTE NAME
 * (table PLAN_* below): the function pointers and instances as integers, the value references, exchange buffers
 * and records as buffers (their lengths give the counts and are checked against the run's samples), and its
 * position plan.k, plan.j, plan.phase. A missing or mistyped attribute is a TypeError naming it.
 *
 * One communication step (k, j), t = (k M + j) h, is the phase sequence of the enum below (exported to Python as
 * the PHASE_* constants, and as PHASES: per phase (component, fmi2 call, 1 if the call's time is t + h), None for
 * the phases that make no call). A call that returns more than fmi2Warning (set/get) or anything but fmi2OK or
 * logs a message (doStep) is an event: advance returns (k, j, phase, status) and the caller decides (stop with
 * the FMU's message, or keep a warning and resume at phase + 1). Returns (k_stop, 0, 0, -1) when the samples up
 * to k_stop are done.
 *
 * Optional plan attributes, each may be None:
 *   timing  a float64 buffer of 3 that accumulates the wall time of the controller's and the plant's fmi2DoStep
 *           calls (s) and holds the cost of one clock pair (s), for the benchmark of the master's overhead
 *           (harness/bench/bench_harness.py);
 *   noise   (n x npo float64, the draw of sample k): in PHASE_C_SET the controller gets mbuf = plant outputs +
 *           noise[k] instead of the outputs, and meas[k] = mbuf at j == 0;
 *   dext    (n M x 2 float64, the external disturbance at each communication point) with dvr (the plant's two
 *           d_ext value references): in PHASE_P_SET_GS, after the Gauss-Seidel torques, a second plant
 *           fmi2SetReal(d_ext = dext[k M + j]); drec[k] = its mean over the sample (dsum: running sum).
 *   enc_lsb, enc_src, enc_prev, enc_hold (npo float64 each, with the float enc_ts = Ts): an encoder
 *           (harness/encoder.py): at j == 0 read_encoder quantizes output q to enc_lsb[q] * nearbyint(v / enc_lsb[q])
 *           + enc_off[q] where enc_lsb[q] > 0 (v - enc_off[q] inside the rint), replaces a rate whose enc_src[q] >= 0 by the backward difference of that
 *           output's quantized value over enc_ts (0 at k == 0), keeps the quantized values in enc_prev; the
 *           controller gets enc_hold (plus noise[k]) over the sample's steps, and meas[k] records it;
 *   rext    (n M x 2 float64, the scenario's reference at each communication point) with rvr (the controller's
 *           theta1_ref, theta2_ref value references): in PHASE_C_SET, after the measurements, a second
 *           controller fmi2SetReal(theta*_ref = rext[k M + j]).
 *   These are the Python runner's operations in its order, so the two runners stay bit-identical.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <time.h>

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef int (*set_real_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);
typedef int (*get_bool_t)(void *, const unsigned int *, size_t, int *);
typedef int (*do_step_t)(void *, double, double, int);

enum phase {
    PHASE_RECORD_PLANT = 0, /* record the plant's outputs at t_k (j == 0) */
    PHASE_C_SET = 1,        /* controller fmi2SetReal(plant outputs) */
    PHASE_P_SET_JACOBI = 2, /* Jacobi: plant fmi2SetReal(controller outputs) */
    PHASE_C_STEP = 3,       /* controller fmi2DoStep(t, h) */
    PHASE_C_GET = 4,        /* controller fmi2GetReal(outputs) */
    PHASE_RECORD_C = 5,     /* record the controller's outputs, fmi2GetBoolean (j == 0) */
    PHASE_P_SET_GS = 6,     /* Gauss-Seidel: plant fmi2SetReal(controller outputs); d_ext */
    PHASE_P_STEP = 7,       /* plant fmi2DoStep(t, h) */
    PHASE_P_GET = 8,        /* plant fmi2GetReal(outputs) */
    PHASE_END = 9           /* end of step (end of sample when j == M - 1) */
};

/* The plan: what advance reads from harness.engine.master._LoopPlan, by name. */
typedef struct {
    set_real_t C_set, P_set;
    get_real_t C_get, P_get;
    get_bool_t C_getb;
    do_step_t C_step, P_step;
    void *P, *C;
    const unsigned int *Vpo, *Vpi, *Vci, *Vco, *Vb, *Vd, *Vr;
    double *pbuf, *cbuf, *rec_p, *rec_c, *rec_b, *rec_tau, *wn, *tsum;
    int *bbuf;
    double *noise, *meas, *mbuf, *dext, *drec, *dsum, *timing; /* optional: NULL */
    double *enc_lsb, *enc_off, *enc_src, *enc_prev, *enc_hold, *rext, *rbuf; /* optional: NULL */
    double enc_ts;
    int npo, npi, nco, nb, nbw, M, jacobi, iw1, iw2;
    double h;
    PyObject *cmsg, *pmsg;
    Py_ssize_t cseen, pseen;
    Py_buffer views[32];
    int nviews;
} plan_t;

static int grew(PyObject *list, Py_ssize_t seen) { return PyList_GET_SIZE(list) > seen; }

static PyObject *attr(PyObject *plan, const char *name) {
    PyObject *o = PyObject_GetAttrString(plan, name);
    if (o == NULL) PyErr_Format(PyExc_TypeError, "advance: the plan has no attribute %s", name);
    return o;
}

/* an integer attribute (an address, a count, a flag) */
static int get_ull(PyObject *plan, const char *name, unsigned long long *out) {
    PyObject *o = attr(plan, name);
    if (o == NULL) return 0;
    *out = PyLong_AsUnsignedLongLong(o);
    Py_DECREF(o);
    if (PyErr_Occurred()) {
        PyErr_Format(PyExc_TypeError, "advance: plan.%s is not a non-negative integer", name);
        return 0;
    }
    return 1;
}

static int get_int(PyObject *plan, const char *name, int *out) {
    unsigned long long v;
    if (!get_ull(plan, name, &v)) return 0;
    *out = (int)v;
    return 1;
}

/* a float attribute */
static int get_double(PyObject *plan, const char *name, double *out) {
    PyObject *o = attr(plan, name);
    if (o == NULL) return 0;
    *out = PyFloat_AsDouble(o);
    Py_DECREF(o);
    if (PyErr_Occurred()) {
        PyErr_Format(PyExc_TypeError, "advance: plan.%s is not a number", name);
        return 0;
    }
    return 1;
}

/* a writable C-contiguous buffer attribute of items of `itemsize` bytes, at least `need` items (None: NULL when
   optional); *count receives its number of items when count is not NULL */
static int get_buf(plan_t *pl, PyObject *plan, const char *name, void **out, Py_ssize_t itemsize, Py_ssize_t need,
                   int optional, int *count) {
    PyObject *o = attr(plan, name);
    *out = NULL;
    if (o == NULL) return 0;
    if (o == Py_None && optional) {
        Py_DECREF(o);
        return 1;
    }
    Py_buffer *v = &pl->views[pl->nviews];
    int ok = PyObject_GetBuffer(o, v, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) == 0;
    Py_DECREF(o);
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "advance: plan.%s is not a writable contiguous buffer", name);
        return 0;
    }
    pl->nviews++;
    if (v->itemsize != itemsize || v->len / itemsize < need) {
        PyErr_Format(PyExc_ValueError, "advance: plan.%s has %zd items of %zd bytes; %zd items of %zd bytes needed",
                     name, v->len / (v->itemsize ? v->itemsize : 1), v->itemsize, need, itemsize);
        return 0;
    }
    if (count != NULL) *count = (int)(v->len / itemsize);
    *out = v->buf;
    return 1;
}

static void release(plan_t *pl) {
    for (int i = 0; i < pl->nviews; ++i) PyBuffer_Release(&pl->views[i]);
    pl->nviews = 0;
}

#define U sizeof(unsigned int)
#define D sizeof(double)

/* one buffer attribute of the plan: get_buf's arguments */
typedef struct {
    const char *name;
    void **out;
    Py_ssize_t itemsize, need;
    int optional;
    int *count;
} want_t;

static int get_bufs(plan_t *pl, PyObject *plan, const want_t *w, size_t n) {
    for (size_t i = 0; i < n; ++i)
        if (!get_buf(pl, plan, w[i].name, w[i].out, w[i].itemsize, w[i].need, w[i].optional, w[i].count)) return 0;
    return 1;
}

#define N_OF(a) (sizeof(a) / sizeof((a)[0]))

/* the functions, instances, value references and exchange buffers */
static int read_calls(plan_t *pl, PyObject *plan) {
    unsigned long long a[9];
    const char *names[] = {"c_set", "c_step", "c_get", "c_getb", "p_set", "p_step", "p_get", "pc", "cc"};
    for (int i = 0; i < 9; ++i)
        if (!get_ull(plan, names[i], &a[i])) return 0;
    pl->C_set = (set_real_t)(uintptr_t)a[0];
    pl->C_step = (do_step_t)(uintptr_t)a[1];
    pl->C_get = (get_real_t)(uintptr_t)a[2];
    pl->C_getb = (get_bool_t)(uintptr_t)a[3];
    pl->P_set = (set_real_t)(uintptr_t)a[4];
    pl->P_step = (do_step_t)(uintptr_t)a[5];
    pl->P_get = (get_real_t)(uintptr_t)a[6];
    pl->P = (void *)(uintptr_t)a[7];
    pl->C = (void *)(uintptr_t)a[8];
    const want_t vrs[] = {  /* the counts come from these lengths */
        {"p_out_vr", (void **)&pl->Vpo, U, 1, 0, &pl->npo}, {"p_in_vr", (void **)&pl->Vpi, U, 1, 0, &pl->npi},
        {"c_out_vr", (void **)&pl->Vco, U, 1, 0, &pl->nco}, {"c_bool_vr", (void **)&pl->Vb, U, 0, 0, &pl->nb},
    };
    if (!get_bufs(pl, plan, vrs, N_OF(vrs))) return 0;
    pl->nbw = pl->nb > 0 ? pl->nb : 1;
    const want_t bufs[] = {
        {"c_in_vr", (void **)&pl->Vci, U, pl->npo, 0, NULL}, {"pbuf", (void **)&pl->pbuf, D, pl->npo, 0, NULL},
        {"cbuf", (void **)&pl->cbuf, D, pl->nco, 0, NULL},   {"bbuf", (void **)&pl->bbuf, sizeof(int), pl->nbw, 0, NULL},
    };
    if (!get_bufs(pl, plan, bufs, N_OF(bufs))) return 0;
    if (pl->npi > pl->nco) {
        PyErr_SetString(PyExc_ValueError, "advance: more plant inputs than controller outputs");
        return 0;
    }
    return 1;
}

/* the records, up to k_stop samples, and the optional exogenous inputs and timing */
static int read_records(plan_t *pl, PyObject *plan, Py_ssize_t k_stop) {
    const want_t recs[] = {
        {"rec_p", (void **)&pl->rec_p, D, k_stop * pl->npo, 0, NULL},
        {"rec_c", (void **)&pl->rec_c, D, k_stop * pl->nco, 0, NULL},
        {"rec_b", (void **)&pl->rec_b, D, k_stop * pl->nbw, 0, NULL},
        {"rec_tau", (void **)&pl->rec_tau, D, k_stop * pl->npi, 0, NULL},
        {"omega_next", (void **)&pl->wn, D, k_stop * 2, 0, NULL},
        {"tsum", (void **)&pl->tsum, D, pl->npi, 0, NULL},
        {"noise", (void **)&pl->noise, D, k_stop * pl->npo, 1, NULL},
        {"dext", (void **)&pl->dext, D, k_stop * pl->M * 2, 1, NULL},
        {"timing", (void **)&pl->timing, D, 3, 1, NULL},
        {"enc_lsb", (void **)&pl->enc_lsb, D, pl->npo, 1, NULL},
        {"rext", (void **)&pl->rext, D, k_stop * pl->M * 2, 1, NULL},
    };
    if (!get_bufs(pl, plan, recs, N_OF(recs))) return 0;
    const want_t enc[] = {  /* what the encoder needs */
        {"enc_src", (void **)&pl->enc_src, D, pl->npo, 0, NULL}, {"enc_off", (void **)&pl->enc_off, D, pl->npo, 0, NULL}, {"enc_prev", (void **)&pl->enc_prev, D, pl->npo, 0, NULL},
        {"enc_hold", (void **)&pl->enc_hold, D, pl->npo, 0, NULL},
    };
    const want_t ref[] = {{"rvr", (void **)&pl->Vr, U, 2, 0, NULL}, {"rbuf", (void **)&pl->rbuf, D, 2, 0, NULL}};
    if (pl->enc_lsb && (!get_bufs(pl, plan, enc, N_OF(enc)) || !get_double(plan, "enc_ts", &pl->enc_ts))) return 0;
    if (pl->rext && !get_bufs(pl, plan, ref, N_OF(ref))) return 0;
    const want_t noisy[] = {  /* what the noise needs */
        {"meas", (void **)&pl->meas, D, k_stop * pl->npo, 0, NULL}, {"mbuf", (void **)&pl->mbuf, D, pl->npo, 0, NULL},
    };
    const want_t dist[] = {  /* what the external disturbance needs */
        {"dvr", (void **)&pl->Vd, U, 2, 0, NULL}, {"drec", (void **)&pl->drec, D, k_stop * 2, 0, NULL},
        {"dsum", (void **)&pl->dsum, D, 2, 0, NULL},
    };
    if ((pl->noise || pl->enc_lsb) && !get_bufs(pl, plan, noisy, N_OF(noisy))) return 0;
    return !pl->dext || get_bufs(pl, plan, dist, N_OF(dist));
}

/* the lists the FMUs' messages are appended to (a doStep that logs one is an event) */
static int read_messages(plan_t *pl, PyObject *plan) {
    pl->cmsg = attr(plan, "c_messages");
    pl->pmsg = attr(plan, "p_messages");
    if (pl->cmsg == NULL || pl->pmsg == NULL) return 0;
    if (!PyList_Check(pl->cmsg) || !PyList_Check(pl->pmsg)) {
        PyErr_SetString(PyExc_TypeError, "advance: plan.c_messages and plan.p_messages must be lists");
        return 0;
    }
    return 1;
}

static int read_plan(plan_t *pl, PyObject *plan, Py_ssize_t k_stop) {
    struct { const char *name; int *out; } ints[] = {
        {"M", &pl->M}, {"jacobi", &pl->jacobi}, {"iw1", &pl->iw1}, {"iw2", &pl->iw2}};
    for (size_t i = 0; i < N_OF(ints); ++i)
        if (!get_int(plan, ints[i].name, ints[i].out)) return 0;
    unsigned long long cseen, pseen;
    if (!get_ull(plan, "c_seen", &cseen) || !get_ull(plan, "p_seen", &pseen)) return 0;
    pl->cseen = (Py_ssize_t)cseen, pl->pseen = (Py_ssize_t)pseen;
    PyObject *h = attr(plan, "h");
    if (h == NULL) return 0;
    pl->h = PyFloat_AsDouble(h);
    Py_DECREF(h);
    if (PyErr_Occurred() || !read_messages(pl, plan) || !read_calls(pl, plan) || !read_records(pl, plan, k_stop))
        return 0;
    if (pl->iw1 >= pl->npo || pl->iw2 >= pl->npo || pl->M < 1) {
        PyErr_SetString(PyExc_ValueError, "advance: iw1 / iw2 outside the plant outputs, or M < 1");
        return 0;
    }
    return 1;
}

/* the plant gets the controller's outputs; their sum over a sample's steps gives the torque record */
static int set_plant(const plan_t *pl) {
    int st = pl->P_set(pl->P, pl->Vpi, (size_t)pl->npi, pl->cbuf);
    if (st <= 1)
        for (int q = 0; q < pl->npi; ++q) pl->tsum[q] += pl->cbuf[q];
    return st;
}

/* fmi2DoStep, its wall time added to *acc when acc is not NULL */
static int timed_step(do_step_t step, void *comp, double t, double h, double *acc) {
    if (acc == NULL) return step(comp, t, h, 1);
    double t0 = now();
    int st = step(comp, t, h, 1);
    *acc += now() - t0;
    return st;
}

static void start_sample(const plan_t *pl, Py_ssize_t k) {
    for (int q = 0; q < pl->npo; ++q) pl->rec_p[k * pl->npo + q] = pl->pbuf[q];
    for (int q = 0; q < pl->npi; ++q) pl->tsum[q] = 0.0;
    if (pl->dext) pl->dsum[0] = pl->dsum[1] = 0.0;
}

/* the encoder read at t_k: quantized outputs, rates by backward difference of their quantized angle, into enc_hold
   (harness/encoder.py read_sample, element by element) */
static void read_encoder(const plan_t *pl, Py_ssize_t k) {
    double quant[64];
    int n = pl->npo < 64 ? pl->npo : 64;
    for (int q = 0; q < n; ++q) {
        double v = pl->pbuf[q], lsb = pl->enc_lsb[q], o = pl->enc_off[q];
        quant[q] = lsb > 0 ? lsb * nearbyint((v - o) / lsb) + o : v;
        pl->enc_hold[q] = quant[q];
    }
    for (int q = 0; q < n; ++q) {
        int s = (int)pl->enc_src[q];
        if (pl->enc_src[q] >= 0 && s < n) pl->enc_hold[q] = k == 0 ? 0.0 : (quant[s] - pl->enc_prev[s]) / pl->enc_ts;
    }
    for (int q = 0; q < n; ++q) pl->enc_prev[q] = quant[q];
}

/* the measurements, then the scenario's reference */
static int set_controller(const plan_t *pl, Py_ssize_t k, Py_ssize_t j) {
    int st;
    if (!pl->noise && !pl->enc_lsb) {
        st = pl->C_set(pl->C, pl->Vci, (size_t)pl->npo, pl->pbuf);
    } else {  /* the encoder's reading (held over the sample) or the outputs, plus the draw of sample k */
        if (pl->enc_lsb && j == 0) read_encoder(pl, k);
        const double *base = pl->enc_lsb ? pl->enc_hold : pl->pbuf;
        for (int q = 0; q < pl->npo; ++q) pl->mbuf[q] = pl->noise ? base[q] + pl->noise[k * pl->npo + q] : base[q];
        if (j == 0)
            for (int q = 0; q < pl->npo; ++q) pl->meas[k * pl->npo + q] = pl->mbuf[q];
        st = pl->C_set(pl->C, pl->Vci, (size_t)pl->npo, pl->mbuf);
    }
    if (st > 1 || !pl->rext) return st;
    pl->rbuf[0] = pl->rext[2 * (k * pl->M + j)];
    pl->rbuf[1] = pl->rext[2 * (k * pl->M + j) + 1];
    int sr = pl->C_set(pl->C, pl->Vr, 2, pl->rbuf);
    return sr > st ? sr : st;
}

static int record_controller(const plan_t *pl, Py_ssize_t k) {
    for (int q = 0; q < pl->nco; ++q) pl->rec_c[k * pl->nco + q] = pl->cbuf[q];
    if (!pl->nb) return 0;
    int st = pl->C_getb(pl->C, pl->Vb, (size_t)pl->nb, pl->bbuf);
    if (st > 1) return st;
    for (int q = 0; q < pl->nb; ++q) pl->rec_b[k * pl->nbw + q] = (double)pl->bbuf[q];
    return 0;
}

/* the external disturbance at t, held over [t, t + h) */
static int set_disturbance(const plan_t *pl, Py_ssize_t k, Py_ssize_t j) {
    const double *dv = &pl->dext[2 * (k * pl->M + j)];
    int st = pl->P_set(pl->P, pl->Vd, 2, dv);
    if (st > 1) return st;
    pl->dsum[0] += dv[0];
    pl->dsum[1] += dv[1];
    return 0;
}

static void end_sample(const plan_t *pl, Py_ssize_t k) {
    for (int q = 0; q < pl->npi; ++q) pl->rec_tau[k * pl->npi + q] = pl->tsum[q] / pl->M;
    if (pl->dext) {
        pl->drec[2 * k] = pl->dsum[0] / pl->M;
        pl->drec[2 * k + 1] = pl->dsum[1] / pl->M;
    }
    pl->wn[2 * k] = pl->pbuf[pl->iw1];
    pl->wn[2 * k + 1] = pl->pbuf[pl->iw2];
}

/* one phase of step (k, j); returns the call's status, or 0 for the phases without a call.
   shape: one case per phase of the enum (the loop's dispatch table), each a line. */
static int run_phase(const plan_t *pl, int phase, Py_ssize_t k, Py_ssize_t j, double t) {
    double *tm = pl->timing;
    switch (phase) {
    case PHASE_RECORD_PLANT: if (j == 0) start_sample(pl, k); return 0;
    case PHASE_C_SET: return set_controller(pl, k, j);
    case PHASE_P_SET_JACOBI: return pl->jacobi ? set_plant(pl) : 0;
    case PHASE_C_STEP: return timed_step(pl->C_step, pl->C, t, pl->h, tm ? &tm[0] : NULL);
    case PHASE_C_GET: return pl->C_get(pl->C, pl->Vco, (size_t)(j == 0 ? pl->nco : pl->npi), pl->cbuf);
    case PHASE_RECORD_C: return j == 0 ? record_controller(pl, k) : 0;
    case PHASE_P_SET_GS: {
        int st = pl->jacobi ? 0 : set_plant(pl);
        return st > 1 || !pl->dext ? st : set_disturbance(pl, k, j);
    }
    case PHASE_P_STEP: return timed_step(pl->P_step, pl->P, t, pl->h, tm ? &tm[1] : NULL);
    case PHASE_P_GET: return pl->P_get(pl->P, pl->Vpo, (size_t)pl->npo, pl->pbuf);
    default: return 0;
    }
}

/* an event: a set/get above fmi2Warning, or a doStep that did not return fmi2OK or logged a message */
static int is_event(const plan_t *pl, int phase, int st) {
    if (phase == PHASE_C_STEP) return st != 0 || grew(pl->cmsg, pl->cseen);
    if (phase == PHASE_P_STEP) return st != 0 || grew(pl->pmsg, pl->pseen);
    return st > 1;
}

static void clock_cost(double *timing) {
    volatile double sink = 0.0;
    double a = now();
    for (int i = 0; i < 1000; ++i) sink += now() - now();
    timing[2] = (now() - a) / 1000.0; /* one clock pair, as around each doStep */
}

static PyObject *advance(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *plan_obj;
    Py_ssize_t k_stop;
    if (!PyArg_ParseTuple(args, "On:advance", &plan_obj, &k_stop)) return NULL;
    plan_t pl;
    memset(&pl, 0, sizeof pl);
    PyObject *result = NULL;
    Py_ssize_t k, j, phase;
    unsigned long long uk, uj, uphase;
    if (!get_ull(plan_obj, "k", &uk) || !get_ull(plan_obj, "j", &uj) || !get_ull(plan_obj, "phase", &uphase) ||
        !read_plan(&pl, plan_obj, k_stop))
        goto done;
    k = (Py_ssize_t)uk, j = (Py_ssize_t)uj, phase = (Py_ssize_t)uphase;
    int st = 0;
    while (k < k_stop) {
        double t = (double)(k * pl.M + j) * pl.h;
        for (; phase < PHASE_END; ++phase) {
            st = run_phase(&pl, (int)phase, k, j, t);
            if (is_event(&pl, (int)phase, st)) {
                result = Py_BuildValue("(nnni)", k, j, phase, st);
                goto done;
            }
        }
        phase = PHASE_RECORD_PLANT;
        if (++j == pl.M) {
            end_sample(&pl, k);
            j = 0;
            ++k;
        }
        if (PyErr_Occurred()) goto done; /* an exception left behind by a callback */
    }
    result = Py_BuildValue("(nnni)", k, j, (Py_ssize_t)0, -1);
done: /* release the buffers, return the result (NULL on an error) */
    if (pl.timing) clock_cost(pl.timing);
    release(&pl);
    Py_XDECREF(pl.cmsg);
    Py_XDECREF(pl.pmsg);
    return result;
}

static PyMethodDef methods[] = {
    {"advance", advance, METH_VARARGS,
     "advance(plan, k_stop) -> (k, j, phase, status): run the master's calls up to sample k_stop or the next event"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef cosim_module = {
    PyModuleDef_HEAD_INIT, "_cosim", "the co-simulation master's inner loop (see harness.engine.master)", -1, methods,
    NULL, NULL, NULL, NULL,
};

/* PHASES[phase] = (component, fmi2 call, 1 if the call is at t + h) or None for a phase without a call */
static PyObject *phase_table(void) {
    struct { const char *comp, *call; int after; } rows[PHASE_END] = {
        {NULL, NULL, 0},                        {"controller", "fmi2SetReal", 0}, {"plant", "fmi2SetReal", 0},
        {"controller", "fmi2DoStep", 0},        {"controller", "fmi2GetReal", 1}, {"controller", "fmi2GetBoolean", 1},
        {"plant", "fmi2SetReal", 0},            {"plant", "fmi2DoStep", 0},       {"plant", "fmi2GetReal", 1},
    };
    PyObject *t = PyTuple_New(PHASE_END);
    if (t == NULL) return NULL;
    for (int i = 0; i < PHASE_END; ++i) {
        PyObject *row = rows[i].comp ? Py_BuildValue("(ssi)", rows[i].comp, rows[i].call, rows[i].after)
                                     : (Py_INCREF(Py_None), Py_None);
        if (row == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, row);
    }
    return t;
}

PyMODINIT_FUNC PyInit__cosim(void) {
    PyObject *m = PyModule_Create(&cosim_module);
    if (m == NULL) return NULL;
    struct { const char *name; int value; } names[] = {
        {"PHASE_RECORD_PLANT", PHASE_RECORD_PLANT}, {"PHASE_C_SET", PHASE_C_SET},
        {"PHASE_P_SET_JACOBI", PHASE_P_SET_JACOBI}, {"PHASE_C_STEP", PHASE_C_STEP},
        {"PHASE_C_GET", PHASE_C_GET},               {"PHASE_RECORD_C", PHASE_RECORD_C},
        {"PHASE_P_SET_GS", PHASE_P_SET_GS},         {"PHASE_P_STEP", PHASE_P_STEP},
        {"PHASE_P_GET", PHASE_P_GET},               {"PHASE_END", PHASE_END},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; ++i)
        if (PyModule_AddIntConstant(m, names[i].name, names[i].value) < 0) goto fail;
    PyObject *phases = phase_table();
    if (phases == NULL || PyModule_AddObject(m, "PHASES", phases) < 0) {
        Py_XDECREF(phases);
        goto fail;
    }
    return m;
fail:
    Py_DECREF(m);
    return NULL;
}
