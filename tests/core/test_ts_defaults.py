"""A new sample time at the defaults: the default embedding delay (0.08 s) and Theiler window
(0.1 s) are rounded to whole samples of any Ts (dobcore.params.default_samples), so Ts = 15 ms
and every Ts from 1 to 50 ms run at the defaults; a value set away from the default that is not
a whole multiple of Ts is still refused; at Ts = 10 ms nothing changes (8 and 10 samples; the
paper records stay bit-identical, checked with cmp against the baselines)."""
from __future__ import annotations

from fractions import Fraction

import pytest

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams, ControllerParams

SAMPLE_TIMES = [0.001, 0.0015, 0.002, 0.003, 0.007, 0.01, 0.015, 0.02, 0.025, 0.033, 0.045, 0.05]


def _nearest(seconds: float, Ts: float) -> int:
    """round(seconds / Ts) in exact rational arithmetic, halves to even (as Python's round)."""
    return round(Fraction(seconds) / Fraction(Ts))


@pytest.mark.parametrize("Ts", SAMPLE_TIMES)
def test_every_sample_time_from_1_to_50_ms_runs_at_the_defaults(Ts):
    p = ControllerParams(Ts=Ts).validate()
    n = p.attractor.run_numbers(Ts)
    assert n.lag == max(1, _nearest(0.08, Ts)) and n.theiler == _nearest(0.1, Ts)
    assert abs(n.theiler * Ts - 0.1) <= Ts / 2 and abs(n.lag * Ts - 0.08) <= Ts / 2


def test_the_design_setting_is_unchanged():
    n = ControllerParams().validate().attractor.run_numbers(0.01)
    assert (n.lag, n.theiler) == (8, 10)


@pytest.mark.parametrize("field,value", [("theiler", 0.11), ("tau", 0.07)])
def test_an_explicit_value_that_is_not_a_multiple_is_still_refused(field, value):
    p = ControllerParams(Ts=0.015, attractor=AttractorParams(**{field: value}))
    with pytest.raises(ParameterError, match=f"{field} = {value} is not allowed: a whole multiple of Ts = 0.015 s"):
        p.validate()
    ok = ControllerParams(Ts=0.015, attractor=AttractorParams(**{field: 0.105})).validate()  # a multiple: accepted
    assert ok.attractor.theiler_samples(0.015) == (7 if field == "theiler" else _nearest(0.1, 0.015))


def test_ts_15_ms_through_both_fmus(dist, tmp_path):
    """The paper scenario at Ts = 15 ms, estimate and attractor, 30 s: both controller FMUs
    initialise at the defaults and give the same records."""
    import os

    import numpy as np

    from harness.engine.connections import CONTROLLER, PLANT
    from harness.engine.master import CosimSession
    from harness.scenario.scenarios import load_scenario
    os.symlink(dist / PLANT.fmu, tmp_path / PLANT.fmu)
    os.symlink(dist / "AttractorDOB-native.fmu", tmp_path / CONTROLLER.fmu)
    specs = [s for s in load_scenario("paper").runs() if s.mode in ("estimate", "attractor")]
    with CosimSession(dist) as py, CosimSession(tmp_path) as nat:
        for spec in specs:
            spec = spec.replace(controller={**spec.controller, "Ts": 0.015}, t_end=30.0)
            a, b = py.run_spec(spec), nat.run_spec(spec)
            assert a.error is None and b.error is None, (a.error, b.error)
            assert len(a.data["time"]) == 2000
            for col in a.data:
                assert np.array_equal(a.data[col], b.data[col], equal_nan=True), col
            if spec.mode == "attractor":
                assert a.data["predictor_ready"][-1] == 1.0
