"""The controller's sampling clock: which samples k*Ts a communication step contains.

The controller samples at ``t_k = t0 + k*Ts`` from its start time ``t0``, whatever the host's
communication points are. A step ``[t, t + h)`` runs every sample due before its end::

    t_k < t + h - eps,    eps = min(Ts, h) / 4

The tolerance ``eps`` absorbs the rounding of hosts that add up time (``t += h``): an hour of
``t += Ts/10`` at Ts = 1 ms drifts by 2.7 us, 2.7 % of h, while a sample instant that is not on
the host's grid is at least ``min(Ts, h)`` away from a step end (or exactly on it) whenever the
grids are commensurate, so a quarter of the finer grid decides every such case the way exact
times would. For steps that are not divisors of Ts the rule still puts each sample in the step
that contains it, give or take ``eps``.

The count is computed from the times, not counted sample by sample, so a step of any length
costs the same to schedule; a step longer than :data:`MAX_SAMPLES_PER_STEP` samples is refused.
"""
from __future__ import annotations

import math

from dobcore.errors import DobError

__all__ = ["ClockError", "MAX_SAMPLES_PER_STEP", "tolerance", "check_start", "samples_in_step"]

#: Most samples one fmi2DoStep may run (10^6: 10^4 s at Ts = 10 ms, a few seconds of CPU).
MAX_SAMPLES_PER_STEP = 1_000_000
#: Largest |time| accepted, s (about 31,700 years): keeps the time resolution far below any Ts.
MAX_TIME = 1e12


class ClockError(DobError, ValueError):
    """A start time, communication point or step that the clock cannot honour."""


def tolerance(Ts: float, h: float) -> float:
    """The time tolerance of a step of length ``h`` for sample time ``Ts``, s."""
    return 0.25 * min(Ts, h)


def check_start(start: float) -> float:
    """``start`` as a start time, or :class:`ClockError`."""
    if not (isinstance(start, (int, float)) and math.isfinite(start) and abs(start) <= MAX_TIME):
        raise ClockError(f"start time {start!r} s is not allowed: a finite time with |t| <= {MAX_TIME:g} s")
    return float(start)


def samples_in_step(t0: float, Ts: float, k: int, now: float, t: float, h: float) -> int:
    """Number of samples, from sample ``k`` on, that the step ``doStep(t, h)`` runs.

    ``now`` is the end of the previous step (the time the controller is at); ``t`` must equal
    it within the tolerance. Raises :class:`ClockError` for a non-finite or non-positive step,
    a step that does not start at ``now``, a time whose floating-point resolution is too coarse
    for ``h``, or more than :data:`MAX_SAMPLES_PER_STEP` samples.
    """
    eps = 0.25 * (Ts if Ts < h else h)
    end = t + h
    # one chained test for the usual case (every comparison with NaN is false)
    if not (h > 0.0 and -MAX_TIME <= t <= MAX_TIME and -MAX_TIME <= end <= MAX_TIME
            and abs(t - now) <= eps and math.ulp(abs(t) + h) * 64 <= eps):
        _refuse(Ts, now, t, h)
    limit = end - eps
    if t0 + k * Ts >= limit:  # no sample due: the step holds the outputs
        return 0
    if t0 + (k + 1) * Ts >= limit:  # one sample, the usual case at h <= Ts
        return 1
    approx = (limit - t0) / Ts - k
    if approx > MAX_SAMPLES_PER_STEP + 2:
        raise ClockError(f"communication step {h!r} s would run about {approx:.6g} samples of Ts = {Ts:g} s; "
                         f"at most {MAX_SAMPLES_PER_STEP} samples ({MAX_SAMPLES_PER_STEP * Ts:g} s) per doStep")
    # last due sample index: the largest j with t0 + j*Ts < limit, estimated then corrected
    j = math.ceil((limit - t0) / Ts) - 1
    while t0 + (j + 1) * Ts < limit:
        j += 1
    while j >= k and t0 + j * Ts >= limit:
        j -= 1
    n = max(0, j - k + 1)
    if n > MAX_SAMPLES_PER_STEP:
        raise ClockError(f"communication step {h!r} s would run {n} samples of Ts = {Ts:g} s; at most "
                         f"{MAX_SAMPLES_PER_STEP} samples ({MAX_SAMPLES_PER_STEP * Ts:g} s) per doStep")
    return n


def _refuse(Ts: float, now: float, t: float, h: float) -> None:
    """Raise the :class:`ClockError` that says why ``doStep(t, h)`` cannot be run."""
    if not (math.isfinite(t) and abs(t) <= MAX_TIME):
        raise ClockError(f"communication point {t!r} s is not allowed: a finite time with |t| <= {MAX_TIME:g} s")
    if not (math.isfinite(h) and h > 0.0):
        raise ClockError(f"communication step {h!r} s is not allowed: a finite step > 0")
    eps = tolerance(Ts, h)
    if not abs(t + h) <= MAX_TIME:
        raise ClockError(f"communication step {h!r} s from t = {t!r} s ends after the largest time "
                         f"allowed, {MAX_TIME:g} s")
    if abs(t - now) > eps:
        raise ClockError(f"doStep at t = {t!r} s does not start at the current time {now!r} s "
                         f"(tolerance {eps:.3g} s)")
    raise ClockError(f"communication step {h!r} s at t = {t!r} s is below the time resolution there "
                     f"({math.ulp(abs(t) + h):.3g} s); use a longer step or an earlier start time")
