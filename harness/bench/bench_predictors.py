"""One-step prediction benchmark: the project's attractor predictor against pyEDM.

Issue 7. Series: the Lorenz x component (sigma 10, rho 28, beta 8/3, sampled every
dt = 0.01, integrated with scipy's DOP853 at rtol = atol = 1e-12 after a transient) and the
Henon map x (a = 1.4, b = 0.3). Library = first 70 %, test = last 30 %.

Methods, each at the same E (= q), tau (lag in samples) and N (= knn):

- persistence x(k+1) = x(k) and linear extrapolation 2 x(k) - x(k-1) (eq. 10);
- pyEDM ``Simplex(knn=N)`` and ``SMap(knn=N, theta=0)``, batch: library rows = first 70 %,
  prediction rows = the test part; the library does not grow;
- pyEDM called online, one call per step for the first ``--online-steps`` test samples: the
  data frame holds everything seen so far, ``lib`` = all of it, ``pred`` = the newest row;
- this project's :class:`dobcore.predictors.AttractorPredictor` through the online code path
  (:func:`dobcore.predictors.predict_series`) with a library large enough for the whole
  series, no distance gate, no Theiler window, ridge 0 unless stated. It keeps learning over
  the test part (every sample it has seen enters its library), so its like-for-like pyEDM
  counterpart is the online call; the batch pyEDM rows show what a frozen library gives.

NRMSE = RMS one-step error / standard deviation of the targets. Cost = wall time per step
(append one sample, predict the next), single process; the project's is that of the plain numpy
specification (the compiled kernel has no entry point for a recorded series). Run::

    python -m harness.bench.bench_predictors [--online-steps 300] [--quick]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from dobcore.params import AttractorParams
from dobcore.predictors import AttractorPredictor, LinearPredictor, predict_series

__all__ = ["lorenz_x", "henon_x", "Config", "run_config", "main"]

LIBRARY_FRACTION = 0.7
#: the production defaults (ridge, gate) for the "project defaults" row
_D = AttractorParams()


# ---------------------------------------------------------------------------------------------
# Series
# ---------------------------------------------------------------------------------------------
def lorenz_x(n: int, dt: float = 0.01, transient: float = 20.0) -> np.ndarray:
    """x component of the Lorenz system, ``n`` samples every ``dt`` s after ``transient`` s."""
    def f(_t, u, s=10.0, r=28.0, b=8.0 / 3.0):
        return [s * (u[1] - u[0]), u[0] * (r - u[2]) - u[1], u[0] * u[1] - b * u[2]]

    k0 = int(round(transient / dt))
    t = np.arange(k0 + n) * dt
    sol = solve_ivp(f, (0.0, t[-1]), [1.0, 1.0, 1.0], t_eval=t, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    return sol.y[0, k0:]


def henon_x(n: int, a: float = 1.4, b: float = 0.3, transient: int = 1000) -> np.ndarray:
    """x of the Henon map x' = 1 - a x^2 + y, y' = b x, ``n`` iterates after a transient."""
    out = np.empty(n + transient)
    x, y = 0.1, 0.1
    for i in range(out.size):
        x, y = 1.0 - a * x * x + y, b * x
        out[i] = x
    return out[transient:]


# ---------------------------------------------------------------------------------------------
# Methods
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Config:
    series: str
    E: int
    lag: int
    N: int


def nrmse(pred: np.ndarray, target: np.ndarray) -> float:
    return float(np.sqrt(np.mean((pred - target) ** 2)) / np.std(target))


def project_params(cfg: Config, n: int, **over) -> AttractorParams:
    """Like-for-like settings (Ts = 1, so tau is the lag in samples)."""
    p = AttractorParams(q=cfg.E, tau=float(cfg.lag), N=cfg.N, library_size=n, ridge=0.0,
                        theiler=0.0, gate=0.0, min_library=max(cfg.N, 50), search="exact",
                        solver="lstsq")
    return dataclasses.replace(p, **over)


def run_project(x: np.ndarray, n_lib: int, params: AttractorParams):
    """Predictions of x[n_lib:] and the mean (wall, CPU) cost per step over the test part.

    One online run over the whole series (split in two calls only to time the test part):
    the prediction of x[n_lib] is made after x[n_lib - 1], the last library sample.
    """
    pred = AttractorPredictor(params, 1.0)
    first = predict_series(pred, x[:n_lib])
    clock = _Clock()
    rest = predict_series(pred, x[n_lib:-1], reset=False)
    return np.concatenate([first[-1:], rest]), clock.per_step(max(1, rest.size))


class _Clock:
    """Wall and process (CPU) time since construction."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def per_step(self, steps: int) -> tuple[float, float]:
        return ((time.perf_counter() - self.wall) / steps,
                (time.process_time() - self.cpu) / steps)


def _frame(x: np.ndarray):
    import pandas as pd
    return pd.DataFrame({"Time": np.arange(1, x.size + 1), "x": x})


def run_pyedm_batch(x: np.ndarray, n_lib: int, cfg: Config, method: str):
    """Predictions of x[n_lib:] from a library of the first n_lib rows; total time in s."""
    import pyEDM
    df = _frame(x)
    kw = dict(dataFrame=df, columns="x", target="x", lib=[1, n_lib], pred=[n_lib, x.size - 1],
              E=cfg.E, tau=-cfg.lag, knn=cfg.N, Tp=1)
    t0 = time.perf_counter()
    if method == "Simplex":
        res = pyEDM.Simplex(**kw)
    else:
        res = pyEDM.SMap(theta=0.0, **kw)["predictions"]
    elapsed = time.perf_counter() - t0
    res = res.set_index("Time")
    return res.loc[np.arange(n_lib + 1, x.size + 1), "Predictions"].to_numpy(), elapsed


def run_pyedm_online(x: np.ndarray, n_lib: int, cfg: Config, method: str, steps: int):
    """One pyEDM call per step for the first ``steps`` test targets.

    At step k (predicting x[k], k = n_lib ..) the frame holds x[:k+1]; lib = rows 1..k (the
    vectors whose successor is known, up to x[k-1] -> its successor), pred = rows k..k+1.
    pyEDM refuses a one-row pred, so the second row (which uses x[k]) is computed and
    discarded; the prediction of x[k] uses only x[:k]. Returns predictions and the (wall, CPU)
    seconds per step (CPU time counts every thread pyEDM's KD-tree query uses).
    """
    import pyEDM
    import pandas as pd
    out = np.empty(steps)
    clock = _Clock()
    for i in range(steps):
        k = n_lib + i
        df = pd.DataFrame({"Time": np.arange(1, k + 2), "x": x[: k + 1]})
        kw = dict(dataFrame=df, columns="x", target="x", lib=[1, k], pred=[k, k + 1],
                  E=cfg.E, tau=-cfg.lag, knn=cfg.N, Tp=1)
        if method == "Simplex":
            res = pyEDM.Simplex(**kw)
        else:
            res = pyEDM.SMap(theta=0.0, **kw)["predictions"]
        row = res[res["Time"] == k + 1]
        out[i] = float(row["Predictions"].iloc[0])
    return out, clock.per_step(steps)


def run_config(x: np.ndarray, cfg: Config, online_steps: int) -> list[tuple]:
    """Rows (method, NRMSE over the test part or None, NRMSE over the first online_steps,
    (wall, CPU) s per step or None, note)."""
    n = x.size
    n_lib = int(round(LIBRARY_FRACTION * n))
    target = x[n_lib:]
    m = min(online_steps, target.size)
    rows = []

    def add(name, pred, cost, note=""):
        full = nrmse(pred, target) if pred.size == target.size else None
        rows.append((name, full, nrmse(pred[:m], target[:m]), cost, note))

    pers = x[n_lib - 1: -1].copy()
    add("persistence", pers, None)
    lin = LinearPredictor()
    lp = predict_series(lin, x)[n_lib - 1: -1]
    add("linear extrapolation (eq. 10)", lp, None)

    for method in ("Simplex", "SMap"):
        label = "pyEDM Simplex" if method == "Simplex" else "pyEDM SMap theta=0"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p, _ = run_pyedm_batch(x, n_lib, cfg, method)
            add(f"{label}, batch, fixed library", p, None)
            po, c = run_pyedm_online(x, n_lib, cfg, method, m)
        rows.append((f"{label}, online call per step", None, nrmse(po, target[:m]), c,
                     "library = all seen"))

    variants = [
        ("project exact search, lstsq, ridge 0", {}),
        ("project exact search, normal eq., ridge 0", {"solver": "normal"}),
        ("project tracking search, lstsq, ridge 0", {"search": "tracking"}),
        ("project tracking search, normal eq., ridge 0",
         {"search": "tracking", "solver": "normal"}),
        (f"project defaults (tracking, normal, ridge {_D.ridge:g}, gate {_D.gate:g})",
         {"search": "tracking", "solver": "normal", "ridge": _D.ridge, "gate": _D.gate}),
    ]
    for name, over in variants:
        params = project_params(cfg, n, **over)
        p, c = run_project(x, n_lib, params)
        add(name, p, c, "library = all seen")
    return rows


def _fmt_cost(c: float) -> str:
    return f"{c * 1e3:.2f} ms" if c >= 1e-3 else f"{c * 1e6:.0f} us"


def print_table(cfg: Config, rows, m: int, n: int) -> None:
    n_lib = int(round(LIBRARY_FRACTION * n))
    print(f"\n### {cfg.series}: E = {cfg.E}, tau = {cfg.lag} sample(s), N = knn = {cfg.N}; "
          f"n = {n}, library = first {n_lib}, test = last {n - n_lib}\n")
    print(f"| method | NRMSE test | NRMSE first {m} | wall/step | CPU/step | note |")
    print("|---|---|---|---|---|---|")
    for name, full, first, cost, note in rows:
        f = "-" if full is None else f"{full:.3e}"
        w, c = ("-", "-") if cost is None else (_fmt_cost(cost[0]), _fmt_cost(cost[1]))
        print(f"| {name} | {f} | {first:.3e} | {w} | {c} | {note} |")
    ref = {r[0]: r for r in rows}
    smap_b = ref["pyEDM SMap theta=0, batch, fixed library"]
    smap_o = ref["pyEDM SMap theta=0, online call per step"]
    configs = [("exact/lstsq", ref["project exact search, lstsq, ridge 0"]),
               ("exact/normal", ref["project exact search, normal eq., ridge 0"]),
               ("tracking/normal", ref["project tracking search, normal eq., ridge 0"])]
    print(f"\nNRMSE ratio to pyEDM SMap online (first {m}, same library growth; target <= 1.1): "
          + ", ".join(f"{k} {r[2] / smap_o[2]:.3f}" for k, r in configs))
    print("NRMSE ratio, whole test, project (learning online) / pyEDM SMap batch (fixed "
          "library): " + ", ".join(f"{k} {r[1] / smap_b[1]:.3f}" for k, r in configs))
    print("cost ratio pyEDM SMap online / project's specification (plain numpy; the target "
          ">= 100x was set for the optimised Python it replaced, 5x faster): "
          + "; ".join(f"{k} {smap_o[3][0] / r[3][0]:.0f}x wall, {smap_o[3][1] / r[3][1]:.0f}x CPU"
                      for k, r in configs))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--online-steps", type=int, default=300,
                    help="test steps for the per-step pyEDM calls (default 300)")
    ap.add_argument("--quick", action="store_true", help="shorter series, one config each")
    args = ap.parse_args(argv)
    import pyEDM
    n_lorenz, n_henon = (4000, 2000) if args.quick else (10000, 5000)
    print(f"# One-step prediction benchmark (python {platform.python_version()}, numpy "
          f"{np.__version__}, pyEDM {getattr(pyEDM, '__version__', '?')}, {platform.machine()})")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{os.cpu_count()} CPUs, load average {load:.2f} at the start: wall times scale "
          "with the load, CPU times less so.")
    print("project predictor: online, library holds the whole series (library_size = n), "
          "gate 0, Theiler 0, min_library max(N, 50); it keeps learning over the test part. "
          "Its cost is the specification's (dobcore.predictors, plain numpy, the python "
          "backend), not the compiled kernel's.")
    configs = [Config("Lorenz x (dt = 0.01)", 8, 1, 40), Config("Lorenz x (dt = 0.01)", 3, 8, 16),
               Config("Henon x", 2, 1, 8), Config("Henon x", 3, 1, 16)]
    if args.quick:
        configs = [configs[0], configs[2]]
    data = {"Lorenz x (dt = 0.01)": lorenz_x(n_lorenz), "Henon x": henon_x(n_henon)}
    for cfg in configs:
        x = data[cfg.series]
        rows = run_config(x, cfg, args.online_steps)
        print_table(cfg, rows, min(args.online_steps, x.size - int(round(0.7 * x.size))), x.size)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
