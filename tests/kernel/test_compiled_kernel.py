"""The compiled kernel (dobcore._ckernel via dobcore.kernel.compiled, the fast implementation)
against the specification (dobcore.controller.Controller on dobcore.predictors, plain numpy).

Tolerances, per quantity (over 3000 samples of a quasi-periodic measurement, both axes):

- observer (d_est), PD torque (tau), references (ref), the none/estimate/linear predictors and
  the evidence blend's arithmetic: bit-identical where the predictor is scalar
  (:func:`test_scalar_paths_are_bit_identical`, output_delay 0, 1 and auto, the detector's
  decisions with it); the references stay
  bit-identical with the attractor predictor too.
- the attractor predictor's local fits (d_fb, and through the loop tau and d_est): the spec
  sums, centres and solves with numpy (centroid first, np.linalg.solve / lstsq), the kernel
  about the first neighbour with closed forms, Cholesky and a Jacobi SVD, so they agree to
  rounding: :data:`FIT_RTOL` of the signal's largest value. Measured worst over
  :data:`CONFIGS`: 1.0e-12 (attractor_literal), 7.7e-13 (shrink_to zero, gate off),
  <= 1.3e-13 else.
  The neighbour decisions (tracking, re-seeds, gate) are the same in both: a different
  decision would show as a difference of the size of the signal.
- ``rate_source = angle | angle_lead`` (the observer forms the rate from the angle): the scalar paths are
  bit-identical as with the measured rate, the attractor within :data:`FIT_RTOL`; the state
  image's angle block restores bit for bit and is refused by a kernel of the other rate source.
- q = 1 is the exception: its slope through near-equal neighbour values amplifies rounding
  through the loop (:func:`test_q1_agrees_until_rounding_is_amplified`).
"""
from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from dobcore.kernel.compiled import EXCHANGE_SIZE, CompiledController, kernel_available
from dobcore.controller import Controller
from dobcore.fmu.runtime import make_controller
from dobcore.errors import InputError, ParameterError
from dobcore.params import AttractorParams, ControllerParams

pytestmark = pytest.mark.skipif(not kernel_available(), reason="kernel not built (attractor-dob build)")

TS = 0.01


def measurements(n: int):
    """A quasi-periodic measurement that fills the library and keeps the predictor busy."""
    t = np.arange(n) * TS
    th1 = 0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.01 * np.sin(2 * np.pi * 3.1 * t)
    th2 = np.sin(2 * np.pi * 0.45 * t) + 0.5 * np.sin(2 * np.pi * 1.3 * t)
    return np.column_stack([th1, th2, np.gradient(th1, TS), np.gradient(th2, TS)])


def both(params: ControllerParams, n: int = 3000):
    a, b = Controller(params), CompiledController(params)
    out_a, out_b = [], []
    for row in measurements(n).tolist():
        out_a.append(dataclasses.astuple(a.sample(*row)))
        out_b.append(dataclasses.astuple(b.sample(*row)))
    return np.array(out_a, float), np.array(out_b, float), a, b


#: the attractor fits agree to this fraction of the signal's largest value (measured 1e-12 worst)
FIT_RTOL = 1e-10

#: configurations of the spec-kernel comparison: (attractor overrides, output_delay, predictor)
CONFIGS = [({}, 0, "attractor"), ({"search": "exact"}, 0, "attractor"),
           ({"solver": "lstsq"}, 0, "attractor"), ({"q": 2, "N": 6}, 0, "attractor"),
           ({"q": 5}, 0, "attractor"), ({"q": 4, "N": 30, "tau": 0.05}, 0, "attractor"),
           ({"expansion": "nearest"}, 0, "attractor"),
           ({"gate": 0.0, "shrink_to": "zero"}, 0, "attractor"),
           ({"ridge": 0.0, "solver": "lstsq"}, 0, "attractor"), ({"blend_time": 0.0}, 0, "attractor"),
           ({"library_size": 300, "min_library": 50}, 0, "attractor"),  # the kernel compacts often
           ({}, 1, "attractor"), ({"q": 5, "solver": "lstsq"}, 1, "attractor"),
           ({"search": "exact", "blend_time": 0.0}, 1, "attractor"),
           ({"shrink_to": "zero", "gate": 0.0}, 1, "attractor"), ({}, 0, "attractor_literal"),
           ({"rate_source": "angle"}, 0, "attractor"), ({"rate_source": "angle"}, 1, "attractor"),
           ({"rate_source": "angle_lead"}, 0, "attractor"), ({"rate_source": "angle_lead"}, 1, "attractor"),
           # output_delay = auto (-1): both hypotheses' observers, the detector and its switches
           ({}, -1, "attractor"), ({"search": "exact", "blend_time": 0.0}, -1, "attractor"),
           ({}, -1, "attractor_literal")]


def config_id(config):
    extra, delay, kind = config
    parts = [f"{k}={v}" for k, v in extra.items()] + [f"delay={delay}"] * (delay != 0)
    return ",".join([kind] * (kind != "attractor") + parts) or "default"


@pytest.mark.parametrize("kind", ["none", "estimate", "linear"])
@pytest.mark.parametrize("ref_source", ["internal", "input"])
@pytest.mark.parametrize("delay", [0, 1, -1])
@pytest.mark.parametrize("rate_source", ["input", "angle", "angle_lead"])
def test_scalar_paths_are_bit_identical(kind, ref_source, delay, rate_source):
    p = ControllerParams(predictor=kind, ref_source=ref_source, actuated2=True, kp2=100.0,
                         output_delay=delay, rate_source=rate_source)
    if delay == -1 and rate_source != "input":  # auto reads the measured rate: 0 with the rate from the angle
        assert p.validate().output_delay == 0
    a, b, *_ = both(p, 1500)
    assert np.array_equal(a, b)
    assert np.abs(a[:, 0]).max() > 0.1  # torques were computed, not all clipped or zero


@pytest.mark.parametrize("config", CONFIGS, ids=config_id)
def test_spec_and_kernel_agree_to_the_stated_tolerance(config):
    extra, delay, kind = config
    extra = dict(extra)
    rate_source = extra.pop("rate_source", "input")
    p = ControllerParams(predictor=kind, actuated2=True, output_delay=delay, rate_source=rate_source,
                         attractor=dataclasses.replace(AttractorParams(), **extra))
    a, b, ca, cb = both(p)
    assert ca.predictor_ready and cb.predictor_ready  # the predictor was on
    np.testing.assert_array_equal(a[:, 6:], b[:, 6:])  # references and ready: bit-identical
    for col, name in enumerate(("tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2")):
        scale = np.abs(a[:, col]).max()
        assert scale > 0.1, name
        assert np.max(np.abs(a[:, col] - b[:, col])) <= FIT_RTOL * scale, name
    # the predictor's own output differs from the plain estimate: the comparison covers it
    assert np.max(np.abs(a[:, 4] - a[:, 2])) > 1e-3 * np.abs(a[:, 4]).max()


def test_q1_agrees_until_rounding_is_amplified():
    """q = 1 fits a slope through near-equal neighbour values; fed back through u(k-1) into the
    observer, a rounding difference grows (measured: first departure above 1e-9 near sample
    270, 60 samples after the predictor switched on). Up to there the two agree."""
    p = ControllerParams(attractor=AttractorParams(q=1, N=4))
    a, b, ca, cb = both(p, 260)
    assert ca.predictor_ready and cb.predictor_ready
    assert np.max(np.abs(a - b)) <= 1e-9 * np.abs(a[:, 4]).max()


@pytest.mark.parametrize("predictor", ["attractor", "estimate"])
def test_closed_loop_reference_runs_agree(predictor):
    from harness.engine.reference import run_reference_loop

    a = run_reference_loop(ControllerParams(predictor=predictor, backend="python"), t_end=20.0)
    b = run_reference_loop(ControllerParams(predictor=predictor, backend="compiled"), t_end=20.0)
    assert np.max(np.abs(a["theta1"] - b["theta1"])) < 1e-12
    assert np.max(np.abs(a["tau1"] - b["tau1"])) < 1e-9


def test_run_on_a_buffer_equals_repeated_samples():
    p = ControllerParams()
    a, b = CompiledController(p), CompiledController(p)
    buf = np.zeros(EXCHANGE_SIZE)
    for k, row in enumerate(measurements(600).tolist()):
        buf[:4] = row
        n = 1 + k % 3
        assert a.run(buf, n) == n
        for _ in range(n):
            last = dataclasses.astuple(b.sample(*row))
        assert list(buf[6:]) == [float(v) for v in last]
    assert a.k == b.k


@pytest.mark.parametrize("rate_source", ["input", "angle", "angle_lead"])
def test_pickled_state_continues_bit_for_bit_and_refuses_other_parameters(rate_source):
    rows = measurements(2500).tolist()
    c = CompiledController(ControllerParams(rate_source=rate_source))
    for row in rows[:1500]:
        c.sample(*row)
    copy = pickle.loads(pickle.dumps(c))
    assert copy.k == c.k and copy.library_count(0) == c.library_count(0)
    for row in rows[1500:]:
        assert c.sample(*row) == copy.sample(*row)
    other = CompiledController(ControllerParams(attractor=AttractorParams(library_size=4000)))
    with pytest.raises(ValueError, match="other parameters"):
        other._kernel.set_state(c._kernel.state())
    flipped = CompiledController(ControllerParams(rate_source="angle" if rate_source == "input" else "input"))
    with pytest.raises(ValueError, match="other parameters"):  # the angle block is part of the image
        flipped._kernel.set_state(c._kernel.state())


@pytest.mark.parametrize("index,name", [(0, "theta1"), (3, "omega2"), (4, "theta1_ref")])
def test_non_finite_input_is_an_input_error_and_changes_nothing(index, name):
    rows = measurements(400).tolist()
    c, ref = CompiledController(ControllerParams()), CompiledController(ControllerParams())
    for row in rows[:300]:
        c.sample(*row)
        ref.sample(*row)
    bad = rows[300] + [0.0, 0.0]
    bad[index] = math.nan
    with pytest.raises(InputError, match=f"input {name} = nan is not allowed: a finite number \\(sample 300"):
        c.sample(*bad)
    buf = np.zeros(EXCHANGE_SIZE)
    buf[:6] = bad
    with pytest.raises(InputError, match=name):
        c.run(buf, 2)
    assert c.k == 300
    assert c.sample(*rows[300]) == ref.sample(*rows[300])


def test_kernel_limits_and_backend_choice():
    with pytest.raises(ParameterError, match="q = 40"):
        CompiledController(ControllerParams(attractor=AttractorParams(q=40, N=41, library_size=5000)))
    assert isinstance(make_controller(ControllerParams(backend="python")), Controller)
    assert isinstance(make_controller(ControllerParams()), CompiledController)
    with pytest.raises(ParameterError, match="backend = 'fortran' is not allowed"):
        make_controller(ControllerParams(backend="fortran"))


def test_a_missing_kernel_is_a_parameter_error_that_names_the_way_out(monkeypatch):
    """What the FMU reports at fmi2ExitInitializationMode when its kernel does not import (e.g.
    another Python version than the one it was built with)."""
    import dobcore.kernel.compiled as compiled

    monkeypatch.setattr(compiled, "_ckernel", None)
    monkeypatch.setattr(compiled, "_IMPORT_ERROR", "No module named 'dobcore._ckernel'")
    with pytest.raises(ParameterError) as e:
        make_controller(ControllerParams())
    msg = str(e.value)
    assert "backend = 'compiled'" in msg and "No module named" in msg
    assert "attractor-dob build" in msg and "backend = python" in msg
    assert isinstance(make_controller(ControllerParams(backend="python")), Controller)


def test_one_exchange_layout_for_both_controllers_and_the_fmu():
    from dobcore.kernel.compiled import _ckernel
    from dobcore.controller import ControllerOutput
    from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS
    from dobcore.fmu.variables import INPUTS, OUTPUTS

    assert [f.name for f in dataclasses.fields(ControllerOutput)] == list(EXCHANGE_OUTPUTS)
    assert [v.name for v in INPUTS] == list(EXCHANGE_INPUTS)
    # output_delay_detected (Integer) is the one output outside the exchange: the FMUs read it from
    # the controller after each step
    assert [v.name for v in OUTPUTS] == list(EXCHANGE_OUTPUTS) + ["output_delay_detected"]
    assert (_ckernel.N_INPUTS, _ckernel.N_OUTPUTS) == (len(EXCHANGE_INPUTS), len(EXCHANGE_OUTPUTS))
