"""``q``, ``N`` and the ridge by rolling-origin one-step prediction on the series itself."""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams
from dobcore.kernel.compiled import kernel_max_q
from dobcore.kernel.compiled import predict_series as compiled_predict_series
from dobcore.predictors import AttractorPredictor, predict_series
from harness.embedding.series import whole, check_series


@dataclass(frozen=True)
class Validation:
    """Rolling-origin one-step prediction error over a grid of (q, N, ridge).

    Attributes
    ----------
    qs, Ns, ridges : tuple
        The grid axes.
    nrmse : ndarray, shape (len(qs), len(Ns), len(ridges))
        RMS one-step error over the scored part divided by the standard deviation of the
        series there; NaN where the combination is not allowed (N < q + 1).
    stderr : ndarray, same shape
        Standard error of ``nrmse`` from its spread over ``n_blocks`` consecutive blocks.
    persistence : float
        NRMSE of d(k+1) = d(k) over the same samples, for scale.
    q, N, ridge : the choice
        Smallest q whose best error is within ``tolerance`` of the overall best, then the
        (N, ridge) of least error at that q.
    tolerance : float
        max(stderr of the best, rel_tol x best, abs_tol).
    start : int
        Index of the first scored sample (predictions of series[start:] are scored).
    base : AttractorParams
        Every other setting of the predictor during the validation.
    """

    qs: tuple
    Ns: tuple
    ridges: tuple
    nrmse: np.ndarray
    stderr: np.ndarray
    persistence: float
    q: int
    N: int
    ridge: float
    best_nrmse: float
    tolerance: float
    start: int
    tau: float
    Ts: float
    base: AttractorParams

    def nrmse_vs_q(self) -> np.ndarray:
        """Best error over (N, ridge) for each q, shape (len(qs),)."""
        return _nanmin(self.nrmse, axis=(1, 2))

    def nrmse_vs_N(self) -> np.ndarray:
        """Error vs N at the chosen q, best over ridge, shape (len(Ns),)."""
        return _nanmin(self.nrmse[self.qs.index(self.q)], axis=1)

    def to_dict(self) -> dict:
        return {"qs": list(self.qs), "Ns": list(self.Ns), "ridges": list(self.ridges),
                "nrmse": _nan_to_none(self.nrmse), "stderr": _nan_to_none(self.stderr),
                "persistence_nrmse": self.persistence, "q": self.q, "N": self.N,
                "ridge": self.ridge, "best_nrmse": self.best_nrmse,
                "tolerance": self.tolerance, "start": self.start, "tau": self.tau}


def _nanmin(a: np.ndarray, axis) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        filled = np.where(np.isnan(a), np.inf, a).min(axis=axis)
    return np.where(np.isinf(filled), np.nan, filled)


def _nan_to_none(a: np.ndarray):
    return [_nan_to_none(v) for v in a] if np.ndim(a) else (float(a) if np.isfinite(a) else None)


def validate_predictor(
    series: Any,
    Ts: float,
    tau: float,
    qs: Sequence[int] = (1, 2, 3, 4, 5),
    Ns: Sequence[int] = (8, 16, 32),
    ridges: Sequence[float] = (1e-3, 1e-2, 1e-1),
    base: AttractorParams | None = None,
    warmup: float = 0.5,
    n_blocks: int = 5,
    rel_tol: float = 0.05,
    abs_tol: float = 1e-4,
    prefer_q: int | None = None,
) -> Validation:
    """Rolling-origin one-step validation of the attractor predictor over (q, N, ridge).

    For every combination the predictor (``base`` with q, tau, N, ridge replaced) runs online
    through the whole series (on the compiled kernel, :func:`_one_step_predictions`), so every
    prediction uses only the samples before it and the library slides as in the controller.
    Predictions of ``series[start:]``, ``start = round(warmup * n)``, are scored.

    The q are ranked by their best error over (N, ridge); every q within
    ``max(stderr, rel_tol * best, abs_tol)`` of the overall best is admissible (``abs_tol`` is
    in units of the series' standard deviation, a floor for near-exact predictions such as a
    sine's, 1e-5; at 1e-3 it also admitted q that forecast a smooth chaotic series 30..50 %
    worse, several block standard errors: Lorenz x q = 2, Mackey-Glass q = 3).
    Among the admissible q the one nearest ``prefer_q`` is chosen (smaller on a tie; the
    smallest admissible q when ``prefer_q`` is None), then the (N, ridge) of least error at
    that q.

    Parameters
    ----------
    series : array_like, shape (n,)
    Ts : float
        Sample time in s.
    tau : float
        Embedding delay in s (a whole multiple of Ts).
    qs, Ns, ridges : sequences
        The grid. Combinations with N < q + 1 are skipped (NaN).
    base : AttractorParams, optional
        The other settings (library_size, theiler, gate, expansion, ...); default
        ``AttractorParams()``. ``min_library`` is lowered if the warm-up is shorter.
    warmup : float
        Fraction of the series before scoring starts, 0 < warmup < 1.
    prefer_q : int, optional
        Tie-break among admissible q, e.g. the dimension false nearest neighbours suggest.
    """
    x = check_series(series)
    qs, Ns, ridges, n_blocks = _check_grid(warmup, n_blocks, qs, Ns, ridges)
    base = base or AttractorParams()
    start, min_library = _warmup_split(x, Ts, tau, qs, Ns, base, warmup, n_blocks)
    nrmse, stderr, persistence = _score_grid(x, Ts, tau, qs, Ns, ridges, base, start,
                                             min_library, n_blocks)
    if not np.isfinite(nrmse).any():
        raise ParameterError("grid", (qs, Ns), "at least one N >= q + 1")
    best_i = np.unravel_index(np.nanargmin(nrmse), nrmse.shape)
    best = float(nrmse[best_i])
    tol = max(float(stderr[best_i]), rel_tol * best, abs_tol)
    per_q = _nanmin(nrmse, axis=(1, 2))
    admissible = [i for i in range(len(qs)) if per_q[i] <= best + tol]
    if prefer_q is None:
        iq = admissible[0]
    else:
        iq = min(admissible, key=lambda i: (abs(qs[i] - prefer_q), qs[i]))
    iN, ir = np.unravel_index(np.nanargmin(nrmse[iq]), nrmse[iq].shape)
    return Validation(qs=qs, Ns=Ns, ridges=ridges, nrmse=nrmse, stderr=stderr,
                      persistence=persistence, q=qs[iq], N=Ns[int(iN)], ridge=ridges[int(ir)],
                      best_nrmse=best, tolerance=tol, start=start, tau=float(tau),
                      Ts=float(Ts), base=base)


def _check_grid(warmup, n_blocks, qs, Ns, ridges):
    """The validation's grid and settings as whole numbers and floats, or ParameterError."""
    if not 0.0 < warmup < 1.0:
        raise ParameterError("warmup", warmup, "a fraction strictly between 0 and 1")
    n_blocks = whole("n_blocks", n_blocks, 2)
    qs = tuple(whole("q", q, 1) for q in qs)
    Ns = tuple(whole("N", N, 2) for N in Ns)
    ridges = tuple(float(r) for r in ridges)
    if not qs or not Ns or not ridges:
        raise ParameterError("grid", (qs, Ns, ridges), "non-empty qs, Ns and ridges")
    return qs, Ns, ridges, n_blocks


def _warmup_split(x, Ts, tau, qs, Ns, base, warmup, n_blocks) -> tuple[int, int]:
    """(first scored sample, min_library): the predictor switches on after min_library points,
    each of which needs a full history; ParameterError when the series is too short."""
    lag = dataclasses.replace(base, q=max(qs), tau=tau).lag_samples(Ts)
    theiler = base.theiler_samples(Ts)
    start = int(round(warmup * x.size))
    first_point = (max(qs) - 1) * lag + theiler + 2
    min_library = max(max(Ns), min(base.min_library, start - first_point - n_blocks))
    if first_point + min_library > start or x.size - start < 4 * n_blocks:
        raise ParameterError(
            "series", f"{x.size} samples",
            f"enough samples for a warm-up of {first_point + max(Ns)} and {4 * n_blocks} "
            f"scored predictions",
            f"too short for q up to {max(qs)}, delay {lag} samples, Theiler window "
            f"{theiler} samples, N up to {max(Ns)}, warm-up fraction {warmup:g}")
    return start, min_library


def _one_step_predictions(params, Ts: float, x: np.ndarray) -> np.ndarray:
    """``out[k]`` predicts ``x[k + 1]``: through the compiled kernel, the one fast implementation
    the controller runs (:func:`dobcore.kernel.compiled.predict_series`), when it is built and takes this
    q; else through the specification (:func:`dobcore.predictors.predict_series`; equal within
    rounding, tests/kernel/test_predict_series.py)."""
    if params.q <= kernel_max_q():
        return np.frombuffer(compiled_predict_series(params, Ts, x), dtype=float)
    return predict_series(AttractorPredictor(params, Ts), x)


def _score_grid(x, Ts, tau, qs, Ns, ridges, base, start, min_library, n_blocks):
    """(nrmse, stderr) over the grid (NaN where N < q + 1) and persistence's NRMSE."""
    target = x[start:]
    scale = float(np.std(target)) or float(np.std(x))
    blocks = np.array_split(np.arange(target.size), n_blocks)
    shape = (len(qs), len(Ns), len(ridges))
    nrmse = np.full(shape, np.nan)
    stderr = np.full(shape, np.nan)
    for (iq, q), (iN, N), (ir, ridge) in itertools.product(enumerate(qs), enumerate(Ns),
                                                            enumerate(ridges)):
        if N < q + 1:
            continue
        params = dataclasses.replace(base, q=q, tau=tau, N=N, ridge=ridge,
                                     min_library=min(min_library, base.library_size))
        out = _one_step_predictions(params, Ts, x)
        nrmse[iq, iN, ir], stderr[iq, iN, ir] = _scores(out[start - 1: -1] - target, scale,
                                                        blocks)
    persistence = float(np.sqrt(np.mean((x[start - 1: -1] - target) ** 2)) / scale)
    return nrmse, stderr, persistence


def _scores(err: np.ndarray, scale: float, blocks) -> tuple[float, float]:
    if not np.all(np.isfinite(err)):
        return math.inf, 0.0
    total = float(np.sqrt(np.mean(err**2)) / scale)
    per_block = np.array([np.sqrt(np.mean(err[b] ** 2)) / scale for b in blocks])
    return total, float(np.std(per_block, ddof=1) / math.sqrt(len(blocks)))
