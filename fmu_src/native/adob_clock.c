/* adob_clock.c -- dobcore.fmu.clock in C: which samples t0 + k Ts a communication step [t, t + h) runs, with the
 * tolerance eps = min(Ts, h) / 4 and the same refusals and messages (see dobcore/fmu/clock.py for the reasoning).
 * Part of adob_fmu.c's translation unit (after adob_vars.h and adob_pyfmt.c). */

/* math.ulp(x) of a finite x >= 0 */
static double ulp_of(double x) { return nextafter(x, HUGE_VAL) - x; }

/* dobcore.fmu.clock.check_start: 0, or -1 with the message */
static int clock_check_start(double start, char *err, size_t n) {
    if (isfinite(start) && fabs(start) <= ADOB_MAX_TIME) return 0;
    char r[48];
    py_repr_double(start, r, sizeof r);
    snprintf(err, n, "start time %s s is not allowed: a finite time with |t| <= %g s", r, ADOB_MAX_TIME);
    return -1;
}

/* dobcore.fmu.clock._refuse: the message saying why doStep(t, h) cannot be run */
static void clock_refuse(double Ts, double now, double t, double h, char *err, size_t n) {
    char rt[48], rh[48], rn[48];
    py_repr_double(t, rt, sizeof rt), py_repr_double(h, rh, sizeof rh), py_repr_double(now, rn, sizeof rn);
    if (!(isfinite(t) && fabs(t) <= ADOB_MAX_TIME)) {
        snprintf(err, n, "communication point %s s is not allowed: a finite time with |t| <= %g s", rt, ADOB_MAX_TIME);
        return;
    }
    if (!(isfinite(h) && h > 0.0)) {
        snprintf(err, n, "communication step %s s is not allowed: a finite step > 0", rh);
        return;
    }
    double eps = 0.25 * (Ts < h ? Ts : h);
    if (!(fabs(t + h) <= ADOB_MAX_TIME))
        snprintf(err, n, "communication step %s s from t = %s s ends after the largest time allowed, %g s", rh, rt,
                 ADOB_MAX_TIME);
    else if (fabs(t - now) > eps)
        snprintf(err, n, "doStep at t = %s s does not start at the current time %s s (tolerance %.3g s)", rt, rn,
                 eps);
    else
        snprintf(err, n, "communication step %s s at t = %s s is below the time resolution there (%.3g s); use a "
                 "longer step or an earlier start time", rh, rt, ulp_of(fabs(t) + h));
}

static long long clock_too_many(double h, double Ts, double count, int about, char *err, size_t n) {
    char rh[48];
    py_repr_double(h, rh, sizeof rh);
    if (about)
        snprintf(err, n, "communication step %s s would run about %.6g samples of Ts = %g s; at most %lld samples "
                 "(%g s) per doStep", rh, count, Ts, ADOB_MAX_SAMPLES_PER_STEP, (double)ADOB_MAX_SAMPLES_PER_STEP * Ts);
    else
        snprintf(err, n, "communication step %s s would run %.0f samples of Ts = %g s; at most %lld samples (%g s) "
                 "per doStep", rh, count, Ts, ADOB_MAX_SAMPLES_PER_STEP, (double)ADOB_MAX_SAMPLES_PER_STEP * Ts);
    return -1;
}

/* dobcore.fmu.clock.samples_in_step: the number of samples from sample k on that doStep(t, h) runs, the controller
 * being at time now; -1 with the message for a step it cannot run */
/* shape: dobcore.fmu.clock.samples_in_step line for line (its one chained test of the usual case) */
static long long clock_samples_in_step(double t0, double Ts, long long k, double now, double t, double h, char *err,
                                       size_t n) {
    double eps = 0.25 * (Ts < h ? Ts : h);
    double end = t + h;
    if (!(h > 0.0 && -ADOB_MAX_TIME <= t && t <= ADOB_MAX_TIME && -ADOB_MAX_TIME <= end && end <= ADOB_MAX_TIME &&
          fabs(t - now) <= eps && ulp_of(fabs(t) + h) * 64 <= eps)) {
        clock_refuse(Ts, now, t, h, err, n);
        return -1;
    }
    double limit = end - eps;
    if (t0 + (double)k * Ts >= limit) return 0;
    if (t0 + (double)(k + 1) * Ts >= limit) return 1;
    double approx = (limit - t0) / Ts - (double)k;
    if (approx > (double)ADOB_MAX_SAMPLES_PER_STEP + 2) return clock_too_many(h, Ts, approx, 1, err, n);
    long long j = (long long)ceil((limit - t0) / Ts) - 1;
    while (t0 + (double)(j + 1) * Ts < limit) ++j;
    while (j >= k && t0 + (double)j * Ts >= limit) --j;
    long long count = j - k + 1 > 0 ? j - k + 1 : 0;
    if (count > ADOB_MAX_SAMPLES_PER_STEP) return clock_too_many(h, Ts, (double)count, 0, err, n);
    return count;
}
