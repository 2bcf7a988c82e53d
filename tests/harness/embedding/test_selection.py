"""Fast analytic tests of harness.embedding: known answers, not snapshots of its output."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams
from harness.embedding import (
    autocorrelation_delay,
    average_mutual_information,
    cao_embedding,
    false_nearest_neighbours,
    recommend,
    validate_predictor,
)


def sine(n: int, period: float, phase: float = 0.0) -> np.ndarray:
    return np.sin(2 * np.pi * np.arange(n) / period + phase)


def henon_x(n: int, a: float = 1.4, b: float = 0.3) -> np.ndarray:
    out = np.empty(n + 500)
    x, y = 0.1, 0.1
    for i in range(out.size):
        x, y = 1.0 - a * x * x + y, b * x
        out[i] = x
    return out[500:]


# --- delay ----------------------------------------------------------------------------------
@pytest.mark.parametrize("period, phase", [(100, 0.0), (100, 1.0), (97.3, 0.3), (60, 0.0)])
def test_mutual_information_minimum_near_quarter_period(period, phase):
    mi = average_mutual_information(sine(3000, period, phase), max_lag=int(0.7 * period))
    assert abs(mi.lag - period / 4) <= 2, (mi.lag, mi.method)
    assert mi.method.startswith("first local minimum")
    # the curve itself: maximal at lag 0, and back up near half a period
    assert mi.ami[0] > mi.ami[mi.lag]
    assert mi.ami[int(round(period / 2))] > mi.ami[mi.lag] + 0.3


def test_mutual_information_reports_tau_in_seconds():
    mi = average_mutual_information(sine(2000, 100), max_lag=60, Ts=0.01)
    assert mi.tau == pytest.approx(mi.lag * 0.01)
    assert mi.lags.shape == mi.ami.shape == (61,)


def test_autocorrelation_criteria_on_a_sine():
    x = sine(4000, 100)
    assert abs(autocorrelation_delay(x, 60, "zero").lag - 25) <= 1
    # r = cos(2 pi lag / 100) falls to 1/e at lag = 100 * arccos(1/e) / (2 pi) = 19.0
    assert abs(autocorrelation_delay(x, 60, "1/e").lag - 19) <= 1


# --- dimension ------------------------------------------------------------------------------
def test_fnn_henon_below_one_percent_at_dimension_two():
    fnn = false_nearest_neighbours(henon_x(3000), lag=1, max_dim=5)
    assert fnn.fraction[0] > 0.3        # one coordinate is not enough
    assert fnn.fraction[1] < 0.01       # the Henon map is two-dimensional
    assert fnn.dim == 2


def test_fnn_sine_needs_two_dimensions():
    fnn = false_nearest_neighbours(sine(2000, 100), lag=25, max_dim=4)
    assert fnn.fraction[0] > 0.2 and fnn.dim == 2


def test_cao_henon_and_noise():
    cao = cao_embedding(henon_x(3000), lag=1, max_dim=5)
    assert cao.dim == 2 and cao.E1[0] < 0.5 and cao.deterministic
    noise = np.random.default_rng(1).standard_normal(3000)
    cao_n = cao_embedding(noise, lag=1, max_dim=5)
    assert not cao_n.deterministic                 # E2 ~ 1 for every d on a random series
    assert np.all(np.abs(cao_n.E2 - 1) < 0.1)


# --- validation -----------------------------------------------------------------------------
def test_validation_picks_a_small_q_on_a_periodic_series():
    x = sine(1200, 100)
    val = validate_predictor(x, Ts=0.01, tau=0.25, qs=(1, 2, 3, 4), Ns=(8,), ridges=(1e-2,))
    assert val.q <= 3
    per_q = val.nrmse_vs_q()
    assert per_q[0] > 10 * per_q[1]     # q = 1 is ambiguous on a sine, q = 2 is exact
    assert per_q[1] < 1e-3 < val.persistence
    assert val.nrmse.shape == (4, 1, 1)


def test_validation_grid_skips_n_below_q_plus_one():
    val = validate_predictor(sine(1200, 100), Ts=0.01, tau=0.25, qs=(2, 4), Ns=(4, 8),
                             ridges=(1e-2,))
    assert np.isnan(val.nrmse[1, 0, 0]) and np.isfinite(val.nrmse[0, 0, 0])


def test_recommend_toml_parses_into_valid_params():
    rec = recommend(sine(1500, 50), Ts=0.01, max_lag=40, max_dim=4, Ns=(8,), ridges=(1e-2,))
    table = tomllib.loads(rec.to_toml())["predictor"]
    params = AttractorParams(**table).validate(0.01)
    assert params.q == rec.q <= 3
    assert params.tau == pytest.approx(0.12, abs=0.021)     # a quarter of 0.5 s, +- 2 samples
    assert rec.to_dict()["choice"]["lag_samples"] == rec.lag


# --- bad inputs -----------------------------------------------------------------------------
def test_constant_series_is_refused():
    with pytest.raises(ParameterError, match="constant"):
        average_mutual_information(np.full(500, 3.0))
    with pytest.raises(ParameterError, match="constant"):
        recommend(np.full(500, 3.0), Ts=0.01)


def test_nan_is_refused_with_its_position():
    x = sine(500, 50)
    x[123] = np.nan
    with pytest.raises(ParameterError, match=r"NaN.*sample 123"):
        false_nearest_neighbours(x, lag=5)


def test_too_short_for_dimension_and_delay():
    with pytest.raises(ParameterError, match="dimension 8 and delay 25 samples"):
        false_nearest_neighbours(sine(200, 100), lag=25, max_dim=8)
    with pytest.raises(ParameterError, match="too short"):
        cao_embedding(sine(200, 100), lag=25, max_dim=8)
    with pytest.raises(ParameterError, match="too short"):
        validate_predictor(sine(150, 100), Ts=0.01, tau=0.25, qs=(5,), Ns=(8,))


def test_delay_not_a_multiple_of_ts_is_refused():
    with pytest.raises(ParameterError, match="tau"):
        validate_predictor(sine(1200, 100), Ts=0.01, tau=0.255, qs=(2,), Ns=(8,))


def test_bad_shape_and_ts():
    with pytest.raises(ParameterError, match="one-dimensional"):
        average_mutual_information(np.zeros((50, 2)))
    with pytest.raises(ParameterError, match="Ts"):
        recommend(sine(500, 50), Ts=0.0)


def test_validation_tie_break_toward_the_preferred_q():
    x = sine(1200, 100)
    grid = dict(Ts=0.01, tau=0.25, qs=(1, 2, 3, 4), Ns=(8,), ridges=(1e-2,))
    assert validate_predictor(x, **grid).q == 2                 # smallest admissible
    assert validate_predictor(x, prefer_q=3, **grid).q == 3     # 2, 3, 4 all exact: tie
    assert validate_predictor(x, prefer_q=1, **grid).q == 2     # q = 1 is not admissible


# --- goals on chaotic series generated here (issue 14: embedding selection that holds) --------
def lorenz_x(n: int, dt: float = 0.01) -> np.ndarray:
    from harness.scenario.disturbances import lorenz
    return lorenz(n + 2000, dt=dt)[2000:, 0]          # 20 time units of transient dropped


def mackey_glass_x(n: int, step: float = 1.0) -> np.ndarray:
    from harness.scenario.disturbances import mackey_glass
    k = int(round(step / 0.1))
    return mackey_glass((n + 500) * k, dt=0.1)[::k][500:500 + n]


def test_blur_in_standard_deviations_keeps_the_lorenz_minimum():
    """Lorenz x (dt = 0.01): the plain histogram's first minimum is at 0.16 s; the blur fixed
    in boxes (1.5 of 64) moved it to 0.22 s, the blur in standard deviations keeps it within
    two samples, and a sine's quarter period is still exact (the tests above)."""
    x = lorenz_x(6000)
    plain = average_mutual_information(x, bandwidth=0.0).lag
    assert 15 <= plain <= 18
    assert abs(average_mutual_information(x).lag - plain) <= 2
    assert average_mutual_information(x, smoothing=1.5).lag >= plain + 4


@pytest.mark.slow
def test_lorenz_x_gives_q_3_and_tau_within_0_10_to_0_20_s():
    rec = recommend(lorenz_x(3000), Ts=0.01)
    assert rec.q == 3, rec.notes
    assert 0.10 <= rec.tau <= 0.20, rec.notes
    assert rec.fnn.lag == rec.lag == round(rec.tau / 0.01)
    # the validation scores with the gate off; the choice as it runs is scored with the gate
    assert rec.validation.base.gate == 0.0 and rec.params.gate == AttractorParams().gate


def test_henon_falls_back_from_a_spurious_mutual_information_minimum():
    """The Henon map's mutual information has no true minimum (its first dip is noise, far from
    lag 1); the fallback keeps a delay that forecasts, and says which rule won."""
    x = henon_x(1500)
    rec = recommend(x, Ts=1.0)
    assert rec.mutual_information.lag > 5
    assert rec.lag == 1 and rec.delay_rule != "mutual information"
    assert rec.delay_rule in rec.notes[0]
    assert rec.q == 2
    err = rec.validation.nrmse_vs_q()[rec.validation.qs.index(rec.q)]
    assert err <= 0.02 < 0.1 * rec.delay_candidates[0].nrmse
    # without the fallback the mutual information's delay stands, and forecasts far worse
    fixed = recommend(x, Ts=1.0, delay_fallback=False, Ns=(16,), ridges=(1e-2,))
    assert fixed.lag == rec.mutual_information.lag
    assert fixed.validation.best_nrmse > 10 * err


def test_mackey_glass_gives_q_4_or_5_and_agrees_with_pyedm():
    pyEDM = pytest.importorskip("pyEDM")
    import pandas as pd
    x = mackey_glass_x(1500)
    rec = recommend(x, Ts=1.0)
    assert rec.delay_rule == "mutual information"
    assert rec.q in (4, 5), rec.notes
    # pyEDM's EmbedDimension (simplex, the same delay): its skill at our q is within 0.001 of
    # its best over E = 1..8, and E = 1..2 are clearly worse
    n = x.size
    df = pd.DataFrame({"time": np.arange(n), "x": x})
    ed = pyEDM.EmbedDimension(dataFrame=df, columns="x", target="x", maxE=8, lib=f"1 {n // 2}",
                              pred=f"{n // 2 + 1} {n - 10}", tau=-rec.lag, showPlot=False,
                              numProcess=1)
    rho = dict(zip(ed["E"].astype(int), ed["rho"]))
    assert rho[rec.q] >= max(rho.values()) - 1e-3
    assert rho[1] < rho[rec.q] - 0.01 and rho[2] < rho[rec.q]
