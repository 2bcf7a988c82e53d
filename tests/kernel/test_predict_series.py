"""The compiled kernel's one-step predictions of a recorded series (dobcore.kernel.compiled.predict_series, what the
offline embedding validation runs) against the specification's (dobcore.predictors.predict_series), on series
generated here: a Hénon map and a Lorenz x, several settings. Tolerance stated: 1e-9 of the series' range (the
closed-loop comparison of tests/kernel/test_compiled_kernel.py measures ~1e-12 for the same arithmetic); fallbacks and
the warm-up (persistence) bit for bit."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dobcore.kernel import compiled
from dobcore.params import AttractorParams
from dobcore.predictors import AttractorPredictor, predict_series

pytestmark = pytest.mark.skipif(not compiled.kernel_available(), reason="compiled kernel not built")


def henon(n: int) -> np.ndarray:
    x, y, out = 0.1, 0.0, []
    for _ in range(n + 100):
        x, y = 1.0 - 1.4 * x * x + y, 0.3 * x
        out.append(x)
    return np.array(out[100:])


def lorenz_x(n: int, dt: float = 0.01) -> np.ndarray:
    def f(s):
        x, y, z = s
        return np.array([10.0 * (y - x), x * (28.0 - z) - y, x * y - 8.0 / 3.0 * z])
    s, out = np.array([1.0, 1.0, 1.0]), []
    for _ in range(n + 500):
        k1 = f(s); k2 = f(s + dt / 2 * k1); k3 = f(s + dt / 2 * k2); k4 = f(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(s[0])
    return np.array(out[500:])


CASES = {
    "henon q2 tracking": (henon(1500), 1.0, dict(q=2, tau=1.0, N=6, library_size=800, min_library=100, theiler=1.0)),
    "henon q2 exact lstsq": (henon(1200), 1.0, dict(q=2, tau=1.0, N=5, library_size=600, min_library=60,
                                                   theiler=1.0, search="exact", solver="lstsq")),
    "lorenz q3 defaults": (lorenz_x(2500), 0.01, dict(q=3, tau=0.16, N=16, library_size=1500, min_library=200,
                                                      theiler=0.1)),
    "lorenz q3 nearest zero gate off": (lorenz_x(2000), 0.01, dict(q=3, tau=0.16, N=10, library_size=900,
                                                                   min_library=120, theiler=0.1, expansion="nearest",
                                                                   shrink_to="zero", gate=0.0)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_kernel_and_specification_predict_alike(name):
    series, Ts, settings = CASES[name]
    params = replace(AttractorParams(), **settings)
    spec = predict_series(AttractorPredictor(params.validate(Ts), Ts), series)
    fast = np.frombuffer(compiled.predict_series(params, Ts, series), dtype=float)
    assert fast.shape == spec.shape == series.shape
    warm = params.min_library  # before: the fallback (persistence), the same numbers
    assert np.array_equal(fast[:warm], spec[:warm])
    scale = float(np.ptp(series))
    assert np.max(np.abs(fast - spec)) <= 1e-9 * scale, np.max(np.abs(fast - spec)) / scale
    # and, at the production settings, they forecast: over the second half the one-step error is well
    # below persistence's (the literal-like expansion about the nearest neighbour with the gate off is
    # not held to that: it is the fragile form the defaults replace)
    if settings.get("expansion") != "nearest":
        half = series.size // 2
        err = np.sqrt(np.mean((fast[half:-1] - series[half + 1:]) ** 2))
        persistence = np.sqrt(np.mean((series[half:-1] - series[half + 1:]) ** 2))
        assert err < 0.5 * persistence


def test_bad_input_is_refused_by_name():
    params = replace(AttractorParams(), q=2, tau=1.0, N=6, library_size=200, min_library=50, theiler=1.0)
    x = henon(300)
    x[17] = np.nan
    with pytest.raises(ValueError, match="series value 17 is not finite"):
        compiled.predict_series(params, 1.0, x)
    with pytest.raises(Exception, match="N"):
        compiled.predict_series(replace(params, N=1), 1.0, henon(300))
