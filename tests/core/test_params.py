"""Every bad parameter raises a ParameterError naming the parameter, the value, the rule."""
from dataclasses import replace

import pytest

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams, ControllerParams, seconds_to_samples


def test_defaults_validate():
    p = ControllerParams().validate()
    assert p.attractor.lag_samples(p.Ts) == 8


def test_tau_in_samples_and_the_rounding_rule():
    assert seconds_to_samples("tau", 0.08, 0.01) == 8
    with pytest.raises(ParameterError, match=r"tau = 0\.083 .*whole multiple of Ts = 0\.01"):
        seconds_to_samples("tau", 0.083, 0.01)


@pytest.mark.parametrize("change, name", [
    (dict(Ts=0.0), "Ts"), (dict(Ts=-0.01), "Ts"), (dict(Ts=float("nan")), "Ts"),
    (dict(Jn1=0.0), "Jn1"), (dict(Jn2=-1.0), "Jn2"), (dict(Jn1=float("inf")), "Jn1"),
    (dict(Jn1_cos=2.0), "Jn1_cos"), (dict(dob_cutoff=0.0), "dob_cutoff"),
    (dict(kp1=-1.0), "kp1"), (dict(tau_max1=0.0), "tau_max1"),
    (dict(ref_source="file"), "ref_source"), (dict(predictor="kalman"), "predictor"),
    (dict(actuated2="yes"), "actuated2"), (dict(ref_amp1=float("nan")), "ref_amp1"),
])
def test_bad_controller_parameters(change, name):
    with pytest.raises(ParameterError) as exc:
        replace(ControllerParams(), **change).validate()
    assert exc.value.name == name
    assert name in str(exc.value) and "allowed" in str(exc.value)


@pytest.mark.parametrize("change, name", [
    (dict(q=0), "q"), (dict(q=2.5), "q"), (dict(N=3), "N"), (dict(tau=0.005), "tau"),
    (dict(tau=0.083), "tau"), (dict(tau=float("nan")), "tau"), (dict(library_size=20), "library_size"),
    (dict(ridge=-1e-3), "ridge"), (dict(gate=float("nan")), "gate"),
    (dict(expansion="farthest"), "expansion"), (dict(shrink_to="one"), "shrink_to"),
    (dict(search="kdtree"), "search"), (dict(solver="qr"), "solver"),
    (dict(min_library=5), "min_library"), (dict(min_library=10 ** 6), "min_library"),
    (dict(theiler=0.105), "theiler"), (dict(reseed_every=-1), "reseed_every"),
])
def test_bad_attractor_parameters(change, name):
    with pytest.raises(ParameterError) as exc:
        replace(AttractorParams(), **change).validate(0.01)
    assert exc.value.name == name
    assert repr(change[name]) in str(exc.value)


def test_library_must_hold_the_embedding_needs():
    # N + Theiler window + 1 = 16 + 10 + 1
    AttractorParams(library_size=27, min_library=16).validate(0.01)
    with pytest.raises(ParameterError, match="library_size = 26"):
        AttractorParams(library_size=26, min_library=16).validate(0.01)
