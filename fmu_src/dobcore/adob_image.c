/*
 * adob_image.c -- the kernel's state image, written and read (the portable, checked byte format of
 * dobcore.fmu.state_format's kernel block): a section of adob_kernel.c, which #includes it where it stood; not a
 * translation unit of its own.
 */
/* ---------------------------------------------------------------------------------------------------------- */
/* the state image                                                                                              */
/* ---------------------------------------------------------------------------------------------------------- */

/* Layout (format version 4, STATE_MAGIC): a sequence of 8-byte little-endian fields, int64 (two's complement) or
 * IEEE-754 float64, the same on every platform and compiler; no struct is copied as it is, each field is written
 * and read on its own (img_put_i64 / img_put_f64, img_get_i64 / img_get_f64). In order:
 *   header      magic (u64), ctrl_size, pred_size, kind, q, N, cap (library_size), H (history length)   64 bytes
 *   controller  CTRL_FIELDS                                                                             120 bytes
 *   delay line  DELAY_FIELDS, with output_delay = 1 and auto                                             32 bytes
 *   detector    AUTO_FIELDS, with output_delay = auto only                                              320 bytes
 *   delay line  DELAY_FIELDS, with output_delay = 1 only                                                 32 bytes
 *   angle       ANGLE_FIELDS, with rate_source = angle only                                               96 bytes
 *   per actuated axis: PRED_FIELDS (176 bytes) and, for an attractor predictor, its arrays rows (2 cap x W
 *               float64) | sq (2 cap float64) | hist (2 H float64) | tracked (N int64)
 * The header's sizes and parameters identify the kind of kernel that wrote it: ctrl_size is the size of the
 * controller block, with the delay line and the detector after it included, so it also tells the output delay (an
 * image of output_delay = 0 has neither, one of 1 no detector). Flags are int64 0 or 1. */

/* the fields of the running state in image order: F a float64, I an int64 */
#define OBS_FIELDS(F, I, o) F(o.d_hat) F(o.omega_prev) F(o.u_prev) F(o.Jn_prev) I(o.started)
#define CTRL_FIELDS(F, I)                                                                                         \
    I(k) OBS_FIELDS(F, I, obs[0]) OBS_FIELDS(F, I, obs[1]) F(ref_prev[0]) F(ref_prev[1]) I(ref_prev_set[0])         \
    I(ref_prev_set[1])
#define DELAY_FIELDS(F, I) F(u_pend[0]) F(u_pend[1]) F(Jn_pend[0]) F(Jn_pend[1])
#define EVIDENCE_FIELDS(F, I, e)                                                                                  \
    F(e.w1) F(e.w2) F(e.u1) F(e.u2) F(e.u3) F(e.sxx0) F(e.sxx1) F(e.sx0y) F(e.sx1y) F(e.syy) I(e.seen) I(e.n)
#define AUTO_FIELDS(F, I)                                                                                         \
    OBS_FIELDS(F, I, late[0]) OBS_FIELDS(F, I, late[1]) EVIDENCE_FIELDS(F, I, ev[0]) EVIDENCE_FIELDS(F, I, ev[1])  \
    I(delay) I(switched) I(switch_k) F(switch_ratio) I(switch_saturated) F(saturation)
#define ANGLE_FIELDS(F, I)                                                                                        \
    F(theta_prev[0]) F(theta_prev[1]) F(w_prev[0]) F(w_prev[1]) F(u_prev2[0]) F(u_prev2[1]) F(Jn_prev2[0])          \
    F(Jn_prev2[1]) F(e_prev[0]) F(e_prev[1]) I(n[0]) I(n[1])
#define PRED_FIELDS(F, I)                                                                                         \
    F(last) I(has_last) I(count) I(start) I(end) I(i) I(seen) I(has_tracked) I(countdown) F(radius2) F(mean) F(m2)  \
    I(ready) I(gated) F(blend.C) F(blend.V) F(blend.w) F(blend.d_prev) F(blend.s_prev) F(blend.r_prev)           \
    F(blend.r2_prev) I(blend.started)
#define FIELD_SIZE(f) +8
enum {
    IMAGE_HEADER_SIZE = 64,
    CTRL_BLOCK = 0 CTRL_FIELDS(FIELD_SIZE, FIELD_SIZE),
    DELAY_BLOCK = 0 DELAY_FIELDS(FIELD_SIZE, FIELD_SIZE),
    AUTO_BLOCK = 0 AUTO_FIELDS(FIELD_SIZE, FIELD_SIZE),
    ANGLE_BLOCK = 0 ANGLE_FIELDS(FIELD_SIZE, FIELD_SIZE),
    PRED_BLOCK = 0 PRED_FIELDS(FIELD_SIZE, FIELD_SIZE)
};
#undef FIELD_SIZE

typedef struct {
    uint64_t magic;
    int64_t ctrl_size, pred_size;
    int64_t kind, q, N, cap, H;
} StateHeader;

/* 8-byte little-endian fields: on a little-endian machine (all that this project builds for: x86-64 linux64 and
 * win64) the bytes of the value as they are, elsewhere assembled byte by byte (-DADOB_LITTLE_ENDIAN=0 takes that
 * path anywhere: tests/kernel/test_kernel_sanitizers.py checks that it writes and reads the same bytes) */
#ifndef ADOB_LITTLE_ENDIAN
#if (defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__) || defined(_WIN32)
#define ADOB_LITTLE_ENDIAN 1
#else
#define ADOB_LITTLE_ENDIAN 0
#endif
#endif

static void img_put_u64(unsigned char **p, uint64_t u) {
    unsigned char *q = *p;
#if ADOB_LITTLE_ENDIAN
    memcpy(q, &u, 8);
#else
    for (int b = 0; b < 8; ++b) q[b] = (unsigned char)(u >> (8 * b));
#endif
    *p = q + 8;
}

static void img_put_i64(unsigned char **p, int64_t v) { img_put_u64(p, (uint64_t)v); }

static void img_put_f64(unsigned char **p, double x) {
    uint64_t u;
    memcpy(&u, &x, 8);
    img_put_u64(p, u);
}

static uint64_t img_get_u64(const unsigned char **p) {
    const unsigned char *q = *p;
    uint64_t u = 0;
#if ADOB_LITTLE_ENDIAN
    memcpy(&u, q, 8);
#else
    for (int b = 7; b >= 0; --b) u = (u << 8) | q[b];
#endif
    *p = q + 8;
    return u;
}

/* two's complement without implementation-defined conversions of values >= 2^63 */
static int64_t img_get_i64(const unsigned char **p) {
    const uint64_t u = img_get_u64(p);
    return u <= (uint64_t)INT64_MAX ? (int64_t)u : -(int64_t)(~u) - 1;
}

static double img_get_f64(const unsigned char **p) {
    const uint64_t u = img_get_u64(p);
    double x;
    memcpy(&x, &u, 8);
    return x;
}

static size_t pred_arrays_size(const Pred *P) {
    if (P->kind != K_ATTRACTOR) return 0;
    return 8 * (size_t)(2 * P->cap * P->W + 2 * P->cap + 2 * P->H + P->N);
}

/* the controller block, the delay line after it with output_delay = 1 and auto, the detector with auto */
static size_t ctrl_block_size(int delay) {
    return CTRL_BLOCK + (delay != 0 ? DELAY_BLOCK : 0) + (delay < 0 ? AUTO_BLOCK : 0);
}

/* the controller block as the header counts it: the delay line and, with rate_source = angle, the angle block */
static size_t ctrl_size_of(const AdobKernel *K) { return ctrl_block_size(K->delay) + (K->rate_angle ? ANGLE_BLOCK : 0); }

size_t adob_state_size(const AdobKernel *K) {
    size_t size = IMAGE_HEADER_SIZE + ctrl_size_of(K);
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax]) size += PRED_BLOCK + pred_arrays_size(&K->pred[ax]);
    return size;
}

static StateHeader state_header(const AdobKernel *K) {
    const Pred *P0 = K->actuated[0] ? &K->pred[0] : &K->pred[1];
    StateHeader h = {STATE_MAGIC, (int64_t)ctrl_size_of(K), PRED_BLOCK, P0->kind, P0->q, P0->N,
                     P0->cap, P0->H};
    return h;
}

/* ---------------------------------------------------------------------------------------------------------- */
/* reading a state image: an image is untrusted (it may come from disk), so adob_state_read parses it into an Image,  */
/* checks every field against what the kernel can have produced, and only then copies it into the kernel        */
/* ---------------------------------------------------------------------------------------------------------- */
/*
 * What is checked (ax: an actuated axis; k: the image's sample counter):
 *   header      magic (and image version), block sizes, predictor kind, q, N, library_size (cap), history length
 *               H: this kernel's
 *   k           0..2^53 (k * Ts stays a whole number of samples; k + 1 cannot overflow)
 *   observer    started = (k > 0); d_hat, omega_prev, u_prev, Jn_prev finite, all 0 before the first sample;
 *               |u_prev| <= tau_max (0 on an unactuated axis); Jn_prev within Jn - |Jn_cos| .. Jn + |Jn_cos|
 *   reference   ref_prev_set = (k > 0 and ref_source = input); ref_prev finite, 0 while not set
 *   delay line  (output_delay = 1, auto) u_pend, Jn_pend finite, 0 before the first sample, after it within the
 *               bounds of the observer's u_prev, Jn_prev
 *   detector    (auto) the observers of hypothesis 1 as the observer; per actuated axis the evidence finite, the
 *               energies >= 0, rates seen = k, samples of evidence = max(k - 2, 0), torques within the limit; an
 *               unactuated axis's all 0; decision 0 or 1, switched 0 or 1, switch sample -1..k-1 (-1 and ratio 0
 *               with decision 0 and no switch yet), ratio not NaN and >= 0, fall-back flag 0 or 1 (0 with
 *               decision 1), saturation share within 0..1
 *   predictor   the fields its kind never writes are 0; linear: has_last = (k > 0), last finite
 *   attractor   seen = k; the history head, rows appended, library start and end within their ranges
 *               (head < H, end <= 2 cap, start <= end, rows kept = end - start <= cap and <= rows appended) and
 *               equal to what seen samples imply (lib_layout); ready = tracked = (rows appended >=
 *               min_library); gated only when ready with a gate; re-seed countdown 0 before, within
 *               min(1, reseed_every)..reseed_every after; radius2 0 before; mean, m2 0 before the first sample;
 *               every stored library row (all 2 cap positions, also the stale ones) finite, with sq bit-equal
 *               to row_sq of its row; every history value finite and bit-equal to its mirror; each tracked
 *               neighbour within start..end-1 once tracked, 0 before.
 *   blend       (check_blend) all 0 without an evidence blend or before the first sample; with one started,
 *               weight within 0..1, last estimate and increments finite, two-step increment 0 unless output_delay = 1
 * Non-finite values that an image may legitimately hold: none in the filters, references, history or library
 * (adob_sample undoes any sample with a non-finite output, so only finite estimates are ever stored, and
 * adob_init refuses a nominal inertia that can overflow). Derived statistics of huge but finite estimates
 * (|d| above ~1e154) can overflow, exactly as in the Python predictor: sq (to +inf, checked by recomputation),
 * the running mean and m2 of d and the re-seed radius2 (to +-inf or NaN). mean, m2 and radius2 are accepted
 * whatever their value once the predictor is running: they only enter comparisons (the distance gate and the
 * re-seed test), never an index, and an output they spoil is caught by adob_sample.
 */

#define KMAX_K (1LL << 53)
#define FOREIGN "the state was saved by a kernel of other parameters or another build"

/* The message of the check that refused an image ("state image: [axis <ax + 1>] <message>"), per thread so that
 * kernels in different threads do not mix their messages; adob_state_read copies it out. */
#if defined(_MSC_VER)
#define ADOB_THREAD_LOCAL __declspec(thread)
#elif defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
#define ADOB_THREAD_LOCAL _Thread_local
#else
#define ADOB_THREAD_LOCAL __thread
#endif
static ADOB_THREAD_LOCAL char refuse_msg[480];

/* record why an image is refused; returns -1. ax < 0: not about one axis. */
#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
static int refuse(int ax, const char *fmt, ...) {
    char msg[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (ax < 0)
        snprintf(refuse_msg, sizeof refuse_msg, "state image: %s", msg);
    else
        snprintf(refuse_msg, sizeof refuse_msg, "state image: axis %d %s", ax + 1, msg);
    return -1;
}

static int check_range(int ax, const char *what, long long v, long long lo, long long hi) {
    if (v < lo || v > hi) return refuse(ax, "%s %lld is outside %lld..%lld", what, v, lo, hi);
    return 0;
}

static int check_equal(int ax, const char *what, long long v, long long want, const char *why) {
    if (v != want) return refuse(ax, "%s %lld is not %lld (%s)", what, v, want, why);
    return 0;
}

static int check_finite(int ax, const char *what, double v) {
    if (!isfinite(v)) return refuse(ax, "%s %g is not finite", what, v);
    return 0;
}

static int check_zero(int ax, const char *what, double v, const char *why) {
    if (v != 0.0) return refuse(ax, "%s %.17g is not 0 (%s)", what, v, why);
    return 0;
}

/* element idx of an array of 8-byte little-endian fields of the image starting at base */
static double image_f64(const unsigned char *base, long idx) {
    const unsigned char *p = base + 8 * (size_t)idx;
    return img_get_f64(&p);
}

static int64_t image_i64(const unsigned char *base, long idx) {
    const unsigned char *p = base + 8 * (size_t)idx;
    return img_get_i64(&p);
}

static int same_bits(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

#define BEFORE_FIRST "before the first sample"

/* a torque the kernel output on axis ax (|u| <= tau_max, 0 on an unactuated axis) and the nominal inertia of that
 * axis it went with (within Jn - |Jn_cos| .. Jn + |Jn_cos|); what: "observer" or "delay line" */
static int check_torque_inertia(const AdobKernel *K, int ax, const char *what, const char *u_name, double u,
                                const char *Jn_name, double Jn) {
    const double umax = K->actuated[ax] ? fabs(K->tmax[ax]) : 0.0;
    if (fabs(u) > umax)
        return refuse(ax, "%s %s %.17g is outside -%.17g..%.17g (the torque limit)", what, u_name, u, umax, umax);
    const double lo = K->Jn_a[ax] - fabs(K->Jn_b[ax]), hi = K->Jn_a[ax] + fabs(K->Jn_b[ax]);
    if (!(Jn >= lo && Jn <= hi))
        return refuse(ax, "%s %s %.17g is outside %.17g..%.17g (Jn - |Jn_cos| .. Jn + |Jn_cos|)", what, Jn_name, Jn,
                      lo, hi);
    return 0;
}

static int check_observer(const AdobKernel *K, const Obs *o, int ax, int begun) {
    if (check_equal(ax, "observer started", o->started, begun, "1 from the first sample on, k > 0") ||
        check_finite(ax, "observer d_hat", o->d_hat) || check_finite(ax, "observer omega_prev", o->omega_prev) ||
        check_finite(ax, "observer u_prev", o->u_prev) || check_finite(ax, "observer Jn_prev", o->Jn_prev))
        return -1;
    if (!begun)
        return check_zero(ax, "observer d_hat", o->d_hat, BEFORE_FIRST) ||
               check_zero(ax, "observer omega_prev", o->omega_prev, BEFORE_FIRST) ||
               check_zero(ax, "observer u_prev", o->u_prev, BEFORE_FIRST) ||
               check_zero(ax, "observer Jn_prev", o->Jn_prev, BEFORE_FIRST) ? -1 : 0;
    return check_torque_inertia(K, ax, "observer", "u_prev", o->u_prev, "Jn_prev", o->Jn_prev);
}

/* output_delay = 1: the torque in flight and its inertia, 0 before the first sample, an output and its Jn after */
static int check_delay_line(const AdobKernel *K, const DelayRun *d, int begun) {
    for (int ax = 0; ax < 2; ++ax) {
        if (check_finite(ax, "delay line u_pend", d->u_pend[ax]) ||
            check_finite(ax, "delay line Jn_pend", d->Jn_pend[ax]))
            return -1;
        if (!begun) {
            if (check_zero(ax, "delay line u_pend", d->u_pend[ax], BEFORE_FIRST) ||
                check_zero(ax, "delay line Jn_pend", d->Jn_pend[ax], BEFORE_FIRST))
                return -1;
        } else if (check_torque_inertia(K, ax, "delay line", "u_pend", d->u_pend[ax], "Jn_pend", d->Jn_pend[ax])) {
            return -1;
        }
    }
    return 0;
}

/* output_delay = auto: the evidence of an unactuated axis, all 0 */
static int check_evidence_unused(const Evidence *e, const double *f, int ax) {
    for (int j = 0; j < 10; ++j)
        if (f[j] != 0.0) return refuse(ax, "detector evidence is not 0 (the axis is not actuated)");
    return check_equal(ax, "detector rates seen", e->seen, 0, "the axis is not actuated") ||
           check_equal(ax, "detector samples of evidence", e->n, 0, "the axis is not actuated") ? -1 : 0;
}

/* output_delay = auto: one axis's evidence (AxisEvidence) */
static int check_evidence(const AdobKernel *K, const Evidence *e, int ax, long long k) {
    const double f[] = {e->w1, e->w2, e->u1, e->u2, e->u3, e->sxx0, e->sxx1, e->sx0y, e->sx1y, e->syy};
    if (!K->actuated[ax]) return check_evidence_unused(e, f, ax);
    for (int j = 0; j < 10; ++j)
        if (check_finite(ax, "detector evidence", f[j])) return -1;
    if (!(e->sxx0 >= 0.0 && e->sxx1 >= 0.0 && e->syy >= 0.0))
        return refuse(ax, "detector energies %g, %g, %g are not >= 0", e->sxx0, e->sxx1, e->syy);
    const double umax = fabs(K->tmax[ax]);
    if (fabs(e->u1) > umax || fabs(e->u2) > umax || fabs(e->u3) > umax)
        return refuse(ax, "detector torques %g, %g, %g are outside -%g..%g (the torque limit)", e->u1, e->u2, e->u3,
                      umax, umax);
    return check_equal(ax, "detector rates seen", e->seen, k, "one per sample") ||
           check_equal(ax, "detector samples of evidence", e->n, k > 2 ? k - 2 : 0, "one per sample from the third")
               ? -1 : 0;
}

/* the decision, its last switch and the saturation share */
static int check_decision(const AutoRun *a, long long k) {
    if (check_range(-1, "detector decision", a->delay, 0, 1) || check_range(-1, "detector switched", a->switched, 0, 1) ||
        check_range(-1, "detector switch sample", a->switch_k, -1, k - 1))
        return -1;
    if (a->switch_k < 0 && (a->delay != 0 || a->switched || a->switch_ratio != 0.0))
        return refuse(-1, "detector decision %lld, switched %lld, ratio %g without a switch (switch sample -1)",
                      (long long)a->delay, (long long)a->switched, a->switch_ratio);
    if (!(a->switch_ratio >= 0.0)) return refuse(-1, "detector ratio %g is not >= 0", a->switch_ratio);
    if (check_range(-1, "detector fall-back flag", a->switch_saturated, 0, a->delay == 0 ? 1 : 0)) return -1;
    if (!(a->saturation >= 0.0 && a->saturation <= 1.0))
        return refuse(-1, "detector saturation share %g is not within 0..1", a->saturation);
    return 0;
}

static int check_detector(const AdobKernel *K, const AutoRun *a, long long k) {
    for (int ax = 0; ax < 2; ++ax)
        if (check_observer(K, &a->late[ax], ax, k > 0) || check_evidence(K, &a->ev[ax], ax, k)) return -1;
    return check_decision(a, k);
}

/* rate_source = angle, axis ax: samples seen min(k, 3); every value finite; the last mean rate 0 until k = 2 and
 * the torque and inertia before the last 0 until k = 2, an output and its Jn after; the last unshifted estimate 0
 * until k = 3; the last angle 0 before the first sample */
/* shape: a flat sequence of checks, one per field */
static int check_angle_axis(const AdobKernel *K, const AngleRun *a, long long k, int ax) {
    if (check_equal(ax, "angle samples seen", a->n[ax], k < 3 ? k : 3, "min(k, 3)") ||
        check_finite(ax, "angle theta_prev", a->theta_prev[ax]) || check_finite(ax, "angle w_prev", a->w_prev[ax]) ||
        check_finite(ax, "angle u_prev2", a->u_prev2[ax]) || check_finite(ax, "angle Jn_prev2", a->Jn_prev2[ax]) ||
        check_finite(ax, "angle e_prev", a->e_prev[ax]))
        return -1;
    if (k < 1 && check_zero(ax, "angle theta_prev", a->theta_prev[ax], BEFORE_FIRST)) return -1;
    if (k < 3 && check_zero(ax, "angle e_prev", a->e_prev[ax], "before the third sample")) return -1;
    if (k >= 2) return check_torque_inertia(K, ax, "angle", "u_prev2", a->u_prev2[ax], "Jn_prev2", a->Jn_prev2[ax]);
    return check_zero(ax, "angle w_prev", a->w_prev[ax], "before the second sample") ||
           check_zero(ax, "angle u_prev2", a->u_prev2[ax], "before the second sample") ||
           check_zero(ax, "angle Jn_prev2", a->Jn_prev2[ax], "before the second sample") ? -1 : 0;
}

static int check_angle(const AdobKernel *K, const AngleRun *a, long long k) {
    return check_angle_axis(K, a, k, 0) || check_angle_axis(K, a, k, 1) ? -1 : 0;
}

static int check_reference(const AdobKernel *K, const CtrlRun *c, int ax, int begun) {
    const int set = begun && !K->ref_internal;
    if (check_equal(ax, "reference ref_prev_set", c->ref_prev_set[ax], set,
                    "1 from the first sample on with ref_source = input, else 0") ||
        check_finite(ax, "reference ref_prev", c->ref_prev[ax]))
        return -1;
    return set ? 0 : check_zero(ax, "reference ref_prev", c->ref_prev[ax], "no reference read yet");
}

static int check_ctrl(const AdobKernel *K, const CtrlRun *c) {
    if (check_range(-1, "sample counter k", c->k, 0, KMAX_K)) return -1;
    const int begun = c->k > 0;
    for (int ax = 0; ax < 2; ++ax)
        if (check_observer(K, &c->obs[ax], ax, begun) || check_reference(K, c, ax, begun)) return -1;
    return 0;
}

/* the fields of PredRun that a predictor of this kind never writes: 0, as reset left them */
/* shape: a flat list of fields that must be zero, one comparison per field */
static int check_unused(const PredRun *s, int kind, int ax) {
    if (kind != K_LINEAR && (s->last != 0.0 || s->has_last != 0))
        return refuse(ax, "predictor fields last, has_last are not 0 (unused by this kind of predictor)");
    if (kind != K_ATTRACTOR &&
        (s->count || s->start || s->end || s->i || s->seen || s->has_tracked || s->countdown || s->ready ||
         s->gated || s->radius2 != 0.0 || s->mean != 0.0 || s->m2 != 0.0))
        return refuse(ax, "attractor predictor fields are not 0 (unused by this kind of predictor)");
    return 0;
}

/* the evidence blend: all 0 without one (or before the first sample); with one, started from the first sample on,
 * the weight within 0..1, the last estimate and increments finite (outputs and inputs of successful samples), the
 * two-step increment 0 unless output_delay = 1. The averages C, V only enter the weight, which is clipped (a NaN
 * gives 0), so, like mean and m2, they are accepted whatever their value once the blend runs. */
static int blend_is_zero(const BlendRun *b) {
    return !b->started && b->C == 0.0 && b->V == 0.0 && b->w == 0.0 && b->d_prev == 0.0 && b->s_prev == 0.0 &&
           b->r_prev == 0.0 && b->r2_prev == 0.0;
}

static int check_blend(const Pred *P, const PredRun *s, long long k, int ax) {
    const BlendRun *b = &s->blend;
    if (!(P->kind == K_ATTRACTOR && P->blend_alpha > 0.0 && k > 0))
        return blend_is_zero(b) ? 0 : refuse(ax, "evidence blend fields are not 0 (%s)",
                                             k > 0 ? "this predictor has no blend" : BEFORE_FIRST);
    if (check_equal(ax, "evidence blend started", b->started, 1, "1 from the first sample on") ||
        check_finite(ax, "evidence blend last estimate", b->d_prev) ||
        check_finite(ax, "evidence blend applied increment", b->s_prev) ||
        check_finite(ax, "evidence blend increment", b->r_prev) ||
        check_finite(ax, "evidence blend two-step increment", b->r2_prev))
        return -1;
    if (!(b->w >= 0.0 && b->w <= 1.0)) return refuse(ax, "evidence blend weight %g is not within 0..1", b->w);
    return P->two ? 0 : check_zero(ax, "evidence blend two-step increment", b->r2_prev,
                                   "no two-step fit (output_delay = 0)");
}

static int check_linear(const PredRun *s, long long k, int ax) {
    if (check_equal(ax, "linear predictor has_last", s->has_last, k > 0, "1 from the first sample on") ||
        check_finite(ax, "linear predictor last", s->last))
        return -1;
    return k > 0 ? 0 : check_zero(ax, "linear predictor last", s->last, BEFORE_FIRST);
}

/* What seen samples since reset imply: each sample moves the history head back by one (i = -seen mod H) and,
 * from the H-th on, appends one row; the library keeps the newest min(count, cap) rows and compacts when its
 * end reaches 2 cap (so end = count up to 2 cap, then cycles through cap + 1 .. 2 cap). */
typedef struct {
    long head, count, start, end;
} LibLayout;

static LibLayout lib_layout(const Pred *P, long seen) {
    const long H = P->H, cap = P->cap;
    LibLayout L;
    L.head = (H - seen % H) % H;
    L.count = seen >= H ? seen - H + 1 : 0;
    L.end = L.count <= cap ? L.count : cap + 1 + (L.count - cap - 1) % cap;
    L.start = L.end - (L.count < cap ? L.count : cap);
    return L;
}

static int check_counters(const Pred *P, const PredRun *s, long long k, int ax) {
    const long cap = P->cap;
    const long long seen_max = KMAX_K < (long long)LONG_MAX ? KMAX_K : (long long)LONG_MAX - 1;
    if (check_range(ax, "samples seen", s->seen, 0, seen_max) ||
        check_equal(ax, "samples seen", s->seen, k, "each sample updates the predictor, so it equals k") ||
        check_range(ax, "history head", s->i, 0, P->H - 1) ||
        check_range(ax, "library rows appended", s->count, 0, s->seen) ||
        check_range(ax, "library end", s->end, 0, 2 * cap) || check_range(ax, "library start", s->start, 0, s->end))
        return -1;
    const long long kept = s->end - s->start;
    if (kept > cap) return refuse(ax, "library rows kept %lld (end - start) exceed the capacity %ld", kept, cap);
    if (kept > s->count)
        return refuse(ax, "library rows kept %lld exceed the rows appended %lld", kept, (long long)s->count);
    const LibLayout L = lib_layout(P, (long)s->seen); /* seen <= seen_max: a long */
    if (s->i != L.head || s->count != L.count || s->start != L.start || s->end != L.end)
        return refuse(ax, "history head, library rows appended, start, end = %lld, %lld, %lld, %lld do not follow "
                      "from %lld samples seen (%ld, %ld, %ld, %ld)", (long long)s->i, (long long)s->count,
                      (long long)s->start, (long long)s->end, (long long)s->seen, L.head, L.count, L.start, L.end);
    return 0;
}

static int check_attractor_flags(const Pred *P, const PredRun *s, int ax) {
    const int on = s->count >= P->min_library; /* switched on: from then on every sample tracks neighbours */
    const char *why = on ? "the library holds min_library rows" : "the library holds fewer than min_library rows";
    if (check_equal(ax, "predictor ready", s->ready, on, why) ||
        check_equal(ax, "neighbours tracked", s->has_tracked, on, why) ||
        check_range(ax, "gated", s->gated, 0, on && P->gate2 > 0.0))
        return -1;
    if (s->seen == 0 && (check_zero(ax, "running mean", s->mean, BEFORE_FIRST) ||
                         check_zero(ax, "running m2", s->m2, BEFORE_FIRST)))
        return -1;
    if (!on)
        return check_equal(ax, "re-seed countdown", s->countdown, 0, why) ||
               check_zero(ax, "neighbourhood radius2", s->radius2, why) ? -1 : 0;
    return check_range(ax, "re-seed countdown", s->countdown, P->reseed_every < 1 ? P->reseed_every : 1,
                       P->reseed_every);
}

/* every stored row (valid or stale) is finite and its squared norm is the one lib_append computes from it */
static int check_rows(const Pred *P, const unsigned char *rows, const unsigned char *sq, int ax) {
    const int W = P->W;
    double row[KMAX_W];
    for (long p = 0; p < 2 * P->cap; ++p) {
        for (int c = 0; c < W; ++c) {
            row[c] = image_f64(rows, p * W + c);
            if (!isfinite(row[c])) return refuse(ax, "library row %ld column %d %g is not finite", p, c, row[c]);
        }
        const double want = row_sq(row, P->q), got = image_f64(sq, p);
        if (!same_bits(got, want))
            return refuse(ax, "library squared norm %.17g of row %ld is not the %.17g of the row", got, p, want);
    }
    return 0;
}

static int check_hist(const Pred *P, const unsigned char *hist, int ax) {
    const long H = P->H;
    for (long j = 0; j < 2 * H; ++j) {
        const double v = image_f64(hist, j);
        if (!isfinite(v)) return refuse(ax, "history value %ld %g is not finite", j, v);
    }
    for (long j = 0; j < H; ++j)
        if (!same_bits(image_f64(hist, j), image_f64(hist, j + H)))
            return refuse(ax, "history value %ld differs from its mirror, value %ld", j, j + H);
    return 0;
}

static int check_tracked(const Pred *P, const PredRun *s, const unsigned char *tracked, int ax) {
    const long long lo = s->has_tracked ? s->start : 0, hi = s->has_tracked ? s->end - 1 : 0;
    for (int j = 0; j < P->N; ++j) {
        const long long t = image_i64(tracked, j);
        if (t < lo || t > hi)
            return refuse(ax, "tracked neighbour %d position %lld is outside %lld..%lld (%s)", j, t, lo, hi,
                          s->has_tracked ? "the valid library rows" : "none tracked yet");
    }
    return 0;
}

static int check_pred(const Pred *P, const PredRun *s, const unsigned char *arrays, long long k, int ax) {
    if (check_unused(s, P->kind, ax) || check_blend(P, s, k, ax)) return -1;
    if (P->kind == K_LINEAR) return check_linear(s, k, ax);
    if (P->kind != K_ATTRACTOR) return 0;
    const unsigned char *rows = arrays;
    const unsigned char *sq = rows + 8 * (size_t)(2 * P->cap * P->W);
    const unsigned char *hist = sq + 8 * (size_t)(2 * P->cap);
    const unsigned char *tracked = hist + 8 * (size_t)(2 * P->H);
    if (check_counters(P, s, k, ax) || check_attractor_flags(P, s, ax) || check_rows(P, rows, sq, ax) ||
        check_hist(P, hist, ax) || check_tracked(P, s, tracked, ax))
        return -1;
    return 0;
}

/* an image parsed, not yet checked: the fields read into the structs, the arrays still in the image */
typedef struct {
    CtrlRun ctrl;
    DelayRun dl; /* output_delay = 1 and auto; zero otherwise */
    AutoRun au;  /* output_delay = auto; zero otherwise */
    AngleRun ang; /* rate_source = angle; zero otherwise */
    PredRun pred[2];
    const unsigned char *arrays[2]; /* an attractor axis's arrays inside the image; NULL otherwise */
} Image;

#define MAGIC_VERSION(m) ((unsigned)((m) & 0xffffu))
#define MAGIC_NAME(m) ((m) >> 16) /* "ADOBK2" */

static int check_header(const AdobKernel *K, const StateHeader *h) {
    const StateHeader want = state_header(K);
    if (MAGIC_NAME(h->magic) == MAGIC_NAME(want.magic) && h->magic != want.magic)
        return refuse(-1, "format version %u is not supported: this kernel reads version %u (version 4 adds "
                      "output_delay = auto; version 3 is a little-endian layout of 8-byte fields, the same on "
                      "every platform; version 2 was in the native byte order and C struct layout of the build "
                      "that wrote it)",
                      MAGIC_VERSION(h->magic), MAGIC_VERSION(want.magic));
    if (h->magic != want.magic)
        return refuse(-1, "header magic %#llx is not %#llx (" FOREIGN ")", (unsigned long long)h->magic,
                      (unsigned long long)want.magic);
    for (int delay = -1; delay <= 1; ++delay) /* a controller block of another output delay */
        if (delay != K->delay && h->ctrl_size == (long long)ctrl_block_size(delay))
            return refuse(-1, "header controller block size %lld is that of output_delay = %d, not this kernel's "
                          "output_delay = %d (" FOREIGN ")", (long long)h->ctrl_size, delay, K->delay);
    static const char *const names[] = {"controller block size (+ the delay line and the detector)",
                                        "predictor block size", "predictor kind", "q", "N",
                                        "library_size", "history length H"};
    const long long got[] = {h->ctrl_size, h->pred_size, h->kind, h->q, h->N, h->cap, h->H};
    const long long exp[] = {want.ctrl_size, want.pred_size, want.kind, want.q, want.N, want.cap, want.H};
    for (int f = 0; f < 7; ++f)
        if (got[f] != exp[f])
            return refuse(-1, "header %s %lld is not this kernel's %lld (" FOREIGN ")", names[f], got[f], exp[f]);
    return 0;
}

static StateHeader read_header(const unsigned char *p) {
    StateHeader h;
    h.magic = img_get_u64(&p);
    h.ctrl_size = img_get_i64(&p), h.pred_size = img_get_i64(&p), h.kind = img_get_i64(&p), h.q = img_get_i64(&p);
    h.N = img_get_i64(&p), h.cap = img_get_i64(&p), h.H = img_get_i64(&p);
    return h;
}

#define GET_F(f) r->f = img_get_f64(p);
#define GET_I(f) r->f = img_get_i64(p);
static void read_ctrl(const unsigned char **p, CtrlRun *r) { CTRL_FIELDS(GET_F, GET_I) }
static void read_delay(const unsigned char **p, DelayRun *r) { DELAY_FIELDS(GET_F, GET_I) }
static void read_auto(const unsigned char **p, AutoRun *r) { AUTO_FIELDS(GET_F, GET_I) }
static void read_angle(const unsigned char **p, AngleRun *r) { ANGLE_FIELDS(GET_F, GET_I) }
static void read_pred(const unsigned char **p, PredRun *r) { PRED_FIELDS(GET_F, GET_I) }
#undef GET_F
#undef GET_I

static int image_parse(const AdobKernel *K, const unsigned char *p, size_t len, Image *im) {
    const size_t size = adob_state_size(K);
    if (len >= IMAGE_HEADER_SIZE) {
        const StateHeader h = read_header(p);
        if (check_header(K, &h)) return -1;
    }
    if (len != size)
        return refuse(-1, "%zu bytes is not the %zu bytes of this kernel's state (truncated, padded, or " FOREIGN ")",
                      len, size);
    memset(im, 0, sizeof *im);
    p += IMAGE_HEADER_SIZE;
    read_ctrl(&p, &im->ctrl);
    if (K->delay) read_delay(&p, &im->dl);
    if (K->delay < 0) read_auto(&p, &im->au);
    if (K->rate_angle) read_angle(&p, &im->ang);
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        read_pred(&p, &im->pred[ax]);
        if (K->pred[ax].kind != K_ATTRACTOR) continue;
        im->arrays[ax] = p;
        p += pred_arrays_size(&K->pred[ax]);
    }
    return 0;
}

static int image_check(const AdobKernel *K, const Image *im) {
    if (check_ctrl(K, &im->ctrl) || (K->delay && check_delay_line(K, &im->dl, im->ctrl.k > 0)) ||
        (K->delay < 0 && check_detector(K, &im->au, im->ctrl.k)))
        return -1;
    if (K->rate_angle && check_angle(K, &im->ang, im->ctrl.k)) return -1;
    for (int ax = 0; ax < 2; ++ax)
        if (K->actuated[ax] && check_pred(&K->pred[ax], &im->pred[ax], im->arrays[ax], im->ctrl.k, ax)) return -1;
    return 0;
}

/* n float64 fields into dst (on a little-endian machine the array's bytes are its image: one copy) */
static void read_f64s(const unsigned char **p, double *dst, long n) {
#if ADOB_LITTLE_ENDIAN
    memcpy(dst, *p, 8 * (size_t)n);
    *p += 8 * (size_t)n;
#else
    for (long j = 0; j < n; ++j) dst[j] = img_get_f64(p);
#endif
}

static void image_commit(AdobKernel *K, const Image *im) {
    K->s = im->ctrl;
    K->dl = im->dl;
    if (K->delay < 0) K->au = im->au;
    K->ang = im->ang;
    for (int ax = 0; ax < 2; ++ax) {
        if (!K->actuated[ax]) continue;
        Pred *P = &K->pred[ax];
        P->s = im->pred[ax];
        if (P->kind != K_ATTRACTOR) continue;
        const unsigned char *p = im->arrays[ax];
        read_f64s(&p, P->rows, 2 * P->cap * P->W);
        read_f64s(&p, P->sq, 2 * P->cap);
        read_f64s(&p, P->hist, 2 * P->H);
        for (int j = 0; j < P->N; ++j) P->tracked[j] = (long)img_get_i64(&p); /* checked: within start..end - 1 */
    }
}

/* writing: the same fields in the same order */
#define PUT_F(f) img_put_f64(p, r->f);
#define PUT_I(f) img_put_i64(p, r->f);
static void write_ctrl(unsigned char **p, const CtrlRun *r) { CTRL_FIELDS(PUT_F, PUT_I) }
static void write_delay(unsigned char **p, const DelayRun *r) { DELAY_FIELDS(PUT_F, PUT_I) }
static void write_auto(unsigned char **p, const AutoRun *r) { AUTO_FIELDS(PUT_F, PUT_I) }
static void write_angle(unsigned char **p, const AngleRun *r) { ANGLE_FIELDS(PUT_F, PUT_I) }
static void write_pred(unsigned char **p, const PredRun *r) { PRED_FIELDS(PUT_F, PUT_I) }
#undef PUT_F
#undef PUT_I

static void write_header(unsigned char **p, const StateHeader *h) {
    img_put_u64(p, h->magic);
    img_put_i64(p, h->ctrl_size), img_put_i64(p, h->pred_size), img_put_i64(p, h->kind), img_put_i64(p, h->q);
    img_put_i64(p, h->N), img_put_i64(p, h->cap), img_put_i64(p, h->H);
}

static void write_f64s(unsigned char **p, const double *src, long n) {
#if ADOB_LITTLE_ENDIAN
    memcpy(*p, src, 8 * (size_t)n);
    *p += 8 * (size_t)n;
#else
    for (long j = 0; j < n; ++j) img_put_f64(p, src[j]);
#endif
}

