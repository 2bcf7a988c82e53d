/* adob_params.c -- the parameter checks of dobcore.params (ControllerParams.validate, AttractorParams.validate,
 * seconds_to_samples, literal_attractor_params) and dobcore.kernel.config.kernel_config in C, with the same order
 * and the same messages, and the DOB filter design of dobcore.observer.discretise_lowpass (ZOH of g/(s+g):
 * pole = exp(-g Ts), gain = 1 - pole). The per-variable checks of dobcore.fmu.variables.check_value (type,
 * finiteness, the table's min/max, strings) are check_value below, driven by the generated table (adob_vars.h).
 *
 * Part of adob_fmu.c's translation unit (included there after adob_vars.h, adob_config.h and adob_pyfmt.c). */

/* a variable's value: Real in r, Integer and Boolean in i, String in s (parameters and error_status, by VR) */
typedef struct {
    double r;
    long long i;
    char s[ADOB_STRING_MAX + 1];
} AdobValue;

/* The C below maps every parameter and every AdobConfig field by name: a parameter or a config field added to the
 * Python tables must be added here too (this stops the build until it is). blend_time (the evidence blend of the
 * attractor predictor, config field blend_alpha) is known whether the tables have it yet or not. */
#ifdef VR_blend_time
#define ADOB_HAS_BLEND 1
#else
#define ADOB_HAS_BLEND 0
#endif
typedef char adob_params_known[(ADOB_N_PARAMS == 37 + ADOB_HAS_BLEND) ? 1 : -1];
typedef char adob_config_known[(ADOB_N_CONFIG == 37 + ADOB_HAS_BLEND) ? 1 : -1];

#define PR(name) (v[VR_##name].r)
#define PI(name) (v[VR_##name].i)
#define PS(name) (v[VR_##name].s)

/* "<name> = <value> is not allowed: <allowed>[ (<detail>)]" (dobcore.errors.ParameterError); returns -1 */
static int par_error(char *err, size_t n, const char *name, const char *value, const char *allowed,
                     const char *detail) {
    if (detail != NULL && detail[0] != '\0')
        snprintf(err, n, "%s = %s is not allowed: %s (%s)", name, value, allowed, detail);
    else
        snprintf(err, n, "%s = %s is not allowed: %s", name, value, allowed);
    return -1;
}

static int err_real(char *err, size_t n, const char *name, double x, const char *allowed, const char *detail) {
    char r[48];
    py_repr_double(x, r, sizeof r);
    return par_error(err, n, name, r, allowed, detail);
}

static int err_int(char *err, size_t n, const char *name, long long x, const char *allowed, const char *detail) {
    char r[32];
    snprintf(r, sizeof r, "%lld", x);
    return par_error(err, n, name, r, allowed, detail);
}

static int err_str(char *err, size_t n, const char *name, const char *s, const char *allowed) {
    char r[4 * ADOB_STRING_MAX + 16];
    py_repr_str(s, r, sizeof r);
    return par_error(err, n, name, r, allowed, "");
}

static int p_finite(const char *name, double x, char *err, size_t n) {
    return isfinite(x) ? 0 : err_real(err, n, name, x, "a finite number", "");
}

static int p_positive(const char *name, double x, char *err, size_t n) {
    if (p_finite(name, x, err, n)) return -1;
    return x > 0 ? 0 : err_real(err, n, name, x, "> 0", "");
}

static int p_nonneg(const char *name, double x, char *err, size_t n) {
    if (p_finite(name, x, err, n)) return -1;
    return x >= 0 ? 0 : err_real(err, n, name, x, ">= 0", "");
}

static int p_at_least(const char *name, long long x, long long low, const char *why, char *err, size_t n) {
    char allowed[40];
    if (x >= low) return 0;
    snprintf(allowed, sizeof allowed, ">= %lld", low);
    return err_int(err, n, name, x, allowed, why);
}

/* index of s in the NULL-terminated words, or -1 after the message "one of a, b, c" */
static int p_one_of(const char *name, const char *s, const char *const *words, char *err, size_t n) {
    char allowed[256] = "one of ";
    for (int i = 0; words[i] != NULL; ++i) {
        if (strcmp(s, words[i]) == 0) return i;
        if (i) strncat(allowed, ", ", sizeof allowed - strlen(allowed) - 1);
        strncat(allowed, words[i], sizeof allowed - strlen(allowed) - 1);
    }
    err_str(err, n, name, s, allowed);
    return -1;
}

/* dobcore.params.seconds_to_samples: a duration as a whole number of samples of Ts (relative tolerance 1e-9) */
static int seconds_to_samples(const char *name, double seconds, double Ts, long long minimum, long long *out,
                              char *err, size_t n) {
    if (p_nonneg(name, seconds, err, n)) return -1;
    double ratio = seconds / Ts;
    double r = nearbyint(ratio); /* Python's round(): halves to even */
    if (!(fabs(r) < 9e18)) return err_real(err, n, name, seconds, "a duration of fewer than 9e18 samples of Ts", "");
    if (fabs(ratio - r) > 1e-9 * fmax(1.0, fabs(ratio))) {
        char allowed[64], detail[80];
        snprintf(allowed, sizeof allowed, "a whole multiple of Ts = %g s", Ts);
        snprintf(detail, sizeof detail, "%g s is %.6g samples", seconds, ratio);
        return err_real(err, n, name, seconds, allowed, detail);
    }
    if ((long long)r < minimum) {
        char allowed[80];
        snprintf(allowed, sizeof allowed, ">= %lld x Ts = %g s", minimum, (double)minimum * Ts);
        return err_real(err, n, name, seconds, allowed, "");
    }
    *out = (long long)r;
    return 0;
}

/* dobcore.params.default_samples: a duration left at its default (the table's start value) is rounded to the nearest
 * whole number of samples (halves to even, at least minimum) instead of refused when not a multiple of Ts */
static int default_samples(const char *name, double seconds, int vr, double Ts, long long minimum, long long *out,
                           char *err, size_t n) {
    if (seconds == ADOB_VARS[vr].start_r && isfinite(Ts) && Ts > 0 && fabs(seconds / Ts) < 9e18) {
        long long r = (long long)nearbyint(seconds / Ts);
        *out = r > minimum ? r : minimum;
        return 0;
    }
    return seconds_to_samples(name, seconds, Ts, minimum, out, err, n);
}

/* the axis checks of ControllerParams.validate, for axis i (1 or 2) */
static int validate_axis(const AdobValue *v, int i, char *err, size_t n) {
    char a_name[16], b_name[16], name[16];
    const double a = i == 1 ? PR(Jn1) : PR(Jn2), b = i == 1 ? PR(Jn1_cos) : PR(Jn2_cos);
    snprintf(a_name, sizeof a_name, "Jn%d", i);
    snprintf(b_name, sizeof b_name, "Jn%d_cos", i);
    if (p_positive(a_name, a, err, n) || p_finite(b_name, b, err, n)) return -1;
    if (fabs(b) >= a) {
        char allowed[64];
        snprintf(allowed, sizeof allowed, "|Jn%d_cos| < Jn%d = %g", i, i, a);
        return err_real(err, n, b_name, b, allowed, "the nominal inertia must stay positive for every theta2");
    }
    const double kp = i == 1 ? PR(kp1) : PR(kp2), kd = i == 1 ? PR(kd1) : PR(kd2);
    const double tmax = i == 1 ? PR(tau_max1) : PR(tau_max2);
    const double amp = i == 1 ? PR(ref_amp1) : PR(ref_amp2), freq = i == 1 ? PR(ref_freq1) : PR(ref_freq2);
    snprintf(name, sizeof name, "kp%d", i);
    if (p_nonneg(name, kp, err, n)) return -1;
    snprintf(name, sizeof name, "kd%d", i);
    if (p_nonneg(name, kd, err, n)) return -1;
    snprintf(name, sizeof name, "tau_max%d", i);
    if (p_positive(name, tmax, err, n)) return -1;
    snprintf(name, sizeof name, "ref_amp%d", i);
    if (p_nonneg(name, amp, err, n)) return -1;
    snprintf(name, sizeof name, "ref_freq%d", i);
    return p_nonneg(name, freq, err, n);
}

/* the attractor settings in effect (literal_attractor_params applied for predictor = attractor_literal) */
typedef struct {
    long long q, N, library_size, min_library, reseed_every;
    double tau, ridge, theiler, gate, blend_time;
    const char *expansion, *shrink_to, *search, *solver;
    long long lag, w; /* derived: delay and Theiler window in samples */
} Attractor;

static const char *const EXPANSIONS[] = {"centroid", "nearest", NULL};
static const char *const SHRINKS[] = {"persistence", "zero", NULL};
static const char *const SEARCHES[] = {"tracking", "exact", NULL};
static const char *const SOLVERS[] = {"normal", "lstsq", NULL};

/* AttractorParams.validate(Ts) */
/* shape: a flat sequence of checks, one per field, in dobcore.params' order */
static int validate_attractor(Attractor *a, double Ts, char *err, size_t n) {
    if (p_at_least("q", a->q, 1, "", err, n)) return -1;
    if (p_at_least("N", a->N, a->q + 1, "N must be at least q + 1 for the local linear fit", err, n)) return -1;
    if (default_samples("tau", a->tau, VR_tau, Ts, a->q > 1 ? 1 : 0, &a->lag, err, n)) return -1;
    long long span = a->lag * (a->q - 1);
    if (span > ADOB_MAX_WINDOW_SAMPLES) {
        char allowed[64], detail[80];
        snprintf(allowed, sizeof allowed, "(q - 1) x tau <= %lld samples of Ts", ADOB_MAX_WINDOW_SAMPLES);
        snprintf(detail, sizeof detail, "the delay vector would span %lld samples of history", span);
        return err_real(err, n, "tau", a->tau, allowed, detail);
    }
    if (default_samples("theiler", a->theiler, VR_theiler, Ts, 0, &a->w, err, n)) return -1;
    if (a->w > ADOB_MAX_WINDOW_SAMPLES) {
        char allowed[64];
        snprintf(allowed, sizeof allowed, "<= %lld samples of Ts", ADOB_MAX_WINDOW_SAMPLES);
        return err_real(err, n, "theiler", a->theiler, allowed, "");
    }
    char why[96];
    snprintf(why, sizeof why, "N + Theiler window + 1 = %lld + %lld + 1 points", a->N, a->w);
    if (p_at_least("library_size", a->library_size, a->N + a->w + 1, why, err, n)) return -1;
    if (p_at_least("min_library", a->min_library, a->N, "the predictor needs N neighbours before it switches on",
                   err, n))
        return -1;
    if (a->min_library > a->library_size) {
        char allowed[48];
        snprintf(allowed, sizeof allowed, "<= library_size = %lld", a->library_size);
        return err_int(err, n, "min_library", a->min_library, allowed, "");
    }
    if (p_nonneg("ridge", a->ridge, err, n) || p_nonneg("gate", a->gate, err, n)) return -1;
    if (ADOB_HAS_BLEND && p_nonneg("blend_time", a->blend_time, err, n)) return -1;
    if (p_one_of("expansion", a->expansion, EXPANSIONS, err, n) < 0 ||
        p_one_of("shrink_to", a->shrink_to, SHRINKS, err, n) < 0 ||
        p_one_of("search", a->search, SEARCHES, err, n) < 0 || p_one_of("solver", a->solver, SOLVERS, err, n) < 0)
        return -1;
    return p_at_least("reseed_every", a->reseed_every, 0, "", err, n);
}

static void attractor_from(const AdobValue *v, int literal, Attractor *a) {
    a->q = PI(q), a->N = PI(N), a->library_size = PI(library_size), a->min_library = PI(min_library);
    a->reseed_every = PI(reseed_every);
    a->tau = PR(tau), a->ridge = PR(ridge), a->theiler = PR(theiler), a->gate = PR(gate);
    a->expansion = PS(expansion), a->shrink_to = PS(shrink_to), a->search = PS(search), a->solver = PS(solver);
#if ADOB_HAS_BLEND
    a->blend_time = PR(blend_time);
#else
    a->blend_time = 0.0;
#endif
    if (literal) { /* dobcore.params.literal_attractor_params */
        a->expansion = "nearest", a->shrink_to = "zero", a->gate = 0.0, a->blend_time = 0.0;
        a->min_library = a->N > 50 ? a->N : 50;
    }
}

/* dobcore.kernel.config.kernel_config for validated settings */
static void fill_config(const AdobValue *v, int kind, const Attractor *a, AdobConfig *c) {
    memset(c, 0, sizeof *c);
    c->Ts = PR(Ts);
    c->pole = exp(-PR(dob_cutoff) * PR(Ts)); /* discretise_lowpass: ZOH of g / (s + g) */
    c->gain = 1.0 - c->pole;
    c->Jn1 = PR(Jn1), c->Jn1_cos = PR(Jn1_cos), c->Jn2 = PR(Jn2), c->Jn2_cos = PR(Jn2_cos);
    c->kp1 = PR(kp1), c->kd1 = PR(kd1), c->tau_max1 = PR(tau_max1);
    c->kp2 = PR(kp2), c->kd2 = PR(kd2), c->tau_max2 = PR(tau_max2);
    c->actuated1 = PI(actuated1) != 0, c->actuated2 = PI(actuated2) != 0;
    c->ref_internal = strcmp(PS(ref_source), "internal") == 0;
    c->ref_amp1 = PR(ref_amp1), c->ref_freq1 = PR(ref_freq1);
    c->ref_amp2 = PR(ref_amp2), c->ref_freq2 = PR(ref_freq2), c->ref_ramp = PR(ref_ramp);
    c->kind = kind;
    c->q = (int)a->q, c->N = (int)a->N, c->lag = a->q > 1 ? (int)a->lag : 1, c->theiler = (int)a->w;
    c->cap = (long)a->library_size;
    c->reseed_every = (long)(a->reseed_every ? a->reseed_every
                                             : (a->library_size / 100 > 50 ? a->library_size / 100 : 50));
    c->min_library = (long)a->min_library;
    c->prior = strcmp(a->shrink_to, "persistence") == 0 ? 1.0 : 0.0;
    c->ridge = a->ridge;
    c->gate2 = pow(a->gate, 2.0) * (double)a->q;
    c->nearest = strcmp(a->expansion, "nearest") == 0;
    c->exact = strcmp(a->search, "exact") == 0;
    c->lstsq = strcmp(a->solver, "lstsq") == 0;
    c->rate_angle = strcmp(PS(rate_source), "angle") == 0 ? 1 : strcmp(PS(rate_source), "angle_lead") == 0 ? 2 : 0;
    c->output_delay = PI(output_delay) < 0 && c->rate_angle ? 0 : (int)PI(output_delay); /* auto: the measured rate */
#if ADOB_HAS_BLEND
    /* AttractorNumbers.blend_alpha = 1 - exp(-Ts / blend_time), fed to the kernel for predictor = attractor only */
    double alpha = a->blend_time > 0 ? -expm1(-PR(Ts) / a->blend_time) : 0.0;
    c->blend_alpha = kind == ADOB_KIND_ATTRACTOR && strcmp(PS(predictor), "attractor") == 0 ? alpha : 0.0;
#endif
}

/* ---- dobcore.two_axis: with both axes actuated, the range of the DOB cutoff g for a stable sampled loop ---- */
#define TWO_N 10
#define TWO_SQUARINGS 40
#define TWO_RTOL 1e-4

/* two_axis.implied_inertia: (M11, M12, M22) the nominal model implies at cos(theta2) = c */
static void two_axis_inertia(const AdobValue *v, double c, double m[3]) {
    m[0] = PR(Jn1) + PR(Jn1_cos) * c;
    m[1] = PR(Jn2) + 0.5 * PR(Jn1_cos) * c;
    m[2] = PR(Jn2) + PR(Jn2_cos) * c;
}

/* two_axis.loop_matrix: the linearised sampled loop z(k+1) = F z(k) at cos(theta2) = c, cutoff g (rad/s) */
static void two_axis_matrix(const AdobValue *v, double g, double c, double F[TWO_N][TWO_N]) {
    const double Ts = PR(Ts);
    double m[3];
    two_axis_inertia(v, c, m);
    const double det = m[0] * m[2] - m[1] * m[1];
    const double Mi[2][2] = {{m[2] / det, -m[1] / det}, {-m[1] / det, m[0] / det}};
    const double Jn[2] = {m[0], m[2]}, kp[2] = {PR(kp1), PR(kp2)}, kd[2] = {PR(kd1), PR(kd2)};
    const double pole = exp(-g * Ts);
    double D[2][TWO_N], U[2][TWO_N];
    memset(D, 0, sizeof D);
    memset(F, 0, sizeof(double) * TWO_N * TWO_N);
    for (int i = 0; i < 2; ++i) {
        D[i][6 + i] += pole;
        D[i][8 + i] += 1.0 - pole;
        D[i][2 + i] -= (1.0 - pole) * Jn[i] / Ts;
        D[i][4 + i] += (1.0 - pole) * Jn[i] / Ts;
    }
    memcpy(U, D, sizeof U);
    for (int i = 0; i < 2; ++i) {
        U[i][i] -= Jn[i] * kp[i];
        U[i][2 + i] -= Jn[i] * kd[i];
    }
    for (int i = 0; i < 2; ++i) {
        F[i][i] = 1.0, F[i][2 + i] = Ts, F[2 + i][2 + i] = 1.0, F[4 + i][2 + i] = 1.0;
        memcpy(F[6 + i], D[i], sizeof D[i]);
        memcpy(F[8 + i], U[i], sizeof U[i]);
        for (int j = 0; j < TWO_N; ++j) {
            double acc = Mi[i][0] * U[0][j] + Mi[i][1] * U[1][j];
            F[i][j] += 0.5 * Ts * Ts * acc;
            F[2 + i][j] += Ts * acc;
        }
    }
}

/* two_axis.spectral_radius: repeated squaring, normalised by the largest entry each time */
static double two_axis_radius(double F[TWO_N][TWO_N]) {
    double A[TWO_N][TWO_N], B[TWO_N][TWO_N], L = 0.0;
    memcpy(A, F, sizeof A);
    for (int m = 0; m < TWO_SQUARINGS; ++m) {
        double s = 0.0;
        for (int i = 0; i < TWO_N; ++i)
            for (int j = 0; j < TWO_N; ++j) {
                double acc = 0.0;
                for (int k = 0; k < TWO_N; ++k) acc += A[i][k] * A[k][j];
                B[i][j] = acc;
                if (fabs(acc) > s) s = fabs(acc);
            }
        if (s == 0.0) return 0.0;
        for (int i = 0; i < TWO_N; ++i)
            for (int j = 0; j < TWO_N; ++j) A[i][j] = B[i][j] / s;
        L = 2.0 * L + log(s);
    }
    return exp(L / pow(2.0, TWO_SQUARINGS));
}

static int two_axis_stable(const AdobValue *v, double g, double c) {
    double F[TWO_N][TWO_N];
    two_axis_matrix(v, g, c, F);
    return two_axis_radius(F) < 1.0;
}

/* two_axis.cutoff_limit: the largest stable cutoff over cos(theta2) = -1, -0.75, .., 1 and where it is smallest;
 * INFINITY when the configured cutoff is stable everywhere, 0 when no cutoff is */
static double two_axis_limit(const AdobValue *v, double *c_worst) {
    double worst = INFINITY;
    const double g = PR(dob_cutoff);
    *c_worst = NAN;
    for (int i = 0; i < 9; ++i) {
        const double c = -1.0 + 0.25 * i;
        double m[3];
        two_axis_inertia(v, c, m);
        if (m[0] * m[2] - m[1] * m[1] <= 0.0 || two_axis_stable(v, g, c)) continue;
        double lo, hi = g, probe = fmin(1e-3, 1e-3 * hi);
        if (!two_axis_stable(v, probe, c)) {
            *c_worst = c;
            return 0.0;
        }
        lo = probe;
        while (hi - lo > TWO_RTOL * hi) {
            double mid = 0.5 * (lo + hi);
            if (two_axis_stable(v, mid, c)) lo = mid; else hi = mid;
        }
        if (lo < worst) worst = lo, *c_worst = c;
    }
    return worst;
}

/* two_axis.check_two_axis: refuse a cutoff for which the two-axis loop is unstable (the message of the Python) */
static int check_two_axis(const AdobValue *v, char *err, size_t n) {
    if (!(PI(actuated1) && PI(actuated2))) return 0;
    double c;
    const double g_max = two_axis_limit(v, &c);
    if (isinf(g_max)) return 0;
    char allowed[96], detail[320];
    if (g_max > 0)
        snprintf(allowed, sizeof allowed, "< %.4g rad/s with both axes actuated", g_max);
    else
        snprintf(allowed, sizeof allowed, "none: no cutoff is stable with both axes actuated and these PD gains");
    snprintf(detail, sizeof detail, "the linearised sampled loop is unstable at Ts = %g s, nominal inertias Jn1 = %g + "
             "%g cos theta2, Jn2 = %g + %g cos theta2 kg m^2, kp = %g, %g, kd = %g, %g, worst at cos theta2 = %g",
             PR(Ts), PR(Jn1), PR(Jn1_cos), PR(Jn2), PR(Jn2_cos), PR(kp1), PR(kp2), PR(kd1), PR(kd2), c);
    return err_real(err, n, "dob_cutoff", PR(dob_cutoff), allowed, detail);
}

/* ControllerParams.validate() then kernel_config(): 0 with the kernel's configuration in c, or -1 with the message
 * of the first check that fails (as ParameterError words it) */
/* shape: a flat sequence of checks, one per field, in dobcore.params' order */
static int adob_validate_params(const AdobValue *v, AdobConfig *c, char *err, size_t n) {
    if (p_positive("Ts", PR(Ts), err, n)) return -1;
    if (validate_axis(v, 1, err, n) || validate_axis(v, 2, err, n)) return -1;
    if (p_positive("dob_cutoff", PR(dob_cutoff), err, n) || p_nonneg("ref_ramp", PR(ref_ramp), err, n)) return -1;
    static const char *const REF_SOURCES[] = {"internal", "input", NULL};
    if (p_one_of("ref_source", PS(ref_source), REF_SOURCES, err, n) < 0) return -1;
    static const char *const RATE_SOURCES[] = {"input", "angle", "angle_lead", NULL};
    if (p_one_of("rate_source", PS(rate_source), RATE_SOURCES, err, n) < 0) return -1;
    if (p_one_of("backend", PS(backend), ADOB_BACKENDS, err, n) < 0) return -1;
    int kind = p_one_of("predictor", PS(predictor), ADOB_PREDICTOR_KINDS, err, n);
    if (kind < 0) return -1;
    long long delay = PI(output_delay);
    if (p_at_least("output_delay", delay, -1,
                   "-1 (auto), 0 or 1: samples between the controller's output and its application", err, n))
        return -1;
    if (delay > 1)
        return err_int(err, n, "output_delay", delay, "-1 (auto), 0 or 1",
                       "samples between the controller's output and its application");
    if (delay < 0 && strcmp(PS(rate_source), "input") != 0) delay = 0; /* auto reads the measured rate */
    const int attractor = strncmp(PS(predictor), "attractor", 9) == 0;
    Attractor a;
    attractor_from(v, strcmp(PS(predictor), "attractor_literal") == 0, &a);
    if (validate_attractor(&a, PR(Ts), err, n)) return -1;
    if (delay && attractor && a.w < 1) {
        char allowed[128];
        snprintf(allowed, sizeof allowed, ">= Ts = %g s with output_delay = %s", PR(Ts),
                 delay < 0 ? "-1 (auto, the default; 0 needs no window)" : "1");
        return err_real(err, n, "theiler", a.theiler, allowed,
                        "the two-step fit needs d(j+2) of the newest library row, known one sample after the "
                        "Theiler window");
    }
    /* the native FMU is the compiled kernel: backend = python (the numpy reference) needs Python */
    if (strcmp(PS(backend), "compiled") != 0)
        return err_str(err, n, "backend", PS(backend), "compiled in AttractorDOB-native.fmu (it has no Python; "
                       "backend = python runs in AttractorDOB.fmu)");
    if (check_two_axis(v, err, n)) return -1; /* after every field is valid, as the pythonfmu slave checks it */
    fill_config(v, ADOB_KIND_CODES[kind], &a, c);
    return 0;
}

/* dobcore.fmu.variables.check_value for a Real or Integer value x of variable var: finite, within min/max */
static int check_number(const AdobVar *var, double x, long long ix, char *err, size_t n) {
    char allowed[160];
    if (var->type == 'R' && !isfinite(x)) return err_real(err, n, var->name, x, "a finite number", "");
    double value = var->type == 'R' ? x : (double)ix;
    if (value >= var->min && value <= var->max) return 0;
    snprintf(allowed, sizeof allowed, "within [%g, %g]%s%s (the modelDescription's min/max)", var->min, var->max,
             var->unit[0] ? " " : "", var->unit);
    return var->type == 'R' ? err_real(err, n, var->name, x, allowed, "")
                            : err_int(err, n, var->name, ix, allowed, "");
}

/* check_value for a String: at most ADOB_STRING_MAX bytes (the message shows its first 80 characters) */
static int check_string(const AdobVar *var, const char *s, char *err, size_t n) {
    if (strlen(s) <= ADOB_STRING_MAX) return 0;
    char head[4 * 80 + 1];
    size_t j = 0;
    for (int chars = 0; s[j] != '\0' && j < sizeof head - 1; ++j) {
        if (((unsigned char)s[j] & 0xC0) != 0x80 && ++chars > 80) break;
        head[j] = s[j];
    }
    head[j] = '\0';
    char allowed[64];
    snprintf(allowed, sizeof allowed, "a string of at most %d bytes without NUL", ADOB_STRING_MAX);
    return err_str(err, n, var->name, head, allowed);
}
