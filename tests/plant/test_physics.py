"""The plant FMU's dynamics against an independent derivation, physics, the Python reference and itself."""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from plant_model import reference as ref
from plant_model.reference import PlantParams
from support.plant_instance import PlantInstance

pytestmark = pytest.mark.fmu

RNG = np.random.default_rng(7)
PARAM_NAMES = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "Jm1", "Jm2", "b1", "b2", "fc1", "fc2", "g",
               "coulomb_width")


def random_params(rng) -> PlantParams:
    l1, l2 = rng.uniform(0.3, 1.0, 2)
    return PlantParams(m1=rng.uniform(0.5, 2), m2=rng.uniform(0.5, 2), l1=l1, l2=l2,
                       lc1=l1 * rng.uniform(0.2, 1), lc2=l2 * rng.uniform(0.2, 1),
                       I1=rng.uniform(0, 0.1), I2=rng.uniform(0, 0.1), Jm1=rng.uniform(0, 0.5),
                       Jm2=rng.uniform(0, 0.2), b1=rng.uniform(0, 0.2), b2=rng.uniform(0, 0.2),
                       fc1=rng.uniform(0, 0.5), fc2=rng.uniform(0, 0.5), g=9.81, coulomb_width=rng.uniform(0.5, 2))


def as_start_values(p: PlantParams) -> dict[str, float]:
    return {n: getattr(p, n) for n in PARAM_NAMES}


@lru_cache(maxsize=None)
def sympy_model():
    """Equations of motion from sympy's Lagrangian mechanics: rigid links in frames, the Lagrangian from
    kinetic and potential energy, joint torques and friction as loads. Nothing from plant_model."""
    import sympy as sp
    from sympy.physics import mechanics as me

    q1, q2 = me.dynamicsymbols("q1 q2")
    u1, u2 = me.dynamicsymbols("q1 q2", 1)
    m1, m2, l1, lc1, lc2, I1, I2, Jm1, Jm2, b1, b2, fc1, fc2, g, w = sp.symbols(
        "m1 m2 l1 lc1 lc2 I1 I2 Jm1 Jm2 b1 b2 fc1 fc2 g w", real=True)
    tau1, tau2 = sp.symbols("tau1 tau2", real=True)
    N = me.ReferenceFrame("N")  # N.y points up, gravity along -N.y
    A = N.orientnew("A", "Axis", [q1, N.z])  # link 1, absolute angle from the downward vertical
    B = A.orientnew("B", "Axis", [q2, A.z])  # link 2, relative to link 1
    O = me.Point("O")
    O.set_vel(N, 0)
    P1 = O.locatenew("P1", -lc1 * A.y)
    J2 = O.locatenew("J2", -l1 * A.y)
    P2 = J2.locatenew("P2", -lc2 * B.y)
    P1.v2pt_theory(O, N, A)
    J2.v2pt_theory(O, N, A)
    P2.v2pt_theory(J2, N, B)
    link1 = me.RigidBody("link1", P1, A, m1, (me.inertia(A, 0, 0, I1), P1))
    link2 = me.RigidBody("link2", P2, B, m2, (me.inertia(B, 0, 0, I2), P2))
    for body, point in ((link1, P1), (link2, P2)):
        body.potential_energy = body.mass * g * point.pos_from(O).dot(N.y)
    rotors = sp.Rational(1, 2) * (Jm1 * u1 ** 2 + Jm2 * u2 ** 2)  # reflected motor inertias on the joint rates
    L = me.Lagrangian(N, link1, link2) + rotors
    joint1 = tau1 - b1 * u1 - fc1 * sp.tanh(u1 / w)
    joint2 = tau2 - b2 * u2 - fc2 * sp.tanh(u2 / w)
    loads = [(A, joint1 * N.z), (B, joint2 * N.z), (A, -joint2 * N.z)]
    lm = me.LagrangesMethod(L, [q1, q2], forcelist=loads, frame=N)
    lm.form_lagranges_equations()
    acc = lm.mass_matrix.LUsolve(lm.forcing)
    energy = (sum(b.kinetic_energy(N) + b.potential_energy for b in (link1, link2)) + rotors
              + (m1 * lc1 + m2 * l1 + m2 * lc2) * g)  # constant: zero with both links hanging down
    x = sp.symbols("x1:5", real=True)
    subs = {q1: x[0], q2: x[1], u1: x[2], u2: x[3]}
    args = (x, (tau1, tau2), (m1, m2, l1, lc1, lc2, I1, I2, Jm1, Jm2, b1, b2, fc1, fc2, g, w))
    f_acc = sp.lambdify(args, [me.msubs(a, subs) for a in acc], "math", cse=True)
    f_energy = sp.lambdify(args[0:1] + args[2:], me.msubs(energy, subs), "math")
    return f_acc, f_energy


def sym_args(p: PlantParams):
    return (p.m1, p.m2, p.l1, p.lc1, p.lc2, p.I1, p.I2, p.Jm1, p.Jm2, p.b1, p.b2, p.fc1, p.fc2, p.g,
            p.coulomb_width)


def test_model_exchange_derivatives_match_a_sympy_lagrangian_derivation():
    f_acc, f_energy = sympy_model()
    worst = 0.0
    for p in [PlantParams()] + [random_params(RNG) for _ in range(4)]:
        with PlantInstance("ModelExchange") as fmu:
            fmu.initialize(**as_start_values(p))
            fmu.enter_continuous_time_mode()
            for _ in range(25):
                x = np.concatenate([RNG.uniform(-math.pi, math.pi, 2), RNG.uniform(-3, 3, 2)])
                tau = RNG.uniform(-5, 5, 2)
                fmu.set_states(x)
                fmu.set(tau1=tau[0], tau2=tau[1])
                dx = fmu.derivatives()
                expected = np.array(f_acc(x, tau, sym_args(p)))
                assert dx[:2] == list(x[2:])
                err = np.abs(np.array(dx[2:]) - expected) / np.maximum(np.abs(expected), 1e-3 * np.abs(expected).max())
                worst = max(worst, err.max())
                assert fmu.get("alpha1", "alpha2") == dx[2:]
                assert fmu.get("energy")[0] == pytest.approx(f_energy(x, sym_args(p)), rel=1e-12)
    assert worst < 1e-10, worst


def test_model_exchange_derivatives_equal_the_python_reference():
    for p in [PlantParams(), random_params(RNG)]:
        with PlantInstance("ModelExchange") as fmu:
            fmu.initialize(**as_start_values(p))
            fmu.enter_continuous_time_mode()
            for _ in range(20):
                x = np.concatenate([RNG.uniform(-math.pi, math.pi, 2), RNG.uniform(-3, 3, 2)])
                tau = RNG.uniform(-5, 5, 2)
                fmu.set_states(x)
                fmu.set(tau1=tau[0], tau2=tau[1])
                np.testing.assert_allclose(fmu.derivatives(), ref.derivatives(x, tau, p), rtol=1e-14, atol=1e-14)


def run_cs(fmu: PlantInstance, h: float, n: int, names=("theta1", "theta2", "omega1", "omega2")):
    rows = [fmu.get(*names)]
    for k in range(n):
        fmu.do_step(k * h, h)
        rows.append(fmu.get(*names))
    return np.array(rows)


def test_co_simulation_conserves_energy_without_friction_and_torque():
    """10 s of a large swing at solver_step 0.25 ms: relative energy drift below 1e-7."""
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(b1=0.0, b2=0.0, theta1_0=1.5, theta2_0=-1.0, omega1_0=1.0, solver_step=0.25e-3)
        rows = run_cs(fmu, 0.01, 1000, names=("energy", "theta2"))
    e = rows[:, 0]
    drift = np.abs(e - e[0]).max() / e[0]
    assert drift < 1e-7, drift
    assert np.ptp(rows[:, 1]) > 1.0  # a real, nonlinear motion


def test_friction_dissipates_energy_monotonically():
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(theta1_0=1.0, fc1=0.05, fc2=0.05, b1=0.05)
        e = run_cs(fmu, 0.01, 300, names=("energy",))[:, 0]
    assert np.all(np.diff(e) < 0) and e[-1] < 0.9 * e[0]


@pytest.mark.parametrize("mode", [0, 1])
def test_small_angle_modes_oscillate_at_the_linearised_natural_frequencies(mode):
    p = PlantParams(b1=0.0, b2=0.0, I1=0.01, lc1=0.3)
    k = p.g * np.array([[p.m1 * p.lc1 + p.m2 * p.l1 + p.m2 * p.lc2, p.m2 * p.lc2], [p.m2 * p.lc2, p.m2 * p.lc2]])
    w2, vecs = np.linalg.eig(np.linalg.solve(ref.mass_matrix(0.0, p), k))
    order = np.argsort(w2)
    omega_n, v = math.sqrt(w2[order[mode]].real), vecs[:, order[mode]].real
    amp = 1e-4 * v / np.abs(v).max()
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(**as_start_values(p), theta1_0=amp[0], theta2_0=amp[1])
        rows = run_cs(fmu, 0.01, 500, names=("theta1", "theta2"))
    t = 0.01 * np.arange(501)
    expected = np.outer(np.cos(omega_n * t), amp)
    assert np.abs(rows - expected).max() < 1e-3 * 1e-4  # frequency right to far better than 1e-3 rad/s over 5 s
    # a 0.1 % frequency error would already show
    wrong = np.outer(np.cos(1.001 * omega_n * t), amp)
    assert np.abs(rows - wrong).max() > 1e-3 * 1e-4


def driving_segments():
    rng = np.random.default_rng(3)
    return [(0.5 * (i + 1), rng.uniform(-2, 2), rng.uniform(-0.5, 0.5)) for i in range(20)]


def test_model_exchange_with_cvode_agrees_with_co_simulation_over_10_s():
    segments = driving_segments()
    start = dict(theta1_0=0.4, theta2_0=-0.3, fc1=0.05, fc2=0.02, coulomb_width=0.5)
    with PlantInstance("ModelExchange") as fmu:
        fmu.initialize(**start)
        fmu.enter_continuous_time_mode()
        me = np.array([x for _, x in fmu.run_cvode(segments, dt=0.01, rtol=1e-10)])
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(**start)
        cs = [fmu.get("theta1", "theta2", "omega1", "omega2")]
        for k in range(1000):
            t_end, tau1, tau2 = segments[k // 50]
            fmu.set(tau1=tau1, tau2=tau2)
            fmu.do_step(0.01 * k, 0.01)
            cs.append(fmu.get("theta1", "theta2", "omega1", "omega2"))
        cs = np.array(cs)
    assert me.shape == cs.shape == (1001, 4)
    err = np.abs(me[:, :2] - cs[:, :2]).max()
    assert err < 1e-6, err
    assert np.ptp(cs[:, 0]) > 0.5  # driven well away from rest


def test_co_simulation_matches_the_python_reference_step_by_step():
    p = random_params(np.random.default_rng(11))
    h, hs = 0.01, 0.25e-3
    rng = np.random.default_rng(5)
    x = np.array([0.3, -0.2, 0.1, 0.4])
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(**as_start_values(p), theta1_0=x[0], theta2_0=x[1], omega1_0=x[2], omega2_0=x[3],
                       solver_step=hs)
        worst = 0.0
        for k in range(200):
            tau = rng.uniform(-3, 3, 2)
            fmu.set(tau1=tau[0], tau2=tau[1])
            fmu.do_step(k * h, h)
            for _ in range(40):
                x = ref.rk4_step(x, tau, hs, p)
            got = np.array(fmu.get("theta1", "theta2", "omega1", "omega2"))
            worst = max(worst, np.abs(got - x).max())
            alpha = ref.accelerations(x, tau, p)
            np.testing.assert_allclose(fmu.get("alpha1", "alpha2"), alpha, rtol=1e-9, atol=1e-9)
            assert fmu.get("energy")[0] == pytest.approx(ref.energy(x, p), rel=1e-10)
    assert worst < 1e-12, worst  # same arithmetic in C and Python: measured bit-identical with gcc -O2


def test_a_step_that_is_not_a_multiple_ends_with_one_short_rk4_step():
    p = PlantParams()
    x0 = np.array([0.5, 0.2, 0.0, 0.0])
    tau = (1.0, 0.0)
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(theta1_0=x0[0], theta2_0=x0[1], tau1=tau[0])
        fmu.do_step(0.0, 0.0101)  # 40 steps of 0.25 ms, then one of 0.1 ms
        got = np.array(fmu.get("theta1", "theta2", "omega1", "omega2"))
        fmu.do_step(0.0101, 0.0099)  # ends at 0.02 s: 39 steps + 0.15 ms
        got2 = np.array(fmu.get("theta1", "theta2", "omega1", "omega2"))
        assert fmu.fmu.getRealStatus(2) == pytest.approx(0.02, abs=1e-15)  # fmi2LastSuccessfulTime
    x = x0
    for _ in range(40):
        x = ref.rk4_step(x, tau, 0.25e-3, p)
    x = ref.rk4_step(x, tau, 0.0101 - 40 * 0.25e-3, p)
    np.testing.assert_allclose(got, x, rtol=0, atol=1e-14)
    for _ in range(39):
        x = ref.rk4_step(x, tau, 0.25e-3, p)
    x = ref.rk4_step(x, tau, 0.0099 - 39 * 0.25e-3, p)
    np.testing.assert_allclose(got2, x, rtol=0, atol=1e-14)
    # with a coarse solver step, dropping the short step or rounding it up would be far off
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(theta1_0=x0[0], theta2_0=x0[1], tau1=tau[0], solver_step=4e-3)
        fmu.do_step(0.0, 0.01)  # 2 x 4 ms + 2 ms
        coarse = np.array(fmu.get("theta1", "theta2", "omega1", "omega2"))
    x = ref.rk4_step(ref.rk4_step(ref.rk4_step(x0, tau, 4e-3, p), tau, 4e-3, p), tau, 0.01 - 8e-3, p)
    np.testing.assert_allclose(coarse, x, rtol=0, atol=1e-15)
    dropped = ref.rk4_step(ref.rk4_step(x0, tau, 4e-3, p), tau, 4e-3, p)
    rounded_up = ref.rk4_step(dropped, tau, 4e-3, p)
    assert np.abs(coarse - dropped).max() > 1e-4 and np.abs(coarse - rounded_up).max() > 1e-4


def test_a_whole_multiple_with_rounding_error_takes_whole_steps_only():
    """0.3 / 0.1 = 2.9999999999999996 in floating point: three RK4 steps, no sliver of a fourth."""
    p = PlantParams()
    x0 = np.array([1.0, 0.0, 0.0, 0.0])
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(theta1_0=x0[0], solver_step=0.1)
        fmu.do_step(0.0, 0.3)
        got = np.array(fmu.get("theta1", "theta2", "omega1", "omega2"))
    x = x0
    for _ in range(3):
        x = ref.rk4_step(x, (0, 0), 0.1, p)
    np.testing.assert_allclose(got, x, rtol=0, atol=1e-15)


def test_communication_points_do_not_drift():
    """10 000 steps of 1 ms, the master accumulating t += h: every step is accepted, the end time is 10 s."""
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(theta1_0=0.1)
        t = 0.0
        for _ in range(10000):
            fmu.do_step(t, 1e-3)
            t += 1e-3
        assert fmu.fmu.getRealStatus(2) == pytest.approx(10.0, abs=1e-9)
