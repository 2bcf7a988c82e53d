"""Defaults that forecast: the attractor predictor with its production defaults against pyEDM.

Issue 14. One-step NRMSE (RMS error / standard deviation of the targets) over the last 30 % of
three chaotic series, the first 70 % being the library:

- Mackey-Glass (tau = 17), sampled every 1 time unit, delay 6 samples;
- Rossler x (a = b = 0.2, c = 5.7), every 0.1 time units, delay 5 samples;
- Lorenz x (classical parameters), every 0.01 time units, delay 10 samples (0.1 time units);
- held out (first run after the defaults were chosen on the three above): Mackey-Glass with
  tau = 30, every 1 time unit, delay 8 samples, and the Henon map x (a = 1.4, b = 0.3), delay 1.

(Integrated with the generators of :mod:`harness.scenario.disturbances`, after a transient.) The
embedding dimension E is pyEDM's ``EmbedDimension`` choice (best rho, E = 1..8) at that delay,
N = max(16, E + 1) neighbours (16 is the production default). Columns: pyEDM
``SMap(knn = N, theta = 0)`` batch (library = the first 70 %, fixed), persistence, and this
project's :class:`dobcore.predictors.AttractorPredictor` through its online path
(:func:`dobcore.predictors.predict_series`, learning as it goes; its sliding library holds the
default 3000 points) with the production defaults at the same E, delay and N (the Theiler
window 10 samples, as the default 0.1 s is at Ts = 10 ms), and with the defaults before issue
14 (gate 0.1, ridge 1e-2). Goal: production / pyEDM <= 1.5 on every series.

    python -m harness.bench.bench_forecast [--n 4000]

A benchmark script, not a test (``tests/core/test_predictor_vs_pyedm.py`` asserts the goal).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from dataclasses import dataclass

import numpy as np

from dobcore.params import AttractorParams
from dobcore.predictors import AttractorPredictor, predict_series
from harness.scenario.disturbances import lorenz, mackey_glass, rossler

__all__ = ["SERIES", "CHOSEN_ON", "HELD_OUT", "Series", "series", "embed_dimension", "pyedm_smap", "project_nrmse",
           "nrmse", "LIBRARY_FRACTION", "GOAL"]

LIBRARY_FRACTION = 0.7
GOAL = 1.5
#: the defaults before issue 14's part B (a gate that fell back to persistence too often)
OLD_DEFAULTS = {"gate": 0.1, "ridge": 1e-2}


@dataclass(frozen=True)
class Series:
    """A sampled series: samples ``x``, sampling interval ``dt`` (time units), delay ``lag``."""

    name: str
    x: np.ndarray
    dt: float
    lag: int


def series(name: str, n: int = 4000) -> Series:
    """``n`` samples of ``name`` (one of :data:`SERIES`) after a transient."""
    if name == "mackey-glass":  # RK4 at 0.1, sampled every 1.0, 500 time units of transient
        return Series(name, mackey_glass((n + 500) * 10, 0.1)[::10][500:500 + n], 1.0, 6)
    if name == "rossler":  # RK4 at 0.01, sampled every 0.1, 50 time units of transient
        return Series(name, rossler((n + 500) * 10, 0.01)[::10, 0][500:500 + n], 0.1, 5)
    if name == "lorenz":  # RK4 at 0.005, sampled every 0.01, 20 time units of transient
        return Series(name, lorenz((n + 2000) * 2, 0.005)[::2, 0][2000:2000 + n], 0.01, 10)
    if name == "mackey-glass tau 30":  # held out: not looked at while the defaults were chosen
        return Series(name, mackey_glass((n + 500) * 10, 0.1, tau=30.0)[::10][500:500 + n], 1.0, 8)
    if name == "henon":  # held out: the Henon map x, a = 1.4, b = 0.3, after 1000 iterates
        x, y, out = 0.1, 0.1, np.empty(n + 1000)
        for i in range(out.size):
            x, y = 1.0 - 1.4 * x * x + y, 0.3 * x
            out[i] = x
        return Series(name, out[1000:], 1.0, 1)
    raise ValueError(f"series {name!r}: one of {', '.join(SERIES)}")


#: the series the defaults were chosen on, then two held out (not run before the choice)
CHOSEN_ON = ("mackey-glass", "rossler", "lorenz")
HELD_OUT = ("mackey-glass tau 30", "henon")
SERIES = CHOSEN_ON + HELD_OUT


def nrmse(pred: np.ndarray, target: np.ndarray) -> float:
    return float(np.sqrt(np.mean((pred - target) ** 2)) / np.std(target))


def _frame(x: np.ndarray):
    import pandas as pd
    return pd.DataFrame({"Time": np.arange(1, x.size + 1), "x": x})


def embed_dimension(s: Series, max_e: int = 8) -> int:
    """pyEDM's EmbedDimension choice: the E of the best rho, library the first 70 %."""
    import pyEDM
    n = s.x.size
    n_lib = int(LIBRARY_FRACTION * n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ed = pyEDM.EmbedDimension(dataFrame=_frame(s.x), columns="x", target="x", lib=[1, n_lib],
                                  pred=[n_lib + 1, n], maxE=max_e, tau=-s.lag, showPlot=False)
    return int(ed.loc[ed["rho"].idxmax(), "E"])


def pyedm_smap(s: Series, E: int, N: int) -> np.ndarray:
    """pyEDM SMap(knn = N, theta = 0) predictions of x[n_lib:] (library: the first n_lib rows)."""
    import pyEDM
    n = s.x.size
    n_lib = int(LIBRARY_FRACTION * n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pyEDM.SMap(dataFrame=_frame(s.x), columns="x", target="x", lib=[1, n_lib],
                         pred=[n_lib, n - 1], E=E, tau=-s.lag, knn=N, Tp=1, theta=0.0)
    res = res["predictions"].set_index("Time")
    return res.loc[np.arange(n_lib + 1, n + 1), "Predictions"].to_numpy()


def project_params(s: Series, E: int, N: int, **over) -> AttractorParams:
    """The production defaults at E, the series' delay and N (Theiler window 10 samples)."""
    return dataclasses.replace(AttractorParams(q=E, tau=s.lag * s.dt, N=N, theiler=10 * s.dt),
                               **over)


def project_nrmse(s: Series, E: int, N: int, **over) -> float:
    """NRMSE over the test part of the online predictor with :func:`project_params`."""
    n_lib = int(LIBRARY_FRACTION * s.x.size)
    pred = predict_series(AttractorPredictor(project_params(s, E, N, **over), s.dt), s.x)
    return nrmse(pred[n_lib - 1:-1], s.x[n_lib:])


def row(name: str, n: int) -> dict:
    s = series(name, n)
    E = embed_dimension(s)
    N = max(16, E + 1)
    n_lib = int(LIBRARY_FRACTION * n)
    target = s.x[n_lib:]
    ref = nrmse(pyedm_smap(s, E, N), target)
    return {"series": name, "dt": s.dt, "lag": s.lag, "E": E, "N": N, "pyedm": ref,
            "persistence": nrmse(s.x[n_lib - 1:-1], target),
            "production": project_nrmse(s, E, N), "old": project_nrmse(s, E, N, **OLD_DEFAULTS)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=4000, help="samples per series (default 4000)")
    args = ap.parse_args(argv)
    d = AttractorParams()
    print(f"one-step NRMSE, last {1 - LIBRARY_FRACTION:.0%} of {args.n} samples; production "
          f"defaults gate {d.gate:g}, ridge {d.ridge:g}, {d.search}, {d.solver}, library "
          f"{d.library_size}; before: gate {OLD_DEFAULTS['gate']:g}, ridge {OLD_DEFAULTS['ridge']:g}")
    print("| series | dt | lag | E (pyEDM) | N | pyEDM SMap theta 0 | persistence | production "
          "| production / pyEDM | before | before / pyEDM |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    worst = {CHOSEN_ON: 0.0, HELD_OUT: 0.0}
    for name in SERIES:
        r = row(name, args.n)
        group = CHOSEN_ON if name in CHOSEN_ON else HELD_OUT
        worst[group] = max(worst[group], r["production"] / r["pyedm"])
        print(f"| {name} | {r['dt']:g} | {r['lag']} | {r['E']} | {r['N']} | {r['pyedm']:.3e} | "
              f"{r['persistence']:.3e} | {r['production']:.3e} | {r['production'] / r['pyedm']:.2f} | "
              f"{r['old']:.3e} | {r['old'] / r['pyedm']:.1f} |")
    for group, label in ((CHOSEN_ON, "the series the defaults were chosen on"), (HELD_OUT, "held out")):
        w = worst[group]
        print(f"goal production / pyEDM <= {GOAL} on {label}: {'met' if w <= GOAL else 'NOT met'} "
              f"(worst {w:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
