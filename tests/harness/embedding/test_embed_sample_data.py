"""``attractor-dob embed`` on data nobody here made (pyEDM's bundled sample series, real files of
the installed package) and on a random walk: it says the truth about persistence (checked by an
independent online run of what it recommends), and its settings against pyEDM's SMap."""
from __future__ import annotations

import math
import tomllib
import warnings

import numpy as np
import pytest

pytest.importorskip("pyEDM")

from harness.bench.bench_forecast import LIBRARY_FRACTION, embed_dimension, nrmse, pyedm_smap  # noqa: E402
from harness.bench.bench_sample_data import SAMPLE_SERIES, sample_series  # noqa: E402
from harness.cli import build_parser  # noqa: E402


def _embed(tmp_path, x, capsys):
    csv = tmp_path / "series.csv"
    csv.write_text("d\n" + "\n".join(repr(float(v)) for v in x) + "\n")
    out = tmp_path / "embed"
    args = build_parser().parse_args(["embed", str(csv), "--column", "d", "--ts", "1",
                                      "--out", str(out)])
    assert args.func(args) == 0
    err = capsys.readouterr().err
    return tomllib.loads((out / "recommendation.toml").read_text())["controller"], err


def _online_nrmse(table: dict, x: np.ndarray, start: int) -> float:
    """The recommended settings run online by the numpy specification, scored from ``start``."""
    from dobcore.params import AttractorParams
    from dobcore.predictors import AttractorPredictor, predict_series
    params = AttractorParams(**{k: v for k, v in table.items() if k not in ("Ts", "predictor")})
    pred = predict_series(AttractorPredictor(params, 1.0), x)
    return nrmse(pred[start - 1:-1], x[start:])


@pytest.mark.parametrize("name", list(SAMPLE_SERIES))
def test_embed_tells_the_truth_about_persistence(name, tmp_path, capsys):
    s = sample_series(name)
    table, err = _embed(tmp_path, s.x, capsys)
    start = int(LIBRARY_FRACTION * s.x.size)
    mine = _online_nrmse(table, s.x, start)
    pers = nrmse(s.x[start - 1:-1], s.x[start:])
    if table["predictor"] == "attractor":
        assert mine < pers and "does not help" not in err
    else:
        assert mine >= 0.99 * pers and "does not help" in err


def test_embed_on_a_random_walk_names_the_estimate(tmp_path, capsys):
    """Persistence is the best one-step forecast of a random walk: embed must say so."""
    x = np.cumsum(np.random.default_rng(3).standard_normal(1500))
    table, err = _embed(tmp_path, x, capsys)
    assert table["predictor"] == "estimate"
    assert "prediction does not help" in err and 'predictor = "estimate"' in err


def _vs_pyedm(name, tmp_path, capsys) -> float:
    s = sample_series(name)
    table, _ = _embed(tmp_path, s.x, capsys)
    n_lib = int(LIBRARY_FRACTION * s.x.size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        E = embed_dimension(s)
        ref = nrmse(pyedm_smap(s, E, max(16, E + 1)), s.x[n_lib:])
    ratio = _online_nrmse(table, s.x, n_lib) / ref
    assert math.isfinite(ratio)
    return ratio


@pytest.mark.parametrize("name", ["TentMap", "block_3sp"])
def test_embed_settings_within_1_5_of_pyedm_smap(name, tmp_path, capsys):
    assert _vs_pyedm(name, tmp_path, capsys) <= 1.5


@pytest.mark.xfail(strict=True, reason=(
    "circle (a 200-sample sine): embed's settings forecast 6.8x pyEDM SMap(knn 16, theta 0) "
    "(5.7e-4 against 8.4e-5, harness/bench/bench_sample_data.py): SMap at theta 0 fits one "
    "linear map to all 16 neighbours of a 140-sample library, exact for a sine; the online "
    "predictor's library is the part seen so far and its ridge (1e-3, toward persistence) "
    "biases a near-exact fit"))
def test_embed_settings_within_1_5_of_pyedm_smap_on_circle(tmp_path, capsys):
    assert _vs_pyedm("circle", tmp_path, capsys) <= 1.5
