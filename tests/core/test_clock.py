"""The sampling clock (dobcore.fmu.clock): the samples a step runs, for the communication points real hosts make."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dobcore.fmu.clock import MAX_SAMPLES_PER_STEP, ClockError, check_start, samples_in_step, tolerance


def exact_counts(Ts: float, ratio: int, steps: int) -> np.ndarray:
    """Samples per step for exact communication points t_i = i*h, h = Ts/ratio (ratio >= 1), start 0:
    step i = [i h, (i+1) h) holds sample k when i*h <= k*Ts < (i+1)*h, i.e. when i is a multiple of ratio."""
    counts = np.zeros(steps, dtype=np.int64)
    counts[::ratio] = 1
    return counts


@pytest.mark.slow
@pytest.mark.parametrize("Ts,ratio", [(0.01, 1), (0.01, 10), (0.001, 1), (0.001, 10)])
def test_an_hour_of_accumulated_time_samples_like_exact_time(Ts, ratio):
    """One simulated hour of a host that adds up time (t += h): every step whose end or start is a sample
    instant -- the only steps where rounding could move a sample -- runs exactly the samples the exact-time
    drive runs (the steps in between have the nearest sample at least h away from both ends)."""
    h = Ts / ratio
    steps = int(round(3600.0 / h))
    t = np.cumsum(np.concatenate(([0.0], np.full(steps, h))))  # sequential adds, as the host does
    assert abs(t[-1] - 3600.0) > 0  # the drift is real
    exact = exact_counts(Ts, ratio, steps)
    k_before = np.concatenate(([0], np.cumsum(exact)[:-1]))
    risky = np.union1d(np.arange(0, steps, ratio), np.arange(ratio - 1, steps, ratio))
    tl, kl, el = t.tolist(), k_before.tolist(), exact.tolist()
    bad = [(i, tl[i]) for i in risky.tolist()
           if samples_in_step(0.0, Ts, kl[i], tl[i], tl[i], tl[i + 1] - tl[i]) != el[i]]
    assert not bad, bad[:5]
    assert int(exact.sum()) == int(round(3600.0 / Ts))


@pytest.mark.parametrize("ratio", [0.3, 0.7, 1.0, 2.5, 4.0, 10.0])
def test_steps_that_are_not_divisors_run_each_sample_once_in_order(ratio):
    """Any step size: over 50 s every sample runs exactly once, in the step that contains its instant
    (within the tolerance), whether the host adds up time or computes it."""
    Ts = 0.01
    h = Ts / ratio
    for accumulate in (False, True):
        k = 0
        t = now = 0.0
        for i in range(int(50.0 / h)):
            nxt = t + h if accumulate else (i + 1) * h
            n = samples_in_step(0.0, Ts, k, now, t, nxt - t)
            for j in range(k, k + n):  # each sample due in this step, none later
                assert j * Ts < nxt - tolerance(Ts, nxt - t) + 1e-12
            k += n
            t = now = nxt
        assert abs(k - 50.0 / Ts) <= 1


def test_a_step_spanning_many_samples_is_counted_not_looped():
    assert samples_in_step(0.0, 0.01, 0, 0.0, 0.0, 1000.0) == 100000
    assert samples_in_step(0.0, 0.01, 5, 0.05, 0.05, 0.05) == 5
    with pytest.raises(ClockError, match="at most"):
        samples_in_step(0.0, 0.01, 0, 0.0, 0.0, 0.01 * (MAX_SAMPLES_PER_STEP + 10))
    with pytest.raises(ClockError):
        samples_in_step(0.0, 0.01, 0, 0.0, 0.0, 1e308)


@pytest.mark.parametrize("t,h,match", [
    (math.nan, 0.01, "communication point"), (math.inf, 0.01, "communication point"),
    (0.0, math.nan, "communication step"), (0.0, 0.0, "communication step"), (0.0, -0.01, "communication step"),
    (0.5, 0.01, "does not start at the current time"), (1e11, 1e-7, "time resolution"),
])
def test_bad_times_are_refused_with_the_reason(t, h, match):
    with pytest.raises(ClockError, match=match):
        samples_in_step(0.0, 0.01, 0, 0.0 if t != 1e11 else 1e11, t, h)


def test_start_time_must_be_finite():
    assert check_start(2.5) == 2.5
    for bad in (math.nan, math.inf, -math.inf, 1e300):
        with pytest.raises(ClockError, match="start time"):
            check_start(bad)


def test_a_start_time_offsets_the_sample_instants():
    # samples at 10.0 + k*0.01: the step [10.0, 10.025) runs samples 0, 1, 2
    assert samples_in_step(10.0, 0.01, 0, 10.0, 10.0, 0.025) == 3
    assert samples_in_step(10.0, 0.01, 3, 10.025, 10.025, 0.005) == 0
    assert samples_in_step(10.0, 0.01, 3, 10.03, 10.03, 0.01) == 1
