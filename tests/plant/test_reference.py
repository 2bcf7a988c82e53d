"""Python reference plant: the paper's numbers, analytic facts, and validation of every parameter."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant_model import reference as ref
from plant_model.reference import PlantParameterError, PlantParams

RNG = np.random.default_rng(20261213)


def random_states(n: int) -> np.ndarray:
    return np.column_stack([RNG.uniform(-math.pi, math.pi, (n, 2)), RNG.uniform(-3.0, 3.0, (n, 2))])


def test_defaults_reproduce_the_paper_plant_of_method_notes():
    p = PlantParams()
    for x in random_states(20):
        th1, th2, w1, w2 = x
        tau = RNG.uniform(-5, 5, 2)
        m = np.array([[1.25 + 0.5 * math.cos(th2), 0.25 + 0.25 * math.cos(th2)],
                      [0.25 + 0.25 * math.cos(th2), 0.25]])
        np.testing.assert_allclose(ref.mass_matrix(th2, p), m, rtol=0, atol=1e-15)
        c = np.array([-0.25 * math.sin(th2) * (2 * w1 * w2 + w2 ** 2), 0.25 * math.sin(th2) * w1 ** 2])
        g = np.array([9.81 * math.sin(th1) + 4.905 * math.sin(th1 + th2), 4.905 * math.sin(th1 + th2)])
        f = np.array([0.01 * w1, 0.1 * w2])
        alpha = ref.accelerations(x, tau, p)
        np.testing.assert_allclose(m @ alpha + c + g + f, tau, rtol=0, atol=1e-12)


def test_nominal_inertia_is_the_diagonal_of_the_mass_matrix():
    p = PlantParams(I1=0.02, I2=0.01, Jm2=0.1, lc1=0.3, lc2=0.2)
    (a1, b1), (a2, b2) = ref.nominal_inertia(p)
    assert ref.nominal_inertia(PlantParams()) == ((1.25, 0.5), (0.25, 0.0))
    for th2 in RNG.uniform(-math.pi, math.pi, 10):
        m = ref.mass_matrix(th2, p)
        assert m[0, 0] == pytest.approx(a1 + b1 * math.cos(th2), rel=1e-14)
        assert m[1, 1] == pytest.approx(a2 + b2 * math.cos(th2), rel=1e-14)


def test_energy_rate_equals_power_of_torques_minus_friction():
    """dE/dt = tau . omega - sum(b w^2 + fc w tanh(w / width)) at any state (energy and dynamics agree)."""
    p = PlantParams(fc1=0.3, fc2=0.2, coulomb_width=0.5, I1=0.01, I2=0.02, Jm2=0.05)
    for x in random_states(10):
        tau = RNG.uniform(-5, 5, 2)
        dx = ref.derivatives(x, tau, p)
        eps = 1e-6
        grad = np.array([(ref.energy(x + eps * e, p) - ref.energy(x - eps * e, p)) / (2 * eps) for e in np.eye(4)])
        w = x[2:]
        friction = np.array([p.b1 * w[0] + p.fc1 * math.tanh(w[0] / p.coulomb_width),
                             p.b2 * w[1] + p.fc2 * math.tanh(w[1] / p.coulomb_width)])
        assert grad @ dx == pytest.approx(tau @ w - friction @ w, rel=1e-7, abs=1e-8)


def test_energy_is_zero_hanging_down_and_positive_elsewhere():
    p = PlantParams()
    assert ref.energy(np.zeros(4), p) == 0.0
    assert ref.energy(np.array([math.pi, 0.0, 0.0, 0.0]), p) == pytest.approx(9.81 * (2 * 0.5 + 2 * (0.5 + 0.5)))  # both links upright
    assert all(ref.energy(x, p) > 0 for x in random_states(10))


def test_rk4_conserves_energy_without_friction_and_torque():
    """10 s at 0.25 ms from a large swing: relative energy drift below 1e-8."""
    p = PlantParams(b1=0.0, b2=0.0)
    x = np.array([1.2, -0.8, 0.5, -1.0])
    e0 = ref.energy(x, p)
    energies = []
    for k in range(40000):
        x = ref.rk4_step(x, (0.0, 0.0), 0.25e-3, p)
        if k % 400 == 399:
            energies.append(ref.energy(x, p))
    drift = np.max(np.abs(np.array(energies) - e0)) / e0
    assert drift < 1e-8, drift
    assert np.ptp(x) > 0.1  # it really moved


def test_rk4_is_fourth_order():
    p = PlantParams()
    x0, tau = np.array([0.7, -0.4, 0.3, 0.2]), np.array([0.5, -0.1])

    def run(h):
        x = x0
        for _ in range(round(0.2 / h)):
            x = ref.rk4_step(x, tau, h, p)
        return x

    exact = run(1e-4)
    e1, e2 = np.linalg.norm(run(0.01) - exact), np.linalg.norm(run(0.005) - exact)
    assert 12 < e1 / e2 < 20  # 2^4 = 16


def test_small_angles_match_the_linearisation():
    """Jacobian at the bottom equals [[0, I], [-J0^-1 K, -J0^-1 B]] with K the gravity stiffness."""
    p = PlantParams(I1=0.01, I2=0.02, lc1=0.3)
    k = p.g * np.array([[p.m1 * p.lc1 + p.m2 * p.l1 + p.m2 * p.lc2, p.m2 * p.lc2],
                        [p.m2 * p.lc2, p.m2 * p.lc2]])
    j0inv = np.linalg.inv(ref.mass_matrix(0.0, p))
    expected = np.block([[np.zeros((2, 2)), np.eye(2)], [-j0inv @ k, -j0inv @ np.diag([p.b1, p.b2])]])
    eps = 1e-7
    jac = np.column_stack([(ref.derivatives(eps * e, (0, 0), p) - ref.derivatives(-eps * e, (0, 0), p)) / (2 * eps)
                           for e in np.eye(4)])
    np.testing.assert_allclose(jac, expected, rtol=1e-7, atol=1e-7)


def test_disturbance_is_torque_minus_nominal_inertia_times_acceleration():
    d = ref.disturbance(np.zeros(4), [2.0, 1.0], [1.0, -4.0], [1.25, 0.25])
    np.testing.assert_array_equal(d, [0.75, 2.0])
    # On the plant itself with axis 2 at rest and theta2 = 0, d1 = J12 alpha2 + c1 + g1 + f1 exactly.
    p = PlantParams()
    x = np.array([0.3, 0.0, 0.0, 0.0])
    tau = np.array([1.0, 0.0])
    alpha = ref.accelerations(x, tau, p)
    (a1, b1), _ = ref.nominal_inertia(p)
    d1 = ref.disturbance(x, tau, alpha, [a1 + b1, 0.25])[0]
    assert d1 == pytest.approx(0.5 * alpha[1] + 9.81 * math.sin(0.3) + 4.905 * math.sin(0.3), rel=1e-12)


def test_point_masses_are_allowed():
    p = PlantParams(I1=0.0, I2=0.0, Jm1=0.0, Jm2=0.0)
    assert np.linalg.det(ref.mass_matrix(0.0, p)) > 0


@pytest.mark.parametrize("field, value, allowed", [
    ("m1", 0.0, "> 0"), ("m2", -1.0, "> 0"), ("l1", 0.0, "> 0"), ("l2", -0.5, "> 0"),
    ("lc1", -0.1, ">= 0"), ("lc2", 0.6, "lc2 <= l2"), ("I1", -1e-3, ">= 0"), ("I2", -1.0, ">= 0"),
    ("Jm1", -0.5, ">= 0"), ("Jm2", -1.0, ">= 0"), ("b1", -0.01, ">= 0"), ("b2", -1.0, ">= 0"),
    ("fc1", -1.0, ">= 0"), ("fc2", -0.1, ">= 0"), ("g", -9.81, ">= 0"), ("coulomb_width", 0.0, "> 0"),
    ("m1", float("nan"), "finite"), ("l2", float("inf"), "finite"), ("g", float("-inf"), "finite"),
    ("b1", "abc", "finite float"),
])
def test_every_bad_parameter_raises_naming_it(field, value, allowed):
    with pytest.raises(PlantParameterError) as info:
        PlantParams(**{field: value})
    msg = str(info.value)
    assert msg.startswith(field) and allowed in msg
    assert str(value) in msg or repr(value) in msg
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(lc2=0.0, I2=0.0, Jm2=0.0), "J22"),
    (dict(lc1=0.0, I1=0.0, Jm1=0.0), "singular"),
])
def test_a_singular_mass_matrix_is_refused(kwargs, fragment):
    with pytest.raises(PlantParameterError, match=fragment):
        PlantParams(**kwargs)
