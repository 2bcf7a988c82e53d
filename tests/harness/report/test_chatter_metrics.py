"""The chatter figures of harness/report/metrics.py (torque_step_rms in N m, torque_variation_rate in
N m/s) against their closed forms on a sampled sine and an alternating torque, in both windows."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.report.metrics import METRIC_KEYS, WINDOW_KEYS, chatter, compute_metrics, window_metrics

TS = 0.01


def sampled_sine(n: int, amp: float, freq: float, phase: float = 0.3) -> np.ndarray:
    return amp * np.sin(2 * math.pi * freq * TS * np.arange(n) + phase)


def sine_step_rms(amp: float, freq: float) -> float:
    """RMS of the first difference of a sampled sine: 2 A sin(pi f Ts) cos(.) has RMS
    sqrt(2) A sin(pi f Ts)."""
    return math.sqrt(2) * amp * math.sin(math.pi * freq * TS)


def sine_variation_rate(amp: float, freq: float) -> float:
    """Mean |2 A sin(pi f Ts) cos(phi)| over a uniform phase is 2 A sin(pi f Ts) 2 / pi; per
    second, divided by Ts."""
    return 4 * amp * math.sin(math.pi * freq * TS) / (math.pi * TS)


@pytest.mark.parametrize("amp, freq", [(2.0, 0.7), (0.5, 3.3), (10.0, 17.1)])
def test_chatter_of_a_sampled_sine_has_its_closed_form(amp, freq):
    # 20,000 samples: 140..3420 periods at a frequency incommensurate with Ts
    step_rms, rate = chatter(sampled_sine(20_000, amp, freq), TS)
    assert step_rms == pytest.approx(sine_step_rms(amp, freq), rel=2e-3)
    assert rate == pytest.approx(sine_variation_rate(amp, freq), rel=2e-3)
    # below the continuous limit 4 A f (a sine's total variation is 4 A a period) by at most
    # sin(x) / x >= 1 - x^2 / 6, x = pi f Ts
    x = math.pi * freq * TS
    assert 4 * amp * freq * (1 - x * x / 6) * (1 - 2e-3) <= rate <= 4 * amp * freq


def test_chatter_of_an_alternating_torque():
    u = 1.5 * np.where(np.arange(1001) % 2 == 0, 1.0, -1.0)
    step_rms, rate = chatter(u, TS)
    assert step_rms == pytest.approx(3.0, rel=1e-12)          # every step is 2 A
    assert rate == pytest.approx(3.0 / TS, rel=1e-12)


def test_chatter_of_too_few_samples_is_nan():
    assert all(math.isnan(v) for v in chatter([1.0], TS))
    assert all(math.isnan(v) for v in chatter([1.0, 2.0], 0.0))


def _record(t, tau):
    n = t.size
    zero = np.zeros(n)
    return {"time": t, "ref1": zero, "theta1": 1e-3 * np.ones(n), "d_fb1": np.sin(t),
            "d_true1": np.sin(t), "d_est1": np.sin(t), "theta2": 0.1 * np.sin(t), "tau1": tau,
            "predictor_ready": (t >= 5.0).astype(float)}


def test_both_windows_report_the_chatter_of_their_own_samples():
    """Learning window 3..30 s: a 1 N m sine at 2 Hz; steady window 30..60 s: a 0.2 N m sine
    at 0.7 Hz; each window's figures are their sine's, in metrics.json's keys."""
    assert {"torque_step_rms", "torque_variation_rate"} <= set(METRIC_KEYS)
    assert {"torque_step_rms_learning", "torque_variation_rate_learning"} <= set(WINDOW_KEYS)
    n = 6000
    t = np.arange(n) * TS
    tau = np.where(t < 30.0 - 1e-9, sampled_sine(n, 1.0, 2.0), sampled_sine(n, 0.2, 0.7))
    steady = compute_metrics(_record(t, tau), metrics_from=30.0, t_end=60.0, ref_freq=0.7,
                             tau_max=30.0)
    assert steady["torque_step_rms"] == pytest.approx(sine_step_rms(0.2, 0.7), rel=0.02)
    assert steady["torque_variation_rate"] == pytest.approx(sine_variation_rate(0.2, 0.7),
                                                            rel=0.02)
    ctrl = {"Ts": TS, "ref_freq1": 0.7, "ref_ramp": 3.0}
    learning = window_metrics({"estimate": _record(t, tau)}, {"estimate": ctrl},
                              metrics_from=30.0)["estimate"]
    assert learning["torque_step_rms_learning"] == pytest.approx(sine_step_rms(1.0, 2.0),
                                                                 rel=0.02)
    assert learning["torque_variation_rate_learning"] == pytest.approx(
        sine_variation_rate(1.0, 2.0), rel=0.02)
