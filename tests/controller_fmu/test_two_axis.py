"""Two actuated axes (dobcore.two_axis): the stable range of the DOB cutoff g, computed from the
linearised sampled loop, checked against an independent linearisation (the paper plant's own
inertia matrix, gravity and friction, scipy's matrix exponential, numpy's eigenvalues), against
closed-loop runs just inside and just outside it, and refused by both controller FMUs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dobcore.params import ControllerParams
from dobcore.two_axis import COS_GRID, check_two_axis, cutoff_limit, loop_matrix, spectral_radius
from dobcore.errors import ParameterError

PAPER = ControllerParams(actuated2=True)


def _independent_radius(g, Ts, theta2, kp=225.0, kd=30.0):
    """Spectral radius of the sampled loop linearised about theta1 = 0 (hanging), theta2, at rest,
    built from the plant model itself: its inertia matrix, the gravity stiffness by central
    differences, viscous friction, exact ZOH by scipy.linalg.expm."""
    from scipy.linalg import expm

    from plant_model.reference import PlantParams, _bias, mass_matrix
    plant = PlantParams(Jm1=0.5, b1=0.01, b2=0.1)
    M = mass_matrix(theta2, plant)
    x0 = np.array([0.0, theta2, 0.0, 0.0])
    K = np.zeros((2, 4))
    for j in range(4):
        h = np.zeros(4)
        h[j] = 1e-6
        K[:, j] = (_bias(x0 + h, plant) - _bias(x0 - h, plant)) / 2e-6
    Mi = np.linalg.inv(M)
    Ac = np.zeros((4, 4))
    Ac[:2, 2:] = np.eye(2)
    Ac[2:, :] = -Mi @ K
    Bc = np.vstack([np.zeros((2, 2)), Mi])
    E = expm(np.block([[Ac, Bc], [np.zeros((2, 6))]]) * Ts)
    Ad, Bd = E[:4, :4], E[:4, 4:]
    Jn = np.diag([1.25 + 0.5 * math.cos(theta2), 0.25])
    p = math.exp(-g * Ts)
    # z = theta(2), omega(2), omega(k-1)(2), d_hat(k-1)(2), u(k-1)(2)
    D = np.zeros((2, 10))
    D[:, 6:8] = p * np.eye(2)
    D[:, 8:10] = (1 - p) * np.eye(2)
    D[:, 2:4] = -(1 - p) * Jn / Ts
    D[:, 4:6] = (1 - p) * Jn / Ts
    U = D.copy()
    U[:, 0:2] -= kp * Jn
    U[:, 2:4] -= kd * Jn
    F = np.zeros((10, 10))
    F[:4, :4] = Ad
    F[:4] += Bd @ U
    F[4:6, 2:4] = np.eye(2)
    F[6:8] = D
    F[8:10] = U
    return np.max(np.abs(np.linalg.eigvals(F)))


def test_repeated_squaring_gives_numpys_spectral_radius():
    for g in (10.0, 25.0, 100.0):
        for c in COS_GRID:
            F = loop_matrix(PAPER, g, c)
            assert spectral_radius(F) == pytest.approx(np.max(np.abs(np.linalg.eigvals(np.array(F)))), rel=1e-9)


@pytest.mark.parametrize("Ts", [0.005, 0.01])
def test_the_bound_agrees_with_the_plants_own_linearisation(Ts):
    g_max, c = cutoff_limit(PAPER if Ts == 0.01 else ControllerParams(actuated2=True, Ts=Ts))
    assert c == 1.0  # theta2 = 0: the largest coupling
    # the independent loop (gravity, friction) changes sign of log(rho) - 0 within 0.5 % of g_max
    assert _independent_radius(0.995 * g_max, Ts, 0.0) < 1.0 < _independent_radius(1.005 * g_max, Ts, 0.0)


def _saturation(g, t_end=20.0):
    from harness.engine.reference import run_reference_loop
    from plant_model.reference import PlantParams
    r = run_reference_loop(ControllerParams(actuated2=True, dob_cutoff=g, predictor="estimate"),
                           PlantParams(Jm1=0.5, b1=0.01, b2=0.1), t_end=t_end)
    late = r["time"] >= 10.0
    tau = np.abs(np.vstack([r["tau1"][late], r["tau2"][late]]))
    return float(np.mean(tau >= 30.0 - 1e-9))


def test_closed_loop_runs_just_inside_and_just_outside_the_bound():
    """The paper scenario with both axes actuated (the spec controller on the RK4 plant): at 0.96
    g_max no torque saturates; at 1.04 g_max a sample-rate oscillation grows until it does
    (measured: 26 % of the samples from 10 s on; 83 % at the default g = 100)."""
    g_max, _ = cutoff_limit(PAPER)
    assert _saturation(0.96 * g_max) == 0.0
    assert _saturation(1.04 * g_max) > 0.1


def test_refusal_names_g_ts_the_inertias_and_the_range():
    with pytest.raises(ParameterError) as err:
        check_two_axis(PAPER)
    msg = str(err.value)
    for part in ("dob_cutoff = 100.0", "< 25.02 rad/s", "Ts = 0.01 s", "Jn1 = 1.25 + 0.5 cos theta2",
                 "Jn2 = 0.25 + 0 cos theta2"):
        assert part in msg, msg
    check_two_axis(ControllerParams(actuated2=True, dob_cutoff=24.0))  # inside: accepted
    check_two_axis(ControllerParams())  # one axis: nothing to check
    with pytest.raises(ParameterError, match="none: no cutoff is stable"):
        check_two_axis(ControllerParams(actuated2=True, Ts=0.02))


@pytest.mark.parametrize("fmu", ["AttractorDOB.fmu", "AttractorDOB-native.fmu"])
def test_both_fmus_refuse_at_initialisation_and_stay_usable(dist, tmp_path, fmu):
    from fmpy import extract, read_model_description
    from fmpy import fmi2
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException

    md = read_model_description(str(dist / fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    cb = fmi2.fmi2CallbackFunctions()
    cb.logger = fmi2.fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append(msg.decode()))
    cb.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
    cb.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(dist / fmu), str(tmp_path / "u")), instanceName="c",
                  modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate(callbacks=cb)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setBoolean([vr["actuated2"]], [True])
    with pytest.raises(FMICallException) as exc:
        s.exitInitializationMode()
    assert exc.value.status == fmi2.fmi2Error
    assert any("dob_cutoff = 100.0 is not allowed: < 25.02 rad/s with both axes actuated" in m for m in messages)
    s.setReal([vr["dob_cutoff"]], [24.0])  # inside the range: the same instance initialises and runs
    s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    s.terminate()
    s.freeInstance()
