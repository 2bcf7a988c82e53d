"""``rate_source = angle | angle_lead``: the observer forms each axis's rate from the sampled angle
(:class:`dobcore.observer.AngleObserver`). Analytic cases: an axis of inertia Jn under a torque
held over each sample and a constant disturbance d moves with a constant acceleration over each
interval, so its sampled angle is known in closed form, and the observer's raw estimate is then
d exactly (its filtered estimate d (1 - p^(k-1))) and its rate the true rate once d_hat = d.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from dobcore.kernel.compiled import CompiledController, kernel_available
from dobcore.controller import Controller
from dobcore.errors import ParameterError
from dobcore.observer import AngleObserver, DisturbanceObserver
from dobcore.params import ControllerParams

TS, G, JN = 0.01, 100.0, 1.3


def held_torque_axis(u, d, J=JN, Ts=TS, slope=0.0):
    """Angles and rates at t_k of an axis J theta'' = u(k) - d - slope t with u(k) held over
    [t_k, t_k+1), integrated in closed form (the acceleration is linear over each interval)."""
    theta, omega = [0.0], [0.0]
    for k, uk in enumerate(u):
        a = (uk - d - slope * k * Ts) / J  # at t_k; it falls by slope / J per second
        theta.append(theta[-1] + Ts * omega[-1] + 0.5 * Ts * Ts * a - slope * Ts ** 3 / (6 * J))
        omega.append(omega[-1] + Ts * a - slope * Ts * Ts / (2 * J))
    return np.array(theta), np.array(omega)


@pytest.mark.parametrize("lead", [False, True])
def test_constant_disturbance_under_varying_torques_is_estimated_exactly(lead):
    rng = np.random.default_rng(3)
    u, d = rng.uniform(-5.0, 5.0, 400), 1.7
    theta, omega = held_torque_axis(u, d)
    obs = AngleObserver(TS, G, lead=lead)
    p = math.exp(-G * TS)
    for k in range(len(u)):
        d_hat, w = obs.update_angle(theta[k])
        want = d * (1.0 - p ** (k - 1)) if k >= 2 else 0.0
        assert d_hat == pytest.approx(want, abs=1e-9), k
        if k >= 40:  # d_hat = d to 1e-16: the rate at t_k is exact
            assert w == pytest.approx(omega[k], abs=1e-9), k
        obs.applied(u[k], JN)


def test_a_disturbance_linear_in_time_gives_the_rate_paths_estimate():
    """The half sample angle_lead moves its estimate forward: for d linear in time its raw
    estimate is the rate path's (the mean of d over the last interval), so once both filters
    have forgotten their different starts (the angle path starts a sample later) they agree."""
    rng = np.random.default_rng(4)
    u = rng.uniform(-5.0, 5.0, 300)
    theta, omega = held_torque_axis(u, 0.4, slope=2.5)
    by_angle, by_rate = AngleObserver(TS, G, lead=True), DisturbanceObserver(TS, G)
    for k in range(len(u)):
        d_angle, _ = by_angle.update_angle(theta[k])
        d_rate = by_rate.update(omega[k])
        if k >= 40:
            assert d_angle == pytest.approx(d_rate, abs=1e-9), k
        by_angle.applied(u[k], JN)
        by_rate.applied(u[k], JN)


@pytest.mark.parametrize("lead", [False, True])
def test_ramp_gives_its_slope_and_no_disturbance(lead):
    obs = AngleObserver(TS, G, lead=lead)
    for k in range(50):
        d_hat, w = obs.update_angle(0.2 + 0.75 * k * TS)
        obs.applied(0.0, JN)
        assert d_hat == pytest.approx(0.0, abs=1e-9)
        assert w == pytest.approx(0.75 if k else 0.0, abs=1e-9)


@pytest.mark.parametrize("lead", [False, True])
def test_sine_angle_gives_the_filtered_inertial_torque(lead):
    """theta = A sin(w t) with no torque: d = -J theta'' = J A w^2 sin(w t). The unshifted
    estimate e(k) is J times minus the second difference over Ts^2 (centred on t_k-1), the raw one
    e(k) (angle) or 1.5 e(k) - 0.5 e(k-1) (angle_lead); filtered by the ZOH g/(s+g) it settles to the filter's steady sine
    response, computed here in closed form."""
    A, f = 0.3, 0.7
    w0 = 2 * math.pi * f
    obs = AngleObserver(TS, G, lead=lead)
    p = math.exp(-G * TS)
    err_d, err_w = [], []
    for k in range(600):
        t = k * TS
        d_hat, w = obs.update_angle(A * math.sin(w0 * t))
        obs.applied(0.0, JN)
        if k < 300:
            continue
        # second difference of a sine: -4 sin^2(w0 Ts / 2) / Ts^2 A sin(w0 t_k-1); filter: (1-p)/(1 - p z^-1)
        amp = JN * A * 4 * math.sin(w0 * TS / 2) ** 2 / TS ** 2
        z1 = np.exp(-1j * w0 * TS)
        H = (1 - p) / (1 - p * z1) * ((1.5 * z1 - 0.5 * z1 * z1) if lead else z1)
        err_d.append(d_hat - amp * abs(H) * math.sin(w0 * t + np.angle(H)))
        # the rate: the mean rate over [t_k-1, t_k] moved to t_k with the estimated acceleration
        err_w.append(w - A * w0 * math.cos(w0 * t))
    assert np.max(np.abs(err_d)) < 1e-9 * JN * A * w0 ** 2
    assert np.max(np.abs(err_w)) < 3e-3 * A * w0  # second order in w0 Ts: the filter's lag on d_hat


def test_rate_inputs_are_not_read():
    """With rate_source = angle the omega inputs do not matter (a rig connects only the angles)."""
    rng = np.random.default_rng(5)
    theta = np.cumsum(rng.normal(0, 1e-3, (300, 2)), axis=0)
    for make in ([Controller] + ([CompiledController] if kernel_available() else [])):
        a = make(ControllerParams(rate_source="angle_lead", actuated2=True, kp2=100.0, predictor="estimate"))
        b = make(ControllerParams(rate_source="angle_lead", actuated2=True, kp2=100.0, predictor="estimate"))
        for th1, th2 in theta:
            assert a.sample(th1, th2, 0.0, 0.0) == b.sample(th1, th2, 5.0, -3.0)


def test_rate_source_is_checked():
    with pytest.raises(ParameterError, match="rate_source = 'encoder' is not allowed: one of input, angle, angle_lead"):
        ControllerParams(rate_source="encoder").validate()


# --- through both controller FMUs ------------------------------------------------------------

@pytest.fixture(scope="module")
def sessions(dist, tmp_path_factory):
    import os

    from harness.engine.connections import CONTROLLER, PLANT
    from harness.engine.master import CosimSession
    d = tmp_path_factory.mktemp("native_dist")
    os.symlink(dist / PLANT.fmu, d / PLANT.fmu)
    os.symlink(dist / "AttractorDOB-native.fmu", d / CONTROLLER.fmu)
    with CosimSession(dist) as py, CosimSession(d) as nat:
        yield py, nat


def _steady_rms(data, t_from=30.0):
    keep = data["time"] >= t_from
    return float(np.sqrt(np.mean((data["theta1"][keep] - data["ref1"][keep]) ** 2)))


#: measured on the paper scenario, 60 s, steady window 30..60 s (clean angles), theta1 RMS error
#: against the rate path's 1.014 mrad (estimate) and 0.282 mrad (attractor): angle 1.566 and 0.784
#: mrad (1.54x, 2.78x: the half sample of lag), angle_lead 1.116 and 0.364 mrad (1.10x, 1.29x)
ANGLE_VS_RATE = {("angle", "estimate"): 1.7, ("angle", "attractor"): 3.0,
                 ("angle_lead", "estimate"): 1.2, ("angle_lead", "attractor"): 1.5}


@pytest.mark.parametrize("source,mode", sorted(ANGLE_VS_RATE))
def test_closed_loop_by_angle_is_close_to_the_loop_by_rate(sessions, source, mode):
    from harness.scenario.scenarios import load_scenario
    py, nat = sessions
    spec = next(s for s in load_scenario("paper").runs() if s.mode == mode).replace(t_end=60.0)
    by_rate = py.run_spec(spec)
    angle = spec.replace(controller={**spec.controller, "rate_source": source})
    a, b = py.run_spec(angle), nat.run_spec(angle)
    assert by_rate.error is None and a.error is None and b.error is None
    for col in a.data:  # one kernel in both FMUs
        assert np.array_equal(a.data[col], b.data[col], equal_nan=True), col
    assert np.abs(a.data["tau1"]).max() < 30.0  # never saturated
    ratio = _steady_rms(a.data) / _steady_rms(by_rate.data)
    assert 0.9 < ratio < ANGLE_VS_RATE[source, mode], ratio


@pytest.mark.skipif(not kernel_available(), reason="kernel not built")
@pytest.mark.parametrize("field,value,message", [(10, 7, "angle samples seen"), (8, math.nan, "angle e_prev"),
                                                 (5, 99.0, "angle u_prev2")])
def test_the_state_images_angle_block_is_checked(field, value, message):
    """The angle block follows the 64-byte header and the 120-byte controller block (output_delay
    0): theta_prev, w_prev, u_prev2, Jn_prev2, e_prev (2 float64 each), then n (2 int64)."""
    import struct
    c = CompiledController(ControllerParams(rate_source="angle", predictor="estimate"))
    for k in range(20):
        c.sample(0.01 * math.sin(k / 5), 0.0, 0.0, 0.0)
    image = bytearray(c._kernel.state())
    at = 64 + 120 + 8 * field
    image[at:at + 8] = struct.pack("<q", value) if isinstance(value, int) else struct.pack("<d", value)
    with pytest.raises(ValueError, match=message):
        c._kernel.set_state(bytes(image))
    c._kernel.set_state(c._kernel.state())  # the untouched image restores
