"""The DOB against analytic answers, and the controller's bookkeeping."""
import math

import numpy as np
import pytest

from dobcore.controller import Controller
from dobcore.errors import InputError
from dobcore.observer import DisturbanceObserver, discretise_lowpass
from dobcore.params import ControllerParams
from dobcore.control_law import SineReference, pd_torque


def test_lowpass_discretisation_is_exact():
    p, b = discretise_lowpass(100.0, 0.01)
    assert p == pytest.approx(math.exp(-1.0), rel=1e-14)
    assert b == pytest.approx(1 - math.exp(-1.0), rel=1e-14)


@pytest.mark.parametrize("g,Ts", [(100.0, 0.01), (50.0, 0.02), (200.0, 0.001), (1e-3, 1e-3), (1e4, 0.01)])
def test_closed_form_lowpass_equals_python_controls_zoh(g, Ts):
    """The run-time closed form against python-control's zero-order-hold discretisation of g/(s+g)."""
    control = pytest.importorskip("control")
    sysd = control.sample_system(control.tf([g], [1.0, g]), Ts, method="zoh")
    num, den = float(sysd.num[0][0][0]), [float(v) for v in sysd.den[0][0]]
    p, b = discretise_lowpass(g, Ts)
    assert abs(p - (-den[1] / den[0])) <= 2 * math.ulp(p)
    assert abs(b - num / den[0]) <= 2 * math.ulp(max(b, 1e-300)) + 1e-300


def simulate_axis(J, Ts, d_of_t, n, u_of_k=lambda k: 0.0, cutoff=100.0):
    """A rigid axis J alpha = u - d(t), integrated exactly for a held u and given d."""
    obs = DisturbanceObserver(Ts, cutoff)
    omega, est, true_mean = 0.0, [], []
    sub = 200
    for k in range(n):
        est.append(obs.update(omega))
        u = u_of_k(k)
        obs.applied(u, J)
        # integrate omega over [k Ts, (k+1) Ts] with a fine midpoint rule on d
        h = Ts / sub
        ts = k * Ts + h * (np.arange(sub) + 0.5)
        d = d_of_t(ts)
        omega += np.sum(u - d) * h / J
        true_mean.append(np.mean(d))
    return np.array(est), np.array(true_mean)


def test_dob_recovers_a_constant_disturbance():
    est, _ = simulate_axis(J=1.3, Ts=0.01, d_of_t=lambda t: 2.5 + 0 * t, n=200,
                           u_of_k=lambda k: 0.7 * math.sin(k / 7))
    assert abs(est[-1] - 2.5) < 1e-12


def test_dob_tracks_a_slow_disturbance_with_the_expected_lag():
    # d(t) = sin(w t): unfiltered the estimate is the mean over the last interval (one sample
    # late); the first-order filter adds the lag of b / (1 - p z^-1). Compare with that model.
    Ts, g, w = 0.01, 100.0, 2 * np.pi * 0.5
    est, mean_d = simulate_axis(J=0.8, Ts=Ts, d_of_t=lambda t: np.sin(w * t), n=600, cutoff=g)
    p = math.exp(-g * Ts)
    model = np.zeros_like(est)
    for k in range(1, len(est)):
        model[k] = p * model[k - 1] + (1 - p) * mean_d[k - 1]
    np.testing.assert_allclose(est, model, atol=1e-9)
    # at low frequency the estimate lags d by half a sample (interval mean) plus the filter's
    # group delay p / (1 - p) samples: about 1.08 Ts here
    k = np.arange(300, 600)
    lag = Ts * (0.5 + p / (1 - p))
    assert np.max(np.abs(est[k] - np.sin(w * (k * Ts - lag)))) < 2e-3
    assert np.max(np.abs(est[k] - np.sin(w * k * Ts))) > 10 * 2e-3


def test_sine_reference_derivatives_match_finite_differences():
    r = SineReference(0.3, 0.7, 3.0)
    for t in (0.5, 1.7, 2.9, 4.0):
        h = 1e-5
        f0, d0, a0 = r.at(t)
        fp, dp, _ = r.at(t + h)
        fm, dm, _ = r.at(t - h)
        assert (fp - fm) / (2 * h) == pytest.approx(d0, abs=1e-7)
        assert (dp - dm) / (2 * h) == pytest.approx(a0, abs=1e-6)
    assert r.at(0.0) == (0.0, 0.0, 0.0)


def test_pd_torque_saturates():
    assert pd_torque(1.0, (1.0, 0.0, 0.0), 0.0, 0.0, 225.0, 30.0, 0.0, 30.0) == 30.0
    assert pd_torque(1.0, (-1.0, 0.0, 0.0), 0.0, 0.0, 225.0, 30.0, 0.0, 30.0) == -30.0
    assert pd_torque(2.0, (0.01, 0.0, 0.0), 0.0, 0.0, 100.0, 0.0, 0.5, 30.0) == pytest.approx(2.5)


def test_passive_axis_gets_no_torque_and_nan_input_is_refused_without_side_effects():
    c = Controller(ControllerParams())
    o = c.sample(0.0, 0.1, 0.0, 0.2)
    assert o.tau2 == 0.0 and o.d_fb2 == 0.0 and c.k == 1
    with pytest.raises(InputError, match="omega1 = nan"):
        c.sample(0.0, 0.1, float("nan"), 0.2)
    assert c.k == 1
