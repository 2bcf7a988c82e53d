"""The slave's own get_real / set_real (fast paths for the per-step exchange) against
pythonfmu's generic implementation, on the slave object itself (no FMU build needed)."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest
from pythonfmu import Fmi2Slave

from dobcore.fmu.variables import value_reference

SCRIPT = Path(__file__).resolve().parents[2] / "fmu_src" / "attractor_dob_fmu.py"


@pytest.fixture()
def slave():
    spec = importlib.util.spec_from_file_location("attractor_dob_fmu_under_test", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s = mod.AttractorDOB(instance_name="fast-path-test")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.error_status == 0
    return s


def _real_vrs(s):
    from pythonfmu import Real
    return [vr for vr, var in s.vars.items() if isinstance(var, Real)]


def test_get_real_equals_pythonfmus_for_every_real(slave):
    for k in range(3):
        Fmi2Slave.set_real(slave, [value_reference("theta1"), value_reference("omega1")], [0.1 * k, -0.2])
        assert slave.do_step(k * 0.01, 0.01)
    vrs = _real_vrs(slave)
    ours, theirs = slave.get_real(vrs), Fmi2Slave.get_real(slave, vrs)
    assert ours == theirs and all(math.isfinite(v) for v in ours)
    assert slave.get_real(vrs[::-1]) == theirs[::-1]


def test_set_real_of_inputs_equals_pythonfmus(slave):
    names = ["theta1", "theta2", "omega1", "omega2"]
    vrs = [value_reference(n) for n in names]
    slave.set_real(vrs, [0.1, 0.2, 0.3, 0.4])
    assert [getattr(slave, n) for n in names] == [0.1, 0.2, 0.3, 0.4]


def test_a_parameter_set_after_initialisation_is_still_refused(slave):
    """A set that touches a parameter after initialisation is refused whole: nothing is stored."""
    vrs = [value_reference("theta1"), value_reference("Ts")]
    slave.set_real(vrs, [0.5, 0.02])
    assert slave.error_status == 1 and slave.Ts == 0.01 and slave.theta1 == 0.0
    assert any("Ts" in m.msg and "after initialisation" in m.msg for m in slave.log_queue)


def test_a_wrong_type_is_an_error_never_an_exception(slave):
    """pythonfmu turns an exception into fmi2Fatal and destroys its instance: the slave logs instead."""
    assert slave.get_real([value_reference("predictor_ready")]) == [0.0]
    assert slave.error_status == 1
    assert any("not a Real variable" in m.msg for m in slave.log_queue)
    slave.set_real([value_reference("theta1")], [float("nan")])
    assert slave.error_status == 1 and slave.theta1 == 0.0
    assert slave.do_step(0.0, float("nan")) is False and slave.error_status == 1
