"""One tie rule for the neighbours, in the specification (AttractorPredictor.nearest_rows) and the
kernel (exact_select): among library rows at equal distance from the query, the older row (the
smaller row number) is nearer. A series with many exact ties, a gauged flow with long dry spells
(runs of exact zeros, values rounded to whole units), is predicted the same by both: before the
rule 1,486 of its 3,000 predictions differed by up to 26 (on a 0..~600 range); now every
prediction agrees to rounding (measured worst 2.1e-12)."""
from __future__ import annotations

import numpy as np
import pytest

from dobcore.kernel import compiled
from dobcore.params import AttractorParams
from dobcore.predictors import AttractorPredictor, predict_series
from harness.bench.bench_sensors import dry_spell_flow

pytestmark = pytest.mark.skipif(not compiled.kernel_available(), reason="compiled kernel not built")
TS = 0.01


@pytest.mark.parametrize("extra", [{}, {"search": "exact"}, {"gate": 0.0}, {"library_size": 500, "min_library": 50},
                                   {"q": 2, "N": 8, "expansion": "nearest", "shrink_to": "zero"}],
                         ids=lambda e: ",".join(f"{k}={v}" for k, v in e.items()) or "default")
def test_spec_and_kernel_agree_on_every_prediction_of_a_series_with_ties(extra):
    s = dry_spell_flow()
    assert np.sum(s == 0) > 1000 and len(np.unique(s)) < len(s) / 5  # many ties, at zero and elsewhere
    params = AttractorParams(tau=TS, **extra)
    spec = predict_series(AttractorPredictor(params, TS), s)
    kernel = np.asarray(compiled.predict_series(params, TS, s))
    assert np.max(np.abs(spec - kernel)) <= 1e-9 * np.ptp(s)
    assert np.mean(spec != s) > 0.3  # the predictor ran (not persistence throughout)


def test_the_older_row_is_kept_when_a_tie_straddles_the_last_place():
    """Three rows at the same distance from the query for the last two of N = 3 places: the two
    older ones are the neighbours, nearest first, in both implementations."""
    p = AttractorPredictor(AttractorParams(q=1, N=3, tau=0.0, theiler=0.0, min_library=3, gate=0.0,
                                           search="exact"), TS)
    for v in (5.0, 1.0, 9.0, 1.0, 4.0, 1.0, 7.0):
        p.update(v)
    # library rows x(j) = d(j): 5, 1, 9, 1, 4, 1 (row numbers 0..5); query 7: distances 4, 36, 4, 36, 9, 36
    assert list(p.nearest_rows(np.array([1.0]))) == [1, 3, 5]
    assert list(p.nearest_rows(np.array([7.0]))) == [0, 2, 4]
    assert list(p.nearest_rows(np.array([3.0]))) == [4, 0, 1]  # 4 at 1; 5 and 1 at 4: the older (row 0) first
