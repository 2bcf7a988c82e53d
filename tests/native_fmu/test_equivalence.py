"""Faithful: the closed loop with AttractorDOB-native.fmu equals the loop with AttractorDOB.fmu, bit for bit.

Both controllers run the same kernel source with the same configuration, so every record of the harness engine
(:class:`harness.engine.master.CosimSession`: theta, omega, torques, estimates, fed-back values, predictor_ready, d_true)
must be identical, for every predictor mode, on the ``paper`` and ``friction`` scenarios and the 20 ms variant of
``ts-sweep``, over 60 s. The native FMU runs in the same engine by standing in a dist folder under the
controller's file name (the engine finds the model identifier in the modelDescription). A state serialized by
one FMU restores in the other, and after the same inputs the two FMUs' serialized states are the same bytes.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from harness.engine.connections import CONTROLLER, PLANT

MODES = ("none", "estimate", "linear", "attractor", "attractor_literal")
T_END = 60.0


@pytest.fixture(scope="module")
def native_dist(dist, tmp_path_factory):
    """A dist folder whose controller is the native FMU (and the same plant)."""
    d = tmp_path_factory.mktemp("native_dist")
    os.symlink(dist / PLANT.fmu, d / PLANT.fmu)
    os.symlink(dist / "AttractorDOB-native.fmu", d / CONTROLLER.fmu)
    return d


@pytest.fixture(scope="module")
def sessions(dist, native_dist):
    from harness.engine.master import CosimSession
    with CosimSession(dist) as py, CosimSession(native_dist) as nat:
        assert nat.controller.md.coSimulation.modelIdentifier == "AttractorDOB_native"
        yield py, nat


def _specs():
    from harness.scenario.scenarios import load_scenario

    out = []
    for name, label in (("paper", ""), ("friction", ""), ("ts-sweep", "Ts=20ms")):
        sc = load_scenario(name)
        specs = {s.mode: s for s in sc.runs() if s.label == label}
        base = next(iter(specs.values()))
        for mode in MODES:
            spec = specs.get(mode) or base.replace(controller={**base.controller, "predictor": mode}, mode=mode)
            out.append(pytest.param(spec.replace(t_end=T_END), id=f"{name}{'-' + label if label else ''}-{mode}"))
    return out


@pytest.mark.parametrize("spec", _specs())
def test_closed_loop_bit_for_bit(sessions, spec):
    py, nat = sessions
    a, b = py.run_spec(spec), nat.run_spec(spec)
    assert a.error is None and b.error is None, (a.error, b.error)
    assert list(a.data) == list(b.data)
    n = int(round(T_END / spec.Ts))
    assert len(a.data["time"]) >= n - 1
    for col in a.data:
        assert np.array_equal(a.data[col], b.data[col], equal_nan=True), \
            f"{col}: max difference {np.nanmax(np.abs(a.data[col] - b.data[col])):.3g}"
    assert np.ptp(a.data["theta1"]) > 0.1  # the loop tracked the reference


def test_jacobi_with_output_delay_bit_for_bit(sessions):
    """The Jacobi master at h = Ts with output_delay = 1 (the kernel's two-step fit)."""
    from harness.scenario.scenarios import load_scenario
    spec = next(s for s in load_scenario("paper").runs() if s.mode == "attractor")
    spec = spec.replace(master="jacobi", controller={**spec.controller, "output_delay": 1}, t_end=30.0)
    py, nat = sessions
    a, b = py.run_spec(spec), nat.run_spec(spec)
    for col in a.data:
        assert np.array_equal(a.data[col], b.data[col], equal_nan=True), col


# ------------------------------------------------------------------------------------------- states

def _open(path, tmp, name):
    md = read_model_description(str(path))
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp / name)), instanceName=name,
                  modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, {v.name: v.valueReference for v in md.modelVariables}


def _drive(s, vr, k0, k1, Ts=0.01):
    """Samples k0..k1-1 of a synthetic measured swing (no plant: the same inputs for every FMU); the outputs."""
    out = []
    names = ["theta1", "theta2", "omega1", "omega2"]
    for k in range(k0, k1):
        t = k * Ts
        x = [0.3 * math.sin(4.4 * t) + 0.05 * math.sin(17 * t), 0.2 * math.cos(3.1 * t),
             1.32 * math.cos(4.4 * t), -0.62 * math.sin(3.1 * t)]
        s.setReal([vr[n] for n in names], x)
        s.doStep(t, Ts)
        out.append(s.getReal([vr[n] for n in ("tau1", "d_est1", "d_fb1", "ref1")]))
    return np.array(out)


@pytest.mark.parametrize("direction", ["python->native", "native->python"])
def test_state_of_one_restores_in_the_other(dist, tmp_path, direction):
    paths = {"python": dist / CONTROLLER.fmu, "native": dist / "AttractorDOB-native.fmu"}
    src, dst = direction.split("->")
    a, va = _open(paths[src], tmp_path, "a")
    b, vb = _open(paths[dst], tmp_path, "b")
    _drive(a, va, 0, 400)  # past min_library: the attractor predictor is on
    blob = a.serializeFMUstate(a.getFMUstate())
    b.setFMUstate(b.deSerializeFMUstate(blob))
    assert b.getBoolean([vb["predictor_ready"]]) == [True]
    ya, yb = _drive(a, va, 400, 700), _drive(b, vb, 400, 700)
    assert np.array_equal(ya, yb)
    # after the same inputs the two FMUs hold the same state: the same bytes
    assert b.serializeFMUstate(b.getFMUstate()) == a.serializeFMUstate(a.getFMUstate())
    for s in (a, b):
        s.terminate()
        s.freeInstance()
