"""The evidence blend (dobcore.predictors.EvidenceBlend): analytic facts of its weight and of
the value it feeds back, and its place in both controllers."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dobcore.controller import Controller
from dobcore.errors import ParameterError
from dobcore.params import AttractorParams, ControllerParams
from dobcore.predictors import EvidenceBlend

ALPHA = -math.expm1(-0.01 / 1.0)  # Ts = 10 ms, blend_time = 1 s


def feed_all(blend, d, p):
    return np.array([blend.feed(v, q) for v, q in zip(d.tolist(), p.tolist())])


def test_an_exact_prediction_earns_weight_one_and_is_fed_back():
    """d(k) = c k: the prediction d(k) + c is exact, its increment constant, so the regression
    of the realised increment on the applied one has slope 1 from the third sample on."""
    d = 0.25 * np.arange(200.0)
    out = feed_all(b := EvidenceBlend(ALPHA), d, d + 0.25)
    assert b.w == 1.0
    assert np.array_equal(out[3:], d[3:] + 0.25)


def test_no_evidence_feeds_the_estimate_back():
    b = EvidenceBlend(ALPHA)
    assert b.feed(2.0, 5.0) == 2.0  # first sample: weight 0


def test_a_useless_prediction_gets_weight_near_zero():
    """A prediction that adds independent noise to the estimate of a random walk: the realised
    increment is uncorrelated with the predicted one, so w -> 0 (about 1/sqrt(samples averaged))."""
    rng = np.random.default_rng(1)
    d = np.cumsum(rng.normal(size=5000))
    out = feed_all(b := EvidenceBlend(ALPHA), d, d + rng.normal(size=d.size))
    assert b.w < 0.1
    mse_blend = np.mean((d[1001:] - out[1000:-1]) ** 2)
    mse_estimate = np.mean((d[1001:] - d[1000:-1]) ** 2)
    assert mse_blend < 1.02 * mse_estimate


def test_a_nyquist_oscillation_of_the_prediction_is_never_applied():
    """The applied increment is the two-sample mean of the predicted one: an increment of
    +-A alternating every sample contributes exactly nothing after the first sample."""
    d = np.sin(0.05 * np.arange(300.0))
    osc = 3.0 * (-1.0) ** np.arange(300.0)
    b = EvidenceBlend(ALPHA)
    b.w = 1.0  # even with full trust
    b._started = False
    out = [b.feed(v, v + o) for v, o in zip(d.tolist(), osc.tolist())]
    assert all(o == v for o, v in zip(out[1:], d[1:].tolist()))


def test_the_weight_stays_within_zero_and_one():
    rng = np.random.default_rng(2)
    d = np.cumsum(rng.normal(size=2000))
    b = EvidenceBlend(0.2)
    ws = []
    for v, q in zip(d.tolist(), (d - 3.0 * np.r_[0.0, np.diff(d)]).tolist()):  # anti-correlated
        b.feed(v, q)
        ws.append(b.w)
    assert min(ws) == 0.0 and max(ws) <= 1.0


def test_blend_time_is_validated_and_zero_turns_the_blend_off():
    with pytest.raises(ParameterError, match="blend_time"):
        AttractorParams(blend_time=-1.0).validate(0.01)
    assert AttractorParams(blend_time=0.0).run_numbers(0.01).blend_alpha == 0.0
    assert AttractorParams().run_numbers(0.01).blend_alpha == pytest.approx(1 - math.exp(-0.01))
    p = ControllerParams(backend="python")
    assert Controller(p).blends[0] is not None and Controller(p).blends[1] is None
    assert Controller(replace(p, attractor=AttractorParams(blend_time=0.0))).blends == [None, None]
    assert Controller(replace(p, predictor="attractor_literal")).blends == [None, None]
    assert Controller(replace(p, predictor="linear")).blends == [None, None]


def test_the_fed_back_value_is_the_blend_of_estimate_and_prediction_in_the_controller():
    """backend = python: d_fb = d_est + w s, with the predictor's own output recomputed by a twin
    predictor and blend fed the same estimates."""
    from dobcore.predictors import AttractorPredictor
    p = ControllerParams(backend="python", attractor=AttractorParams(library_size=300, min_library=50))
    c = Controller(p)
    twin = AttractorPredictor(p.attractor, p.Ts)
    blend = EvidenceBlend(p.attractor.run_numbers(p.Ts).blend_alpha)
    t = np.arange(600) * p.Ts
    for k, tk in enumerate(t.tolist()):
        w = 2 * math.pi * 0.7
        o = c.sample(0.3 * math.sin(w * tk), 0.0, 0.3 * w * math.cos(w * tk) + 0.01 * math.sin(7.0 * k), 0.0)
        assert o.d_fb1 == blend.feed(o.d_est1, twin.update(o.d_est1))
    assert blend.w > 0.0
