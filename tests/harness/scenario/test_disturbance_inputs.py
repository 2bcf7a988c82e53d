"""The plant's external disturbance inputs d_ext1, d_ext2 and the disturbance sources of
harness/scenario/disturbances.py.

Plant: joint i feels tau_i + d_ext_i. Checked against the Python reference (plant_model.reference,
Model Exchange derivatives and Co-Simulation steps with a constant and a sinusoidal d_ext), and
against physics independent of both: a torque d held over a step does the work d (theta(t + h) -
theta(t)), so without friction and tau the energy changes by the sum of those works. The value
references of every earlier variable stay as they were.

Sources: file interpolation and its refusals; the generated series' known properties (Lorenz on
its attractor's bounds with a positive Lyapunov exponent, Mackey-Glass's period of about 50 and its
range, Rossler's period), scaling, seeding.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.scenario import disturbances as D
from plant_model import reference as ref
from plant_model.reference import PlantParams
from support.plant_instance import PlantInstance
from plant_model.variables import VALUE_REFERENCES, VARIABLES

#: every plant variable's value reference before d_ext was added (the FMU of commit e5c1022)
EARLIER = ("theta1", "theta2", "omega1", "omega2", "alpha1", "alpha2", "energy", "tau1", "tau2",
           "m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "Jm1", "Jm2", "b1", "b2", "fc1", "fc2",
           "g", "coulomb_width", "theta1_0", "theta2_0", "omega1_0", "omega2_0", "solver_step",
           "omega_max")


# ---------------------------------------------------------------------------------------------
# The plant's inputs
# ---------------------------------------------------------------------------------------------
def test_d_ext_is_appended_and_every_earlier_value_reference_stays():
    assert {n: VALUE_REFERENCES[n] for n in EARLIER} == {n: i for i, n in enumerate(EARLIER)}
    assert VALUE_REFERENCES["d_ext1"] == len(EARLIER) and VALUE_REFERENCES["d_ext2"] == len(EARLIER) + 1
    by = {v.name: v for v in VARIABLES}
    for n in ("d_ext1", "d_ext2"):
        assert by[n].kind == "input" and by[n].unit == "N.m" and by[n].start == 0.0
        assert "feels tau" in by[n].description and "sees -d_ext" in by[n].description


@pytest.mark.fmu
def test_d_ext_acts_as_a_torque_on_its_joint_in_the_fmu_and_the_reference():
    """Model Exchange derivatives: alpha(tau, d_ext) = alpha(tau + d_ext, 0) bit for bit in the
    C model, and equal to the Python reference with d_ext."""
    rng = np.random.default_rng(3)
    p = PlantParams(fc1=0.3, fc2=0.1)
    with PlantInstance("ModelExchange") as fmu:
        fmu.initialize(fc1=p.fc1, fc2=p.fc2)
        fmu.enter_continuous_time_mode()
        for _ in range(50):
            x = rng.uniform(-2, 2, 4)
            tau, d = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
            fmu.set_states(x)
            fmu.set(tau1=tau[0], tau2=tau[1], d_ext1=d[0], d_ext2=d[1])
            with_d = fmu.derivatives()
            fmu.set(tau1=0.0, tau2=0.0, d_ext1=tau[0] + d[0], d_ext2=tau[1] + d[1])
            as_d = fmu.derivatives()
            fmu.set(tau1=tau[0] + d[0], tau2=tau[1] + d[1], d_ext1=0.0, d_ext2=0.0)
            as_tau = fmu.derivatives()
            assert with_d[2:] == as_tau[2:] == as_d[2:]
            np.testing.assert_allclose(with_d, ref.derivatives(x, tau, p, d), rtol=1e-12, atol=1e-12)
            # and it is not nothing: the same state without d_ext accelerates differently
            fmu.set(tau1=tau[0], tau2=tau[1], d_ext1=0.0, d_ext2=0.0)
            assert abs(fmu.derivatives()[2] - with_d[2]) > 1e-6


def _co_simulate(p, d_of_t, *, h=0.001, steps=3000, tau=(0.0, 0.0), x0=(0.8, -0.5, 0.0, 1.0)):
    """Co-Simulation of the FMU with d_ext = d_of_t(t_i) held over each step [t_i, t_i + h);
    returns the states and energies at t_0..t_n and the d_ext applied."""
    names = ("theta1", "theta2", "omega1", "omega2", "energy")
    rows, ds = [], []
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(**{k: getattr(p, k) for k in ("b1", "b2", "fc1", "fc2")},
                       theta1_0=x0[0], theta2_0=x0[1], omega1_0=x0[2], omega2_0=x0[3],
                       solver_step=0.25e-3)
        fmu.set(tau1=tau[0], tau2=tau[1])
        rows.append(fmu.get(*names))
        for i in range(steps):
            d = d_of_t(i * h)
            fmu.set(d_ext1=d[0], d_ext2=d[1])
            fmu.do_step(i * h, h)
            rows.append(fmu.get(*names))
            ds.append(d)
    return np.array(rows), np.array(ds)


SOURCES = {
    "constant": lambda t: (0.7, -0.3),
    "sinusoidal": lambda t: (1.5 * math.sin(2 * math.pi * 1.3 * t), 0.4 * math.cos(2 * math.pi * 0.7 * t)),
}


@pytest.mark.fmu
@pytest.mark.parametrize("kind", SOURCES)
def test_co_simulation_with_d_ext_matches_the_python_reference(kind):
    p = PlantParams()
    rows, ds = _co_simulate(p, SOURCES[kind], steps=500, tau=(0.2, -0.1))
    x = np.array([0.8, -0.5, 0.0, 1.0])
    worst = 0.0
    for i, d in enumerate(ds):
        for _ in range(4):  # h = 1 ms in RK4 steps of 0.25 ms
            x = ref.rk4_step(x, (0.2, -0.1), 0.25e-3, p, d)
        worst = max(worst, float(np.abs(rows[i + 1, :4] - x).max()))
    assert worst < 1e-12, worst
    assert np.ptp(rows[:, 0]) > 0.1


@pytest.mark.fmu
@pytest.mark.parametrize("kind", SOURCES)
def test_energy_changes_by_the_work_of_d_ext(kind):
    """No friction, no tau: E(t_n) - E(t_0) = sum over steps of d_ext . (theta(t_i+1) - theta(t_i))
    (a torque held over a step does that work exactly); the change is large, the balance holds
    to RK4's accuracy."""
    p = PlantParams(b1=0.0, b2=0.0)
    rows, ds = _co_simulate(p, SOURCES[kind])
    work = np.cumsum(np.sum(ds * np.diff(rows[:, :2], axis=0), axis=1))
    change = rows[1:, 4] - rows[0, 4]
    scale = np.abs(change).max()
    assert scale > 0.5  # d_ext did change the energy a lot
    assert np.abs(change - work).max() < 1e-7 * max(scale, rows[0, 4]), np.abs(change - work).max()
    # and without d_ext the energy stays (the balance is not vacuous)
    still, _ = _co_simulate(p, lambda t: (0.0, 0.0))
    assert np.abs(still[:, 4] - still[0, 4]).max() < 1e-7 * still[0, 4]


# ---------------------------------------------------------------------------------------------
# Sources: files
# ---------------------------------------------------------------------------------------------
def test_a_file_is_read_and_interpolated_linearly(tmp_path):
    f = tmp_path / "d.csv"
    f.write_text("t,d1,d2\n0,0,1\n1,2,1\n# a comment\n3,-2,0\n")
    s = D.read_csv(f)
    got = s.at([0.0, 0.5, 1.0, 2.0, 2.5, 3.0])
    np.testing.assert_array_equal(got[:, 0], [0.0, 1.0, 2.0, 0.0, -1.0, -2.0])
    np.testing.assert_array_equal(got[:, 1], [1.0, 1.0, 1.0, 0.5, 0.25, 0.0])
    g = tmp_path / "one.csv"
    g.write_text("0, 1.5\n10, 2.5\n")   # no header, joint 1 only
    s = D.read_csv(g)
    np.testing.assert_array_equal(s.at([5.0]), [[2.0, 0.0]])
    s.check_covers(10.0)
    with pytest.raises(D.DisturbanceError, match="covers \\[0, 10\\] s, the run needs \\[0, 12\\]"):
        s.check_covers(12.0)
    with pytest.raises(D.DisturbanceError, match="the series covers"):
        s.at([10.5])


@pytest.mark.parametrize("text, fragment", [
    ("t,d1\n0,1\n0,2\n", "not strictly increasing: sample 1 \\(t = 0.0 s\\) after sample 0"),
    ("t,d1\n0,1\n2,2\n1,0\n", "not strictly increasing"),
    ("t,d1\n0,1\n1,nan\n", "d1 is not finite at sample 1"),
    ("t,d1\n0,1\n1,inf\n", "not finite"),
    ("t,d1\n0,1\n", "at least 2"),
    ("t,d1\n0,1\n1,2,3\n", "line 3: 3 fields; expected 2"),
    ("t,d1\n0,1\n1,x\n", "line 3: .* is not all numbers"),
    ("time,torque\n0,1\n1,2\n", "header .*expected t, d1"),
    ("", "no samples"),
])
def test_a_bad_file_is_refused_naming_the_problem(tmp_path, text, fragment):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(D.DisturbanceError, match=fragment):
        D.read_csv(f)


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(D.DisturbanceError, match="cannot be read"):
        D.read_csv(tmp_path / "nope.csv")


# ---------------------------------------------------------------------------------------------
# Sources: generated chaotic series
# ---------------------------------------------------------------------------------------------
def test_lorenz_stays_on_its_attractor_and_neighbouring_orbits_part():
    x = D.lorenz(20000, 0.005, (1.0, 1.0, 1.0))[2000:]   # 100 time units, transient cut
    assert np.abs(x[:, 0]).max() < 20.5 and np.abs(x[:, 1]).max() < 28.0
    assert x[:, 2].min() > 0.0 and x[:, 2].max() < 50.0
    assert x[:, 0].min() < -10 and x[:, 0].max() > 10       # both lobes are visited
    # largest Lyapunov exponent ~0.906: separation grows by e^(0.9 t) before it saturates
    a = D.lorenz(2000, 0.005, x[0])
    b = D.lorenz(2000, 0.005, x[0] + np.array([1e-9, 0.0, 0.0]))
    sep = np.linalg.norm(a - b, axis=1)
    rate = math.log(sep[-1] / sep[0]) / 10.0
    assert 0.5 < rate < 1.4, rate


def test_mackey_glass_has_its_range_mean_and_period():
    x = D.mackey_glass(60000, 0.1)[10000:]             # 5000 time units after 1000 of transient
    assert 0.2 < x.min() and x.max() < 1.45
    assert 0.85 < x.mean() < 0.95
    f = np.fft.rfftfreq(len(x), 0.1)
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    period = 1.0 / f[1 + np.argmax(power[1:])]
    assert 45 < period < 55, period
    # chaotic at tau = 17, periodic at tau = 6 (std of the peaks)
    peaks = x[1:-1][(x[1:-1] > x[:-2]) & (x[1:-1] > x[2:])]
    assert np.std(peaks) > 0.05
    y = D.mackey_glass(20000, 0.1, tau=6.0)[10000:]
    ypeaks = y[1:-1][(y[1:-1] > y[:-2]) & (y[1:-1] > y[2:])]
    assert np.std(ypeaks) < 1e-3


def test_rossler_turns_about_every_six_time_units():
    x = D.rossler(60000, 0.01)[20000:, 0]
    assert np.abs(x).max() < 13
    f = np.fft.rfftfreq(len(x), 0.01)
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    assert 5.5 < 1.0 / f[1 + np.argmax(power[1:])] < 6.5


@pytest.mark.parametrize("kind, time_scale", [("lorenz", 1.0), ("mackey-glass", 0.02), ("rossler", 0.2)])
def test_a_generated_series_has_its_rms_time_scale_joint_and_seed(kind, time_scale):
    s = D.chaotic_series(kind, t_end=20.0, rms=0.8, time_scale=time_scale, seed=3, joint=2)
    s.check_covers(20.0)
    assert s.t[0] == 0.0 and s.t[-1] >= 20.0
    step, transient, calibration, make = D.GENERATORS[kind]
    assert s.t[1] == pytest.approx(step * time_scale)
    assert np.all(s.d[:, 0] == 0.0)
    # scaled on the attractor (the calibration span after the transient), not on the run
    x = make(int(round((transient + calibration) / step)), step, np.random.default_rng(3))
    n_skip, n_cal = int(round(transient / step)), int(round(calibration / step))
    cal = x[n_skip:n_skip + n_cal]
    np.testing.assert_allclose(s.d[:, 1], (cal[:len(s.t)] - cal.mean()) * 0.8 / cal.std(),
                               rtol=1e-12, atol=1e-12)
    assert 0.3 < s.rms()[1] < 1.6
    # the series does not depend on t_end: a shorter one is the start of a longer one
    longer = D.chaotic_series(kind, t_end=35.0, rms=0.8, time_scale=time_scale, seed=3, joint=2)
    np.testing.assert_array_equal(longer.d[:len(s.t)], s.d)
    again = D.chaotic_series(kind, t_end=20.0, rms=0.8, time_scale=time_scale, seed=3, joint=2)
    assert again is s                                              # cached
    other = D.chaotic_series(kind, t_end=20.0, rms=0.8, time_scale=time_scale, seed=4, joint=2)
    assert np.abs(other.d[:, 1] - s.d[:, 1]).max() > 0.1           # another seed, another orbit
    slow = D.chaotic_series(kind, t_end=20.0, rms=0.8, time_scale=2 * time_scale, seed=3, joint=2)
    # twice the time scale: the same orbit at half the speed (sample i at twice the time; the
    # values an affine map of each other: shifted and scaled over a shorter span)
    m = len(slow.t)
    np.testing.assert_allclose(slow.t, 2 * s.t[:m], rtol=1e-12)
    assert np.corrcoef(slow.d[:, 1], s.d[:m, 1])[0, 1] > 1 - 1e-12
    with pytest.raises(ValueError):
        s.d[0, 0] = 1.0                                            # the cached arrays are read-only


def test_generated_series_refuse_bad_arguments():
    with pytest.raises(D.DisturbanceError, match="kind 'henon'"):
        D.chaotic_series("henon", t_end=1.0)
    with pytest.raises(D.DisturbanceError, match="time_scale = 0.0"):
        D.chaotic_series("lorenz", t_end=1.0, time_scale=0.0)
    with pytest.raises(D.DisturbanceError, match="joint = 3"):
        D.chaotic_series("lorenz", t_end=1.0, joint=3)
    with pytest.raises(D.DisturbanceError, match="tau / dt"):
        D.mackey_glass(10, 0.3)
