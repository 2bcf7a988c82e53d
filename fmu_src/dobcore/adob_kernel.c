/*
 * adob_kernel.c -- the controller's per-sample path: DOB + predictor + PD of two axes, in plain C (see adob_kernel.h).
 *
 * It is the same algorithm as the pure-Python dobcore.controller.Controller (observer.py, predictors.py,
 * embedding.py, control_law.py), written so that the scalar arithmetic happens in the same order (compile with
 * -ffp-contract=off: no fused multiply-add), and checked against it by tests/kernel/test_compiled_kernel.py. What cannot be
 * replicated bit for bit is numpy's order of summation in matrix products and its order of the selected
 * neighbours; those differ at rounding level. The output_delay option (0 or 1) selects the compensation of a
 * one-sample output delay (kernel_step, delayed_torque; dobcore.controller's docstring): the observer's delayed
 * pairing, the one-step state prediction and the two-step disturbance prediction (the attractor's two-step fit,
 * Pred.two).
 *
 * adob_sample returns 0, or a negative code for the sample that failed, undone either way:
 *   -(i + 1)           input i (0..N_IN-1) is not finite;
 *   -(N_IN + j + 1)    output j (0..7: tau1 .. ref2, ADOB_OUTPUT_NAMES) came out non-finite from finite inputs
 *                      (an overflow in the arithmetic).
 */
#include "adob_kernel.h"

#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* the predictor of one axis: adob_predictor.c (a section of this file, kept apart for its size) */
#include "adob_predictor.c"

/* ---------------------------------------------------------------------------------------------------------- */
/* output_delay = auto: dobcore.delay_detector, the same arithmetic in the same order (bit for bit)              */
/* ---------------------------------------------------------------------------------------------------------- */

#define DETECT_FORGET 0.98 /* delay_detector.FORGET */
#define DETECT_RATIO 20.0  /* delay_detector.RATIO */
#define DETECT_WARMUP 5    /* delay_detector.WARMUP */
#define DETECT_SATURATED 0.5 /* delay_detector.SATURATED */

/* AxisEvidence.observe: omega(k) in, before u(k) is known */
static void evidence_observe(Evidence *e, double omega) {
    if (e->seen >= 2) {
        double y = (omega - e->w1) - (e->w1 - e->w2);
        double x0 = e->u1 - e->u2;
        double x1 = e->u2 - e->u3;
        const double f = DETECT_FORGET;
        e->sxx0 = f * e->sxx0 + x0 * x0;
        e->sxx1 = f * e->sxx1 + x1 * x1;
        e->sx0y = f * e->sx0y + x0 * y;
        e->sx1y = f * e->sx1y + x1 * y;
        e->syy = f * e->syy + y * y;
        e->n += 1;
    }
    e->seen += 1;
    e->w2 = e->w1;
    e->w1 = omega;
}

/* AxisEvidence.residuals */
static void evidence_residuals(const Evidence *e, double *r0, double *r1) {
    *r0 = e->sxx0 > 0.0 ? e->syy - e->sx0y * e->sx0y / e->sxx0 : e->syy;
    *r1 = e->sxx1 > 0.0 ? e->syy - e->sx1y * e->sx1y / e->sxx1 : e->syy;
}

static void detect_switch(AutoRun *a, long long k, int delay, double ratio, int saturated) {
    a->delay = delay;
    a->switched = 1;
    a->switch_k = k;
    a->switch_ratio = ratio;
    a->switch_saturated = saturated;
    if (saturated) a->saturation = 0.0;
}

/* the decision on the summed residual energies r0, r1 at sample k (DelayDetector.observe's tail) */
static void detect_decide(AutoRun *a, long long k, double r0, double r1) {
    if (a->delay == 0 && r0 > DETECT_RATIO * r1)
        detect_switch(a, k, 1, r1 > 0.0 ? r0 / r1 : INFINITY, 0);
    else if (a->delay == 1 && r1 > DETECT_RATIO * r0)
        detect_switch(a, k, 0, r0 > 0.0 ? r1 / r0 : INFINITY, 0);
    else if (a->delay == 1 && a->saturation > DETECT_SATURATED && !(r0 > DETECT_RATIO * r1))
        detect_switch(a, k, 0, r0 > 0.0 ? r1 / r0 : INFINITY, 1);
}

/* DelayDetector.observe: the rates omega(k) of both axes; returns the delay to compensate in this sample */
static int detect_observe(AdobKernel *K, const double *omega) {
    AutoRun *a = &K->au;
    double r0 = 0.0, r1 = 0.0;
    int first = -1;
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        if (first < 0) first = ax;
        double a0, a1;
        evidence_observe(&a->ev[ax], omega[ax]);
        evidence_residuals(&a->ev[ax], &a0, &a1);
        r0 += a0;
        r1 += a1;
    }
    a->switched = 0;
    if (first >= 0 && a->ev[first].n >= DETECT_WARMUP) detect_decide(a, K->s.k, r0, r1);
    return (int)a->delay;
}

/* DelayDetector.output: the torques u(k), and whether one is at its limit */
static void detect_output(AdobKernel *K, const double *u) {
    int saturated = 0;
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        Evidence *e = &K->au.ev[ax];
        e->u3 = e->u2;
        e->u2 = e->u1;
        e->u1 = u[ax];
        if (fabs(u[ax]) >= K->tmax[ax]) saturated = 1;
    }
    K->au.saturation = DETECT_FORGET * K->au.saturation + (1.0 - DETECT_FORGET) * (saturated ? 1.0 : 0.0);
}

/* ---------------------------------------------------------------------------------------------------------- */

/* DisturbanceObserver.update; its raw estimate in *raw (0 at the first update) */
static double obs_update(const AdobKernel *K, Obs *o, double omega, double *raw) {
    *raw = 0.0;
    if (o->started) {
        *raw = o->u_prev - o->Jn_prev * (omega - o->omega_prev) / K->Ts;
        o->d_hat = K->pole * o->d_hat + K->gain * *raw;
    }
    o->started = 1;
    o->omega_prev = omega;
    return o->d_hat;
}

/* AngleObserver.update_angle (rate_source = angle): d_hat(k) from the second difference of the angle, paired with
 * the torques of the last two intervals (rate_angle = 2, angle_lead: moved forward by half a sample); the rate at
 * t_k for the PD law in *omega_hat */
static double obs_angle_update(AdobKernel *K, int ax, Obs *o, double theta, double *omega_hat) {
    AngleRun *a = &K->ang;
    const double Ts = K->Ts;
    const int64_t n = a->n[ax];
    double w = n >= 1 ? (theta - a->theta_prev[ax]) / Ts : 0.0;
    if (n >= 2) {
        double i1 = 1.0 / o->Jn_prev, i2 = 1.0 / a->Jn_prev2[ax];
        double e = (o->u_prev * i1 + a->u_prev2[ax] * i2 - 2.0 * (w - a->w_prev[ax]) / Ts) / (i1 + i2);
        double raw = K->rate_angle == 2 && n >= 3 ? 1.5 * e - 0.5 * a->e_prev[ax] : e; /* angle_lead: forward */
        o->d_hat = K->pole * o->d_hat + K->gain * raw;
        a->e_prev[ax] = e;
    }
    *omega_hat = n >= 1 ? w + 0.5 * Ts * (o->u_prev - o->d_hat) / o->Jn_prev : 0.0;
    a->theta_prev[ax] = theta;
    a->w_prev[ax] = w;
    a->n[ax] = n < 3 ? n + 1 : 3;
    o->started = 1;
    return o->d_hat;
}

/* DisturbanceObserver.applied / AngleObserver.applied: the torque over the coming interval and its inertia */
static void obs_applied(AdobKernel *K, int ax, Obs *o, double u, double Jn) {
    if (K->rate_angle) {
        K->ang.u_prev2[ax] = o->u_prev;
        K->ang.Jn_prev2[ax] = o->Jn_prev;
    }
    o->u_prev = u;
    o->Jn_prev = Jn;
}

/* Controller._estimate: d_hat(k) of the delay in use (with auto both hypotheses' observers run), its raw estimate
 * in *raw */
static double kernel_estimate(AdobKernel *K, int ax, const double *in, int delayed, double *raw, double *omega) {
    *omega = in[2 + ax];
    *raw = 0.0;
    double d_hat = K->rate_angle ? obs_angle_update(K, ax, &K->s.obs[ax], in[ax], omega)
                                 : obs_update(K, &K->s.obs[ax], *omega, raw);
    if (K->delay < 0) { /* auto reads the measured rate (rate_angle = 0: check_config) */
        double late_raw;
        double late = obs_update(K, &K->au.late[ax], *omega, &late_raw);
        if (delayed) {
            *raw = late_raw;
            return late;
        }
    }
    return d_hat;
}

/* Controller._applied: the torque over [t_k, t_k+1) to each observer: u(k) with 0, u(k-1) through the delay line
 * with 1, each hypothesis's own with auto */
static void kernel_applied(AdobKernel *K, int ax, double u, double Jn) {
    Obs *o = &K->s.obs[ax];
    if (K->delay == 0) {
        obs_applied(K, ax, o, u, Jn);
        return;
    }
    if (K->delay < 0) {
        obs_applied(K, ax, o, u, Jn);
        o = &K->au.late[ax];
        o->u_prev = K->dl.u_pend[ax];
        o->Jn_prev = K->dl.Jn_pend[ax];
    } else {
        obs_applied(K, ax, o, K->dl.u_pend[ax], K->dl.Jn_pend[ax]);
    }
    K->dl.u_pend[ax] = u;
    K->dl.Jn_pend[ax] = Jn;
}

/* Controller._reference: the internal sine at t, or the input reference rin with its rate */
static void kernel_reference(AdobKernel *K, int ax, double t, double rin, double ref[3]) {
    if (K->ref_internal) {
        sine_at(K->ref_amp[ax], K->ref_freq[ax], K->ref_ramp, t, ref);
        return;
    }
    ref[0] = rin;
    ref[1] = K->s.ref_prev_set[ax] ? (rin - K->s.ref_prev[ax]) / K->Ts : 0.0;
    ref[2] = 0.0;
    K->s.ref_prev[ax] = rin;
    K->s.ref_prev_set[ax] = 1;
}

/* Controller.sample on finite inputs: in = theta1, theta2, omega1, omega2, ref1_in, ref2_in; out = tau1, tau2,
 * d_est1, d_est2, d_fb1, d_fb2, ref1, ref2, predictor_ready. */
static void kernel_step(AdobKernel *K, const double *in, double *out) {
    double t = (double)K->s.k * K->Ts;
    double c2 = cos(in[1]);
    const int autod = K->delay < 0;
    const int delayed = (autod ? detect_observe(K, in + 2) : K->delay) == 1;
    const int line = autod || delayed; /* the one-sample line (u(k-1), Jn(k-1)) is kept */
    for (int ax = 0; ax < 2; ++ax) {
        double raw, omega;
        double d_hat = kernel_estimate(K, ax, in, delayed, &raw, &omega);
        double ref[3];
        kernel_reference(K, ax, t, in[4 + ax], ref);
        double Jn = K->Jn_a[ax] + K->Jn_b[ax] * c2;
        double u = 0.0, d_fb = 0.0;
        if (line && K->s.k == 0) { /* over [t_0, t_1) the plant holds the initial output 0 */
            K->dl.u_pend[ax] = 0.0;
            K->dl.Jn_pend[ax] = Jn;
        }
        if (K->actuated[ax]) {
            if (delayed) {
                u = delayed_torque(K, ax, d_hat, raw, ref, Jn, in[ax], omega, &d_fb);
            } else {
                d_fb = pred_feedback(&K->pred[ax], d_hat, NULL);
                u = pd_torque(Jn, ref, in[ax], omega, K->kp[ax], K->kd[ax], d_fb, K->tmax[ax]);
            }
        }
        kernel_applied(K, ax, u, Jn);
        out[ax] = u;
        out[2 + ax] = d_hat;
        out[4 + ax] = d_fb;
        out[6 + ax] = ref[0];
    }
    if (autod) detect_output(K, out);
    K->s.k += 1;
    int ready = 1;
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax] && K->pred[ax].kind == K_ATTRACTOR && !K->pred[ax].s.ready) ready = 0;
    out[8] = ready ? 1.0 : 0.0;
}

/* Everything one sample changes in a predictor, saved before it so that a sample whose output is not finite can
 * be undone: the running numbers, the history slot it writes (and its mirror), the library position it writes
 * (the one after the end, or position cap when the append compacts) and the tracked neighbours (kept in
 * P->tracked_undo). A compaction is undone by the running numbers alone (start and end move back up by cap):
 * it moved the upper half of the storage down without changing the upper half, apart from the position the
 * new row went to, which is restored. Only the lower half, below start and never read, keeps the moved copy. */
typedef struct {
    PredRun s;
    long hist_slot, row_pos;
    double hist_old[2], row_old[KMAX_W], sq_old;
} PredUndo;

typedef struct {
    CtrlRun s;
    DelayRun dl;
    AutoRun au;
    AngleRun ang;
    PredUndo pred[2];
} KernelUndo;

static void pred_save(Pred *P, PredUndo *u) {
    memcpy(&u->s, &P->s, sizeof u->s);
    if (P->kind != K_ATTRACTOR) return;
    const long H = P->H, W = P->W;
    u->hist_slot = P->s.i > 0 ? P->s.i - 1 : H - 1; /* where pred_update writes d(k) */
    u->hist_old[0] = P->hist[u->hist_slot];
    u->hist_old[1] = P->hist[u->hist_slot + H];
    u->row_pos = P->s.end == 2 * P->cap ? P->cap : P->s.end; /* where lib_append writes the row */
    memcpy(u->row_old, P->rows + u->row_pos * W, sizeof(double) * (size_t)W);
    u->sq_old = P->sq[u->row_pos];
    memcpy(P->tracked_undo, P->tracked, sizeof(long) * (size_t)P->N);
}

static void pred_undo(Pred *P, const PredUndo *u) {
    memcpy(&P->s, &u->s, sizeof P->s);
    if (P->kind != K_ATTRACTOR) return;
    P->hist[u->hist_slot] = u->hist_old[0];
    P->hist[u->hist_slot + P->H] = u->hist_old[1];
    memcpy(P->rows + u->row_pos * P->W, u->row_old, sizeof(double) * (size_t)P->W);
    P->sq[u->row_pos] = u->sq_old;
    memcpy(P->tracked, P->tracked_undo, sizeof(long) * (size_t)P->N);
}

static void kernel_save(AdobKernel *K, KernelUndo *u) {
    memcpy(&u->s, &K->s, sizeof u->s);
    memcpy(&u->dl, &K->dl, sizeof u->dl);
    memcpy(&u->au, &K->au, sizeof u->au);
    memcpy(&u->ang, &K->ang, sizeof u->ang);
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) pred_save(&K->pred[ax], &u->pred[ax]);
}

static void kernel_undo(AdobKernel *K, const KernelUndo *u) {
    memcpy(&K->s, &u->s, sizeof K->s);
    memcpy(&K->dl, &u->dl, sizeof K->dl);
    memcpy(&K->au, &u->au, sizeof K->au);
    memcpy(&K->ang, &u->ang, sizeof K->ang);
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) pred_undo(&K->pred[ax], &u->pred[ax]);
}

/* One sample: 0 with the 9 outputs in out; or -(i + 1) for a non-finite input i (nothing changed), or
 * -(N_IN + j + 1) when output j (0..7) came out non-finite (the sample undone, out not written). Every value
 * the observer, the references and the predictors' history and library keep is an input or an output of a
 * successful sample (Jn_prev: finite by the check in adob_init), so they only ever hold finite values (what
 * adob_state_read insists on). */
int adob_sample(AdobKernel *K, const double *in, double *out) {
    for (int i = 0; i < N_IN; ++i)
        if (!isfinite(in[i])) return -(i + 1);
    KernelUndo undo;
    double res[N_OUT];
    kernel_save(K, &undo);
    kernel_step(K, in, res);
    for (int j = 0; j < N_OUT - 1; ++j) { /* predictor_ready is 0 or 1 */
        if (!isfinite(res[j])) {
            kernel_undo(K, &undo);
            return -(N_IN + j + 1);
        }
    }
    memcpy(out, res, sizeof res);
    return 0;
}

/* the state image, written and read: adob_image.c (a section of this file, kept apart for its size) */
#include "adob_image.c"

/* ---------------------------------------------------------------------------------------------------------- */
/* the kernel's interface (adob_kernel.h)                                                                      */
/* ---------------------------------------------------------------------------------------------------------- */

/* names of the outputs in exchange order (dobcore.signals.EXCHANGE_OUTPUTS, through adob_config.h) */
const char *const ADOB_OUTPUT_NAMES[ADOB_N_OUT] = ADOB_OUTPUT_NAME_LIST;
const char *const ADOB_CONFIG_NAMES[] = {
#define ADOB_NAME(type, name) #name,
    ADOB_CONFIG_FIELDS(ADOB_NAME)
#undef ADOB_NAME
    NULL};

/* the image of the running state, adob_state_size(K) bytes, into buf (the layout above) */
void adob_state_write(const AdobKernel *K, char *buf) {
    unsigned char *p = (unsigned char *)buf;
    const StateHeader h = state_header(K);
    write_header(&p, &h);
    write_ctrl(&p, &K->s);
    if (K->delay) write_delay(&p, &K->dl);
    if (K->delay < 0) write_auto(&p, &K->au);
    if (K->rate_angle) write_angle(&p, &K->ang);
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        const Pred *P = &K->pred[ax];
        write_pred(&p, &P->s);
        if (P->kind != K_ATTRACTOR) continue;
        write_f64s(&p, P->rows, 2 * P->cap * P->W);
        write_f64s(&p, P->sq, 2 * P->cap);
        write_f64s(&p, P->hist, 2 * P->H);
        for (int j = 0; j < P->N; ++j) img_put_i64(&p, P->tracked[j]);
    }
}

/* restore an image of adob_state_write: parse, check every field, then commit. 0; or -1 with the reason in err and
 * nothing changed */
int adob_state_read(AdobKernel *K, const char *buf, size_t len, char *err, size_t err_size) {
    Image im;
    if (image_parse(K, (const unsigned char *)buf, len, &im) != 0 || image_check(K, &im) != 0) {
        if (err != NULL && err_size > 0) snprintf(err, err_size, "%s", refuse_msg);
        return -1;
    }
    image_commit(K, &im);
    return 0;
}

/* the message for a negative code of adob_sample */
void adob_sample_message(const AdobKernel *K, int rc, char *msg, size_t msg_size) {
    int i = -rc - 1;
    if (i >= 0 && i < N_IN)
        snprintf(msg, msg_size, "input %d is not finite", i);
    else if (i >= N_IN && i < N_IN + N_OUT - 1)
        snprintf(msg, msg_size, "output %s came out non-finite at sample %lld (the sample was undone)",
                 ADOB_OUTPUT_NAMES[i - N_IN], (long long)K->s.k);
    else
        snprintf(msg, msg_size, "sample code %d is not one adob_sample returns", rc);
}

/* the output delay compensated in the last sample: the detector's decision with auto, else the setting */
int adob_delay_in_use(const AdobKernel *K) { return K->delay < 0 ? (int)K->au.delay : K->delay; }

/* the sample of the last switch of output_delay = auto's decision (-1: none yet, or not auto), with its logEvents
 * message in msg (delay_detector.switch_message's words); the FMUs log it once, when the sample changes */
long long adob_delay_message(const AdobKernel *K, char *msg, size_t msg_size) {
    const AutoRun *a = &K->au;
    if (K->delay >= 0 || a->switch_k < 0) return -1;
    const char *found = a->delay == 1 ? "the torque reaches the plant one sample after it is output (a Jacobi master at h = Ts)"
                        : a->switch_saturated ? "the torque stayed at its limit without decisive evidence of a late output"
                                              : "the torque reaches the plant in the sample it is output";
    const char *action = a->delay == 1 ? "compensating a one-sample output delay" : "no output delay compensation";
    snprintf(msg, msg_size, "output_delay = auto: %s; %s from sample %lld (t = %.6g s); evidence: residual ratio "
             "%.3g of the other hypothesis over the last ~50 samples", found, action, (long long)a->switch_k,
             (double)a->switch_k * K->Ts, a->switch_ratio);
    return (long long)a->switch_k;
}

/* every actuated attractor predictor is on */
int adob_ready(const AdobKernel *K) {
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax] && K->pred[ax].kind == K_ATTRACTOR && !K->pred[ax].s.ready) return 0;
    return 1;
}

/* (rows ever appended, rows kept) of the library of axis ax (0 or 1) */
void adob_library_count(const AdobKernel *K, int ax, long *count, long *kept) {
    const Pred *P = &K->pred[ax];
    *count = P->s.count;
    *kept = P->s.end - P->s.start;
}

void adob_free(AdobKernel *K) {
    pred_free(&K->pred[0]);
    pred_free(&K->pred[1]);
}

#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static int config_error(char *err, size_t err_size, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    if (err != NULL && err_size > 0) vsnprintf(err, err_size, fmt, ap);
    va_end(ap);
    return -1;
}

/* the checks the kernel itself needs (the Python side, dobcore.params, validates every value for the user) */
/* shape: a flat table of configuration checks, one condition per field and message */
static int check_config(const AdobConfig *c, char *err, size_t n) {
    if (c->output_delay < -1 || c->output_delay > 1)
        return config_error(err, n, "output_delay = %d is not allowed: -1 (auto), 0 or 1", c->output_delay);
    if (c->rate_angle < 0 || c->rate_angle > 2)
        return config_error(err, n, "rate_angle = %d is not allowed: 0, 1 or 2", c->rate_angle);
    if (c->output_delay < 0 && c->rate_angle)
        return config_error(err, n, "output_delay = -1 (auto) needs the measured rate: 0 or 1 with rate_angle = %d",
                            c->rate_angle);
    if (c->kind < K_NONE || c->kind > K_ATTRACTOR)
        return config_error(err, n, "predictor kind code %d is not allowed: %d..%d", c->kind, K_NONE, K_ATTRACTOR);
    if (c->kind == K_ATTRACTOR) {
        if (c->output_delay != 0 && c->theiler < 1)
            return config_error(err, n, "theiler >= 1 sample is needed with output_delay = %d (two-step fit)",
                                c->output_delay);
        if (c->q < 1 || c->q > KMAX_Q)
            return config_error(err, n, "q = %d is not allowed by the compiled kernel: 1..%d", c->q, KMAX_Q);
        if (c->N < c->q + 1 || c->lag < 1 || c->theiler < 0 || c->cap < c->N + c->theiler + 1 ||
            c->min_library < c->N || c->reseed_every < 0 || !(c->blend_alpha >= 0.0 && c->blend_alpha <= 1.0))
            return config_error(err, n, "attractor parameters not validated (N, lag, theiler, cap, min_library, "
                                "reseed_every, blend_alpha)");
    }
    /* Jn = Jn_a + Jn_b cos(theta2) is carried to the next sample (Jn_prev) without being an output: it must not
     * overflow, so that every value the kernel carries stays finite */
    if (!isfinite(c->Jn1 + fabs(c->Jn1_cos)))
        return config_error(err, n, "the nominal inertia of axis 1, Jn1 + |Jn1_cos|, is not finite");
    if (!isfinite(c->Jn2 + fabs(c->Jn2_cos)))
        return config_error(err, n, "the nominal inertia of axis 2, Jn2 + |Jn2_cos|, is not finite");
    return 0;
}

static int init_pred(Pred *P, const AdobConfig *c) {
    P->kind = c->kind;
    if (c->kind != K_ATTRACTOR) return 0;
    P->q = c->q; P->N = c->N; P->lag = c->lag; P->theiler = c->theiler;
    P->H = (c->q - 1) * c->lag + c->theiler + 2;
    P->cap = c->cap; P->reseed_every = c->reseed_every; P->min_library = c->min_library;
    P->prior = c->prior; P->ridge = c->ridge; P->gate2 = c->gate2;
    P->blend_alpha = c->blend_alpha;
    P->nearest = c->nearest != 0; P->exact = c->exact != 0; P->lstsq = c->lstsq != 0;
    P->two = c->output_delay != 0; /* 1, or auto, which may switch to 1 */
    return pred_alloc(P);
}

/* configure K from c (K zeroed, or initialised before: its storage is released first). 0; -1 with a message in err
 * for a configuration the kernel cannot run; -2 when the storage cannot be allocated. */
int adob_init(AdobKernel *K, const AdobConfig *c, char *err, size_t err_size) {
    adob_free(K);
    if (check_config(c, err, err_size) != 0) return -1;
    K->Ts = c->Ts; K->pole = c->pole; K->gain = c->gain;
    K->Jn_a[0] = c->Jn1; K->Jn_b[0] = c->Jn1_cos; K->Jn_a[1] = c->Jn2; K->Jn_b[1] = c->Jn2_cos;
    K->kp[0] = c->kp1; K->kd[0] = c->kd1; K->tmax[0] = c->tau_max1;
    K->kp[1] = c->kp2; K->kd[1] = c->kd2; K->tmax[1] = c->tau_max2;
    K->actuated[0] = c->actuated1 != 0; K->actuated[1] = c->actuated2 != 0;
    K->ref_internal = c->ref_internal != 0;
    K->ref_amp[0] = c->ref_amp1; K->ref_freq[0] = c->ref_freq1;
    K->ref_amp[1] = c->ref_amp2; K->ref_freq[1] = c->ref_freq2; K->ref_ramp = c->ref_ramp;
    K->delay = c->output_delay;
    K->rate_angle = c->rate_angle;
    for (int ax = 0; ax < 2; ++ax) {
        memset(&K->pred[ax], 0, sizeof K->pred[ax]);
        if (K->actuated[ax] && init_pred(&K->pred[ax], c) != 0) {
            adob_free(K);
            snprintf(err, err_size, "out of memory for the predictors' storage");
            return -2;
        }
    }
    adob_reset(K);
    return 0;
}

/* One-step predictions of a recorded series through one predictor of configuration c (output_delay and the
 * evidence blend ignored: the predictor alone, as dobcore.predictors.predict_series runs it): out[k] predicts
 * series[k + 1] from series[0..k]. The offline embedding validation runs on this. 0; -1 with a message in err
 * (a configuration the kernel cannot run, a non-finite value); -2 when the storage cannot be allocated. */
int adob_predict_series(const AdobConfig *c, const double *series, size_t n, double *out, char *err, size_t err_size) {
    AdobConfig one = *c;
    one.output_delay = 0;
    if (check_config(&one, err, err_size) != 0) return -1;
    for (size_t k = 0; k < n; ++k)
        if (!isfinite(series[k])) return config_error(err, err_size, "series value %zu is not finite", k);
    Pred P;
    memset(&P, 0, sizeof P);
    if (init_pred(&P, &one) != 0) {
        pred_free(&P);
        snprintf(err, err_size, "out of memory for the predictor's storage");
        return -2;
    }
    pred_reset(&P);
    for (size_t k = 0; k < n; ++k) out[k] = pred_update(&P, series[k], NULL);
    pred_free(&P);
    return 0;
}
