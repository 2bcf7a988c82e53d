"""Analytic facts about the embedding and the predictors (fast, no FMU)."""
import math

import numpy as np
import pytest

from dobcore.embedding import AttractorLibrary, delay_embed
from dobcore.errors import ParameterError
from dobcore.params import AttractorParams
from dobcore.predictors import (AttractorPredictor, EstimatePredictor, LinearPredictor,
                                NonePredictor, make_predictor, predict_series)

TS = 0.01


def periodic(n, period=50):
    k = np.arange(n)
    return np.sin(2 * np.pi * k / period) + 0.5 * np.cos(6 * np.pi * k / period + 0.3)


def test_delay_embedding_layout_newest_first():
    X = delay_embed(np.arange(10.0), 3, 2)
    assert X.shape == (6, 3)
    np.testing.assert_array_equal(X[0], [4.0, 2.0, 0.0])
    np.testing.assert_array_equal(X[-1], [9.0, 7.0, 5.0])


def test_embedded_sine_lies_on_an_ellipse():
    # x(k) = sin(wk), x(k-L) = sin(wk - wL): x^2 - 2 c x y + y^2 = s^2, c = cos wL, s = sin wL
    w, L = 2 * np.pi / 37.0, 5
    X = delay_embed(np.sin(w * np.arange(500)), 2, L)
    c, s = math.cos(w * L), math.sin(w * L)
    resid = X[:, 0] ** 2 - 2 * c * X[:, 0] * X[:, 1] + X[:, 1] ** 2 - s ** 2
    assert np.max(np.abs(resid)) < 1e-12


@pytest.mark.parametrize("search", ["tracking", "exact"])
@pytest.mark.parametrize("expansion", ["centroid", "nearest"])
def test_periodic_series_predicted_to_machine_precision(search, expansion):
    x = periodic(3000)
    p = AttractorPredictor(AttractorParams(library_size=2000, search=search,
                                           expansion=expansion, ridge=0.0), TS)
    out = predict_series(p, x)
    err = out[1000:-1] - x[1001:]
    assert np.max(np.abs(err)) < 1e-9
    assert p.ready


def test_tracking_equals_exact_search_on_a_periodic_orbit():
    x = periodic(2500, period=71)
    a = predict_series(AttractorPredictor(AttractorParams(search="exact"), TS), x)
    b = predict_series(AttractorPredictor(AttractorParams(search="tracking"), TS), x)
    # once the library holds N = 16 periods, both find exact repeats of the query
    np.testing.assert_allclose(a[71 * 18:], b[71 * 18:], atol=1e-9)


def test_attractor_beats_linear_extrapolation_on_a_nonsmooth_periodic_series():
    # a square-ish wave: linear extrapolation overshoots at every edge, the attractor does not
    k = np.arange(4000)
    x = np.tanh(8 * np.sin(2 * np.pi * k / 60))
    att = predict_series(AttractorPredictor(AttractorParams(), TS), x)
    lin = predict_series(LinearPredictor(), x)
    e_att = np.sqrt(np.mean((att[2000:-1] - x[2001:]) ** 2))
    e_lin = np.sqrt(np.mean((lin[2000:-1] - x[2001:]) ** 2))
    assert e_att < 0.1 * e_lin


def test_linear_predictor_is_exact_on_a_ramp():
    x = 0.3 + 0.7 * np.arange(100)
    out = predict_series(LinearPredictor(), x)
    np.testing.assert_allclose(out[1:-1], x[2:], rtol=0, atol=1e-12)


def test_none_and_estimate_predictors():
    x = np.linspace(-1, 1, 20)
    np.testing.assert_array_equal(predict_series(NonePredictor(), x), np.zeros(20))
    np.testing.assert_array_equal(predict_series(EstimatePredictor(), x), x)


def test_attractor_falls_back_to_the_estimate_until_ready():
    p = AttractorPredictor(AttractorParams(min_library=300), TS)
    x = periodic(400)
    for k, v in enumerate(x):
        out = p.update(v)
        if not p.ready:
            assert out == v
    assert p.ready and len(p.library) >= 300


def test_gate_falls_back_when_neighbours_are_far():
    # a periodic series that suddenly jumps to a new level: no neighbour near the new state
    x = np.concatenate([periodic(1500), 5.0 + periodic(40)])
    p = AttractorPredictor(AttractorParams(gate=0.1), TS)
    outs = [p.update(v) for v in x]
    assert p.gated and outs[-1] == x[-1]


def test_library_is_bounded_and_keeps_the_newest_rows():
    lib = AttractorLibrary(2, 5)
    for j in range(23):
        lib.append([j, j + 0.5])
    assert len(lib) == 5 and lib.count == 23
    np.testing.assert_array_equal(lib.window()[:, 0], [18, 19, 20, 21, 22])


def test_library_ring_keeps_row_numbers_across_wraps():
    """Row n stays row n while it is kept, through many wraps of the ring; kept() lists every
    row kept with its number (storage order), and a row no longer kept is refused."""
    rng = np.random.default_rng(4)
    lib = AttractorLibrary(4, 50)
    appended = []
    for j in range(237):  # 237 rows into a capacity of 50: the ring wraps four times
        appended.append(rng.normal(size=4))
        lib.append(appended[-1])
        numbers, rows = lib.kept()
        assert sorted(numbers.tolist()) == list(range(max(0, j - 49), j + 1))
        np.testing.assert_array_equal(rows, np.array(appended)[numbers])
    np.testing.assert_array_equal(lib.get([lib.first, 236]), np.array(appended)[[187, 236]])
    with pytest.raises(IndexError, match="not all kept"):
        lib.get([lib.first - 1])
    assert len(lib) == 50


def test_predictor_library_cap_holds_over_a_long_series():
    p = AttractorPredictor(AttractorParams(library_size=500, min_library=100), TS)
    for v in periodic(5000).tolist():
        p.update(v)
    assert len(p.library) == 500
    assert p.library.rows.shape[0] == 500  # the storage is the capacity, whatever the run length


def test_reset_reproduces_the_same_predictions():
    x = periodic(1200)
    p = AttractorPredictor(AttractorParams(), TS)
    a = predict_series(p, x)
    b = predict_series(p, x)  # predict_series resets first
    np.testing.assert_array_equal(a, b)


def test_lstsq_solver_agrees_with_the_closed_form():
    x = np.tanh(3 * np.sin(2 * np.pi * np.arange(3000) / 83.3))
    a = predict_series(AttractorPredictor(AttractorParams(solver="normal"), TS), x)
    b = predict_series(AttractorPredictor(AttractorParams(solver="lstsq"), TS), x)
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_predict_series_rejects_nan():
    with pytest.raises(ParameterError, match="finite"):
        predict_series(LinearPredictor(), [0.0, float("nan")])


@pytest.mark.parametrize("kind", ["none", "estimate", "linear", "attractor", "attractor_literal"])
def test_make_predictor_kinds(kind):
    p = make_predictor(kind, TS)
    assert hasattr(p, "update") and hasattr(p, "reset") and hasattr(p, "ready")


def test_make_predictor_unknown_kind():
    with pytest.raises(ParameterError, match="predictor = 'bogus'.*one of"):
        make_predictor("bogus", TS)


def test_update2_first_prediction_is_update_exactly():
    """update2's d(k+1) is update's, operation for operation (one code path), and its d(k+2)
    is a fit of its own (not a copy of d(k+1))."""
    x = np.tanh(3 * np.sin(2 * np.pi * np.arange(1500) / 83.3))
    params = AttractorParams(min_library=100)
    one, two = AttractorPredictor(params, TS), AttractorPredictor(params, TS)
    d1 = np.array([one.update(v) for v in x])
    pairs = np.array([two.update2(v) for v in x])
    np.testing.assert_array_equal(pairs[:, 0], d1)
    assert np.max(np.abs(pairs[-500:, 1] - pairs[-500:, 0])) > 1e-3


@pytest.mark.parametrize("q", [1, 2, 3, 5])
def test_well_conditioned_refuses_singular_and_ill_conditioned_matrices(q):
    """The kernel's rule (solve_shifted): q <= 3 det A > 1e-14 prod(diag A) and > 1e-300;
    q > 3 a Cholesky factor with (max L_ii / min L_ii)^2 <= 1e10."""
    from dobcore.predictors import well_conditioned

    assert well_conditioned(np.eye(q))
    singular = np.zeros((q, q))
    singular[0, 0] = 1.0 if q > 1 else 0.0
    assert not well_conditioned(singular)
    if q == 1:
        assert not well_conditioned(np.array([[1e-301]]))
    else:  # nearly collinear: ones + eps I, det / prod(diag) ~ q eps^(q-1), cond ~ q / eps
        eps = {2: 1e-15, 3: 1e-8}.get(q, 1e-11)
        assert not well_conditioned(np.ones((q, q)) + eps * np.eye(q))
        assert well_conditioned(np.ones((q, q)) + 0.1 * np.eye(q))
    if q > 3:  # the Cholesky bound also sees a badly scaled diagonal; det / prod(diag) does not
        assert not well_conditioned(np.diag(np.logspace(0, -12, q)))
    assert not well_conditioned(np.full((q, q), np.nan))
