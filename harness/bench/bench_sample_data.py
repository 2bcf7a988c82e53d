"""Forecasting on data nobody here made: pyEDM's bundled sample series against the production
predictor and against what ``attractor-dob embed`` recommends.

    python -m harness.bench.bench_sample_data

The series (pyEDM's ``data/`` folder, real files of the installed package): ``TentMap``
(column TentMap, 999 samples), ``block_3sp`` (column x_t, 198 samples), ``circle`` (column x,
200 samples: a sampled sine). For each, with the first 70 % as pyEDM's library and the last
30 % scored (one-step NRMSE = RMS error / standard deviation of the targets):

- pyEDM: ``EmbedDimension`` (E = 1..8, delay 1) and ``SMap(knn = N, theta = 0)`` at that E,
  N = max(16, E + 1) (harness.bench.bench_forecast's protocol);
- production: :class:`dobcore.predictors.AttractorPredictor` online with the production
  defaults at the same E, delay 1 and N, Theiler window 10 samples
  (``harness.bench.bench_forecast.project_nrmse``); and the same with ``min_library`` no
  larger than the scored part's start allows (what ``embed``'s recommendation now sets on a
  short series: a library the series can fill);
- embed: :func:`harness.embedding.recommend` on the whole series (Ts = 1), its q and
  delay, its as-run score against persistence's and whether it recommends the predictor, and
  its recommended settings run online over the same 30 %.

A benchmark script, not a test: it prints the table.
"""
from __future__ import annotations

import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

from harness.bench.bench_forecast import (LIBRARY_FRACTION, Series, embed_dimension, nrmse,
                                          project_params, pyedm_smap)

#: (file in pyEDM's data folder, column)
SAMPLE_SERIES = {"TentMap": ("TentMap.csv", "TentMap"), "block_3sp": ("block_3sp.csv", "x_t"),
                 "circle": ("circle.csv", "x")}


def sample_series(name: str) -> Series:
    """One of :data:`SAMPLE_SERIES` read from the installed pyEDM package (delay 1, dt 1)."""
    import pandas as pd
    import pyEDM
    fname, col = SAMPLE_SERIES[name]
    x = pd.read_csv(Path(pyEDM.__file__).parent / "data" / fname)[col].to_numpy(float)
    return Series(name, x, 1.0, 1)


def _online(params, x: np.ndarray, n_lib: int) -> float:
    from dobcore.predictors import AttractorPredictor, predict_series
    pred = predict_series(AttractorPredictor(params, 1.0), x)
    return nrmse(pred[n_lib - 1:-1], x[n_lib:])


def row(name: str) -> dict:
    """One series' figures (see the module docstring)."""
    from harness.embedding import recommend
    s = sample_series(name)
    n = s.x.size
    n_lib = int(LIBRARY_FRACTION * n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        E = embed_dimension(s)
        N = max(16, E + 1)
        ref = nrmse(pyedm_smap(s, E, N), s.x[n_lib:])
    prod = project_params(s, E, N)
    fillable = dataclasses.replace(prod, min_library=min(prod.min_library,
                                                         max(N, n_lib - (E - 1) - 12)))
    rec = recommend(s.x, 1.0, name=name, choose_gate=True)
    return {"series": name, "n": n, "E": E, "N": N, "pyedm": ref,
            "persistence": nrmse(s.x[n_lib - 1:-1], s.x[n_lib:]),
            "production": _online(prod, s.x, n_lib), "fillable": _online(fillable, s.x, n_lib),
            "embed_q": rec.q, "embed_lag": rec.lag, "embed_rule": rec.delay_rule,
            "embed_nrmse": rec.nrmse, "embed_persistence": rec.persistence,
            "embed_helps": rec.helps, "embed_run": _online(rec.params, s.x, n_lib)}


def main(argv=None) -> int:
    del argv
    print(f"one-step NRMSE over the last {1 - LIBRARY_FRACTION:.0%} of pyEDM's sample series")
    print("| series | n | E (pyEDM) | N | pyEDM SMap | persistence | production | / pyEDM | "
          "min_library fillable | / pyEDM | embed q, lag (rule) | embed as-run / persistence "
          "| embed says | embed's settings | / pyEDM |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in SAMPLE_SERIES:
        r = row(name)
        p = r["pyedm"]
        print(f"| {name} | {r['n']} | {r['E']} | {r['N']} | {p:.3g} | {r['persistence']:.3g} | "
              f"{r['production']:.3g} | {r['production'] / p:.2f} | {r['fillable']:.3g} | "
              f"{r['fillable'] / p:.2f} | {r['embed_q']}, {r['embed_lag']} ({r['embed_rule']}) | "
              f"{r['embed_nrmse']:.3g} / {r['embed_persistence']:.3g} | "
              f"{'attractor' if r['embed_helps'] else 'estimate'} | {r['embed_run']:.3g} | "
              f"{r['embed_run'] / p:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
