/*
 * adob_kernel.h -- the controller's per-sample algorithm in plain C (no Python): DOB + predictor + PD of two axes.
 *
 * One source of the algorithm for both packagings: the CPython extension dobcore._ckernel (_ckernel.c, a thin
 * binding that includes adob_kernel.c) and the native FMU. The configuration (AdobConfig) and the exchange layout
 * (ADOB_N_IN inputs, ADOB_N_OUT outputs and their names) come from adob_config.h, which is generated from the Python
 * tables (dobcore/kernel/config.py, dobcore/fmu/exchange.py) by `attractor-dob build`; tests/kernel/test_config.py checks
 * that the committed header is the generated one. Units as in dobcore: s, rad, rad/s, kg m^2, N m.
 *
 * Use: adob_init(&K, &config, err, sizeof err) -> 0, or -1 with a message (bad configuration), or -2 (no memory);
 * adob_sample(&K, in, out) per sample; adob_reset; adob_state_size/adob_state_write/adob_state_read for the
 * running state as bytes (read checks every field of an untrusted image and commits only if all pass);
 * adob_free releases the storage (safe on a zeroed or half-initialised kernel).
 */
#ifndef ADOB_KERNEL_H
#define ADOB_KERNEL_H

#include <stddef.h>
#include <stdint.h>

#include "adob_config.h"

#define KMAX_Q 32
#define KMAX_W (KMAX_Q + 1)
#define KMAX_F (KMAX_W + 1) /* columns of a fit: delay vector, successor, two-step successor (output_delay = 1) */
#define N_IN ADOB_N_IN
#define N_OUT ADOB_N_OUT
/* "ADOBK2" + the image's format version in the low 16 bits: 4, version 3 with output_delay = auto (its detector's
 * block after the delay line); 3, a little-endian layout of 8-byte fields (int64 and float64), the same on every
 * platform and compiler; 2: native byte order and C struct layout (`long`: 8 bytes on linux64, 4 on win64); 1:
 * before the evidence blend. Older images are refused naming both versions. */
#define STATE_MAGIC 0x41444f424b320004ULL
#define STATE_VERSION 4

/* predictor kinds (AdobConfig.kind): the codes dobcore.kernel.config.KIND_CODES gives */
enum { K_NONE = ADOB_KIND_NONE, K_ESTIMATE = ADOB_KIND_ESTIMATE, K_LINEAR = ADOB_KIND_LINEAR,
       K_ATTRACTOR = ADOB_KIND_ATTRACTOR };

/* the evidence blend of an attractor axis (dobcore.predictors.EvidenceBlend): the averages C, V and the weight w,
 * the last estimate d_prev, applied increment s_prev and raw increments r_prev, r2_prev (one and two steps) */
typedef struct {
    double C, V, w, d_prev, s_prev, r_prev, r2_prev;
    int64_t started;
} BlendRun;

/* everything that changes while running and has no pointer. Every integer of the running state (PredRun, Obs,
 * CtrlRun) is an int64_t, so that the state image (adob_kernel.c: PRED_FIELDS, CTRL_FIELDS) holds each field at
 * its full width on every platform (C long is 4 bytes on win64) */
typedef struct {
    double last;
    int64_t has_last;
    int64_t count, start, end; /* library: rows ever appended, first valid position, one past the last */
    int64_t i, seen;           /* history ring: newest at hist[i]; samples seen since reset */
    int64_t has_tracked;
    int64_t countdown;
    double radius2, mean, m2;
    int64_t ready, gated;
    BlendRun blend; /* all 0 without a blend (blend_alpha = 0) */
} PredRun;

typedef struct {
    int kind;
    /* attractor configuration */
    int q, N, lag, theiler, H, W;
    long cap, reseed_every, min_library;
    double prior, ridge, gate2;
    double blend_alpha; /* 0: the prediction is fed back as it is */
    int nearest, exact, lstsq;
    int two; /* output_delay = 1: also fit the two-step successors d(j+2) (an extra column of D and of the fit) */
    /* storage */
    double *rows; /* 2 cap x W */
    double *sq;   /* 2 cap: squared norm of the first q columns of each row */
    double *hist; /* 2 H, mirrored */
    long *tracked; /* N positions in rows */
    long *tracked_undo; /* N: tracked before the current sample (kernel_sample undoes a failed sample) */
    double *D;     /* N x (W + two) scratch */
    long *heap;    /* N scratch (exact selection) */
    double *heapd; /* N scratch */
    double *Aw;    /* (N + q) x q scratch (least squares) */
    double *yw;    /* N + q scratch */
    PredRun s;
} Pred;

typedef struct {
    double d_hat, omega_prev, u_prev, Jn_prev;
    int64_t started;
} Obs;

typedef struct {
    int64_t k;
    Obs obs[2];
    double ref_prev[2];
    int64_t ref_prev_set[2];
} CtrlRun;

/* output_delay = 1 (Controller._pending): the torque in flight, u(k-1), output at the previous sample and acting
 * over [t_k, t_k+1), and the nominal inertia Jn(k-1) it was computed with, per axis. Kept apart from CtrlRun so
 * that the state image of output_delay = 0 is the one it always was. */
typedef struct {
    double u_pend[2], Jn_pend[2];
} DelayRun;

/* rate_source = angle (dobcore.observer.AngleObserver), per axis: the last angle theta(k-1), the last mean rate
 * w(k-1) = (theta(k-1) - theta(k-2)) / Ts, the torque u(k-2) and inertia Jn(k-2) of the interval before the last,
 * the last unshifted estimate e(k-1) and the samples seen (0, 1, 2, then 3). Kept apart from CtrlRun so that the state image of rate_source = input is
 * the one it always was. */
typedef struct {
    double theta_prev[2], w_prev[2], u_prev2[2], Jn_prev2[2], e_prev[2];
    int64_t n[2];
} AngleRun;

/* output_delay = auto (dobcore.delay_detector.AxisEvidence): the regression sums of one actuated axis: omega(k-1),
 * omega(k-2), u(k-1..k-3), the forgetting sums of the two hypotheses' fits, rates seen and samples of evidence */
typedef struct {
    double w1, w2, u1, u2, u3, sxx0, sxx1, sx0y, sx1y, syy;
    int64_t seen, n;
} Evidence;

/* output_delay = auto (DelayDetector and Controller.late_observers): the observers of hypothesis 1 (fed u(k-1)
 * through the delay line; CtrlRun.obs are hypothesis 0's), the evidence per axis, the decision in use, whether the
 * last sample moved it, from which sample, on what residual ratio and why, and the torque's recent saturation */
typedef struct {
    Obs late[2];
    Evidence ev[2];
    int64_t delay, switched, switch_k;
    double switch_ratio;
    int64_t switch_saturated; /* the last switch was the fall-back to 0 of a torque at its limit */
    double saturation;        /* share of recent samples with a torque at its limit */
} AutoRun;

/* a kernel: the configuration it runs with (copied from AdobConfig by adob_init), its predictors and its running
 * state. Plain data: it may live anywhere (inside a Python object, an FMU instance); zero it before adob_init. */
typedef struct {
    double Ts, pole, gain;
    double Jn_a[2], Jn_b[2], kp[2], kd[2], tmax[2];
    int actuated[2];
    int ref_internal;
    double ref_amp[2], ref_freq[2], ref_ramp;
    int delay; /* output_delay: -1 (auto), 0 or 1 */
    int rate_angle; /* 0: rate_source = input; 1 angle, 2 angle_lead: the rate formed from the angle (AngleRun) */
    Pred pred[2];
    CtrlRun s;
    DelayRun dl; /* output_delay = 1 and auto */
    AngleRun ang;
    AutoRun au;  /* output_delay = auto */
} AdobKernel;

int adob_init(AdobKernel *K, const AdobConfig *c, char *err, size_t err_size);
void adob_free(AdobKernel *K);
void adob_reset(AdobKernel *K);
int adob_sample(AdobKernel *K, const double *in, double *out);
void adob_sample_message(const AdobKernel *K, int rc, char *msg, size_t msg_size);
int adob_ready(const AdobKernel *K);
int adob_delay_in_use(const AdobKernel *K);
long long adob_delay_message(const AdobKernel *K, char *msg, size_t msg_size);
void adob_library_count(const AdobKernel *K, int ax, long *count, long *kept);
size_t adob_state_size(const AdobKernel *K);
void adob_state_write(const AdobKernel *K, char *buf);
int adob_predict_series(const AdobConfig *c, const double *series, size_t n, double *out, char *err,
                        size_t err_size);
int adob_state_read(AdobKernel *K, const char *buf, size_t len, char *err, size_t err_size);

extern const char *const ADOB_OUTPUT_NAMES[ADOB_N_OUT];
extern const char *const ADOB_CONFIG_NAMES[];

#endif
