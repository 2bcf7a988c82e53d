"""FMU state of the plant: get/set bit for bit, serialization round trip, fmi2Reset."""
from __future__ import annotations

import numpy as np
import pytest

from support.plant_instance import PlantInstance

pytestmark = pytest.mark.fmu

OUT = ("theta1", "theta2", "omega1", "omega2", "alpha1", "alpha2", "energy")


def torque(k: int) -> tuple[float, float]:
    return 2.0 * np.sin(0.03 * k), 0.3 * np.cos(0.05 * k)


def run(fmu: PlantInstance, k0: int, k1: int, h: float = 0.01) -> np.ndarray:
    rows = []
    for k in range(k0, k1):
        tau1, tau2 = torque(k)
        fmu.set(tau1=tau1, tau2=tau2)
        fmu.do_step(k * h, h)
        rows.append(fmu.get(*OUT))
    return np.array(rows)


START = dict(theta1_0=0.8, theta2_0=-0.5, fc1=0.1, coulomb_width=0.2)


def test_get_and_set_fmu_state_replays_bit_for_bit():
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(**START)
        run(fmu, 0, 100)
        state = fmu.fmu.getFMUstate()
        first = run(fmu, 100, 200)
        fmu.fmu.setFMUstate(state)
        assert fmu.fmu.getRealStatus(2) == 1.0
        second = run(fmu, 100, 200)
        fmu.fmu.freeFMUstate(state)
    assert np.array_equal(first, second)  # bit for bit
    assert np.ptp(first[:, 0]) > 0.1


def test_serialized_state_survives_bytes_and_a_new_instance():
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(**START)
        run(fmu, 0, 100)
        state = fmu.fmu.getFMUstate()
        blob = bytes(fmu.fmu.serializeFMUstate(state))
        fmu.fmu.freeFMUstate(state)
        first = run(fmu, 100, 200)
    assert blob[:7] == b"DPENDv2"
    with PlantInstance("CoSimulation", instance_name="other") as fmu:
        fmu.initialize()  # defaults: everything must come from the blob
        restored = fmu.fmu.deSerializeFMUstate(blob)
        fmu.fmu.setFMUstate(restored)
        fmu.fmu.freeFMUstate(restored)
        assert fmu.get("fc1", "theta1_0") == [0.1, 0.8]
        second = run(fmu, 100, 200)
    assert np.array_equal(first, second)


def test_model_exchange_state_round_trip():
    with PlantInstance("ModelExchange") as fmu:
        fmu.initialize(**START)
        fmu.enter_continuous_time_mode()
        fmu.set_states([0.1, 0.2, 0.3, 0.4])
        state = fmu.fmu.getFMUstate()
        before = fmu.derivatives()
        fmu.set_states([1.0, 1.0, 1.0, 1.0])
        assert fmu.derivatives() != before
        fmu.fmu.setFMUstate(state)
        assert fmu.derivatives() == before
        fmu.fmu.freeFMUstate(state)


def test_reset_restores_the_instantiated_state():
    with PlantInstance("CoSimulation") as fresh:
        fresh.initialize()
        reference = run(fresh, 0, 50)
    with PlantInstance("CoSimulation") as fmu:
        fmu.initialize(m1=3.0, theta1_0=1.0, solver_step=1e-3)
        run(fmu, 0, 50)
        fmu.fmu.terminate()
        fmu.fmu.reset()
        fmu.initialize()
        assert fmu.get("m1", "theta1_0", "solver_step") == [1.0, 0.0, 0.25e-3]
        again = run(fmu, 0, 50)
    assert np.array_equal(reference, again)
