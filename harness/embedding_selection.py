"""Embedding parameters chosen from a recorded series.

The attractor predictor needs an embedding dimension ``q``, a delay ``tau``, a neighbour count
``N`` and a ridge. The paper picks them by hand; this module picks them from data, and every
analysis returns its curve as well as its choice so that a user can see why:

- the delay from the first minimum of the average mutual information
  (:func:`average_mutual_information`), or from the autocorrelation
  (:func:`autocorrelation_delay`);
- the dimension from false nearest neighbours (:func:`false_nearest_neighbours`, Kennel, Brown
  and Abarbanel 1992) and from Cao's E1/E2 (:func:`cao_embedding`, Cao 1997);
- ``q``, ``N`` and the ridge by rolling-origin one-step prediction on the series itself
  (:func:`validate_predictor`): the predictor runs online through the series exactly as it
  would in the controller (the compiled kernel, :func:`dobcore.compiled.predict_series`; the
  specification :func:`dobcore.predictors.predict_series` where the kernel is not built), every
  prediction uses only the past, and the predictions after a warm-up are scored;
- :func:`recommend` chains them and returns a :class:`Recommendation` whose ``to_toml()``
  fragment has :class:`dobcore.params.AttractorParams` field names as keys.

Delays are whole numbers of samples inside this module (``lag``); the seconds a user sees are
``tau = lag * Ts``. Delay vectors are those of :func:`dobcore.embedding.delay_embed` (newest
first, eq. 2). Bad inputs (NaN, a constant series, a series too short for the requested
dimension and delay) raise :class:`dobcore.errors.ParameterError`.

Numpy and scipy only.

Examples
--------
>>> import numpy as np
>>> x = np.sin(2 * np.pi * np.arange(2000) / 100)      # 100 samples a period
>>> mi = average_mutual_information(x, max_lag=60, Ts=0.01)
>>> mi.lag, mi.tau                                     # a quarter period
(25, 0.25)
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.spatial import cKDTree

from dobcore.embedding import delay_embed
from dobcore.errors import ParameterError
from dobcore.params import AttractorParams
from dobcore.compiled import kernel_max_q
from dobcore.compiled import predict_series as compiled_predict_series
from dobcore.predictors import AttractorPredictor, predict_series

__all__ = [
    "MutualInformation",
    "Autocorrelation",
    "FalseNearestNeighbours",
    "CaoResult",
    "Validation",
    "Recommendation",
    "DelayCandidate",
    "MI_BANDWIDTH",
    "DELAY_FACTOR",
    "DELAY_MARGIN",
    "MAP_LIKE_SAMPLES",
    "check_series",
    "average_mutual_information",
    "autocorrelation_delay",
    "false_nearest_neighbours",
    "cao_embedding",
    "validate_predictor",
    "recommend",
    "default_base",
    "validation_base",
]


# ---------------------------------------------------------------------------------------------
# Input checks
# ---------------------------------------------------------------------------------------------
def check_series(series: Any, name: str = "series", min_length: int = 16) -> np.ndarray:
    """Return ``series`` as a finite, non-constant 1-D float array, or raise ParameterError.

    Parameters
    ----------
    series : array_like, shape (n,)
    name : str
        How the messages call the series (e.g. ``"column d_est1"``).
    min_length : int
        Fewest samples accepted.
    """
    x = np.asarray(series, dtype=float)
    if x.ndim != 1:
        raise ParameterError(name, f"array of shape {x.shape}", "a one-dimensional series")
    if x.size < min_length:
        raise ParameterError(name, f"{x.size} samples", f"at least {min_length} samples")
    bad = ~np.isfinite(x)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ParameterError(
            name, f"{int(bad.sum())} NaN or infinite value(s), the first at sample {first}",
            "finite numbers only", "remove or interpolate them first")
    if float(np.ptp(x)) <= 1e-12 * max(1.0, float(np.max(np.abs(x)))):
        raise ParameterError(name, f"constant at {x[0]:.6g}", "a series that varies",
                             "a constant series has no attractor to reconstruct")
    return x


def _whole(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < low:
        raise ParameterError(name, value, f"a whole number >= {low}")
    return int(value)


def _check_length_for(x: np.ndarray, dim: int, lag: int, points: int, extra: int = 0,
                      name: str = "series") -> None:
    """Refuse a series too short for delay vectors of ``dim`` (+ ``extra`` added coordinates)
    at ``lag`` samples with ``points`` of them."""
    span = (dim + extra - 1) * lag
    need = span + points
    if x.size < need:
        raise ParameterError(
            name, f"{x.size} samples",
            f"at least {need} samples for dimension {dim} and delay {lag} samples",
            f"too short: the analysis embeds {dim + extra} coordinates spanning {span + 1} "
            f"samples and needs {points} delay vectors")


#: Default blur of the mutual information's joint histogram, in standard deviations of the
#: series (see :func:`average_mutual_information`).
MI_BANDWIDTH = 0.08


def _default_max_lag(n: int) -> int:
    return int(max(2, min(n // 10, 1000)))


def _seconds(lag: int, Ts: float) -> float:
    return float(round(lag * Ts, 12))


def _first_local_minimum(y: np.ndarray) -> int | None:
    """First index k >= 1 with y[k-1] > y[k] <= y[k+1]; None if there is none."""
    for k in range(1, y.size - 1):
        if y[k - 1] > y[k] <= y[k + 1]:
            return k
    return None


# ---------------------------------------------------------------------------------------------
# Delay: average mutual information and autocorrelation
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MutualInformation:
    """Average mutual information I(lag) between x[t] and x[t + lag], in nats.

    Attributes
    ----------
    lags : ndarray of int, shape (max_lag + 1,)
        0 .. max_lag samples.
    ami : ndarray, shape (max_lag + 1,)
        The curve, in nats.
    lag : int
        Chosen delay in samples; ``tau`` is the same in seconds.
    method : str
        The rule that produced ``lag``.
    """

    lags: np.ndarray
    ami: np.ndarray
    lag: int
    Ts: float
    method: str
    bins: int
    smoothing: float

    @property
    def tau(self) -> float:
        """Chosen delay in seconds."""
        return _seconds(self.lag, self.Ts)

    def to_dict(self) -> dict:
        return {"lags": self.lags.tolist(), "ami_nats": self.ami.tolist(), "lag": self.lag,
                "tau": self.tau, "method": self.method, "bins": self.bins,
                "smoothing_bins": self.smoothing}


def average_mutual_information(
    series: Any,
    max_lag: int | None = None,
    bins: int = 64,
    smoothing: float | None = None,
    Ts: float = 1.0,
    bandwidth: float = MI_BANDWIDTH,
) -> MutualInformation:
    """Average mutual information of the series with itself delayed, and its first minimum.

    The joint density of (x[t], x[t + lag]) is a ``bins`` x ``bins`` equal-width histogram over
    the range of the series, blurred by a Gaussian (a kernel estimate on a grid) whose standard
    deviation is ``bandwidth`` times the series' standard deviation (``smoothing``, in boxes,
    overrides it). Without the blur, a plain histogram of a smooth deterministic signal (a
    sampled sine) gives a jagged curve whose first minimum is an artefact of the boxes; a blur
    fixed in boxes instead is wider, in the series' own units, on a series with long tails
    (Lorenz x spans 5 standard deviations, a sine 2.8) and moves its minimum later (Lorenz x
    at dt = 0.01: lag 22 with 1.5 boxes, 18 with 0.08 std, 16 with no blur). The delay is
    the first local minimum of I(lag) (Fraser and Swinney); if there is none up to
    ``max_lag``, the first lag where I has fallen to I(0)/e, and failing that ``max_lag``.

    Parameters
    ----------
    series : array_like, shape (n,)
    max_lag : int, optional
        Largest delay examined, in samples (default ``min(n // 10, 1000)``, at least 2).
    bins : int
        Histogram boxes per axis (>= 4).
    smoothing : float, optional
        Standard deviation of the blur in boxes (0 for a plain histogram); default from
        ``bandwidth``.
    Ts : float
        Sample time in s, only to express the choice in seconds (``tau``).
    bandwidth : float
        Standard deviation of the blur in units of the series' standard deviation (>= 0;
        default :data:`MI_BANDWIDTH`: the smallest round value that puts the minimum of a
        sampled sine at its quarter period for every period and phase of the tests, 0.06
        does not).

    Returns
    -------
    MutualInformation
    """
    x = check_series(series)
    max_lag = _default_max_lag(x.size) if max_lag is None else _whole("max_lag", max_lag, 1)
    bins = _whole("bins", bins, 4)
    if x.size - max_lag < 32:
        raise ParameterError("max_lag", max_lag, f"<= n - 32 = {x.size - 32} samples",
                             f"the series has {x.size} samples")
    lo, hi = float(x.min()), float(x.max())
    if smoothing is None:
        if not (isinstance(bandwidth, (int, float)) and math.isfinite(bandwidth)
                and bandwidth >= 0):
            raise ParameterError("bandwidth", bandwidth, "a finite number >= 0 (in standard "
                                 "deviations of the series)")
        smoothing = float(bandwidth) * float(np.std(x)) * bins / (hi - lo)
    elif not (isinstance(smoothing, (int, float)) and math.isfinite(smoothing)
              and smoothing >= 0):
        raise ParameterError("smoothing", smoothing, "a finite number of boxes >= 0")
    codes = np.minimum(((x - lo) / (hi - lo) * bins).astype(np.int64), bins - 1)
    ami = np.empty(max_lag + 1)
    for lag in range(max_lag + 1):
        joint = np.bincount(codes[: x.size - lag] * bins + codes[lag:], minlength=bins * bins)
        joint = joint.reshape(bins, bins).astype(float)
        if smoothing > 0:
            joint = gaussian_filter(joint, smoothing, mode="constant")
        joint /= joint.sum()
        outer = np.outer(joint.sum(axis=1), joint.sum(axis=0))
        nz = joint > 1e-300
        ami[lag] = float(np.sum(joint[nz] * np.log(joint[nz] / outer[nz])))
    k = _first_local_minimum(ami)
    if k is not None:
        method = "first local minimum of the mutual information"
    else:
        below = np.flatnonzero(ami[1:] <= ami[0] / math.e)
        if below.size:
            k, method = int(below[0]) + 1, "no minimum up to max_lag: first lag with I <= I(0)/e"
        else:
            k, method = max_lag, "no minimum and no drop to I(0)/e up to max_lag: max_lag"
    return MutualInformation(lags=np.arange(max_lag + 1), ami=ami, lag=int(k), Ts=float(Ts),
                             method=method, bins=bins, smoothing=float(smoothing))


@dataclass(frozen=True)
class Autocorrelation:
    """Autocorrelation r(lag) (biased estimator, r(0) = 1) and the delay it suggests."""

    lags: np.ndarray
    acf: np.ndarray
    lag: int
    Ts: float
    criterion: str
    method: str

    @property
    def tau(self) -> float:
        """Chosen delay in seconds."""
        return _seconds(self.lag, self.Ts)

    def to_dict(self) -> dict:
        return {"lags": self.lags.tolist(), "acf": self.acf.tolist(), "lag": self.lag,
                "tau": self.tau, "criterion": self.criterion, "method": self.method}


def autocorrelation_delay(
    series: Any, max_lag: int | None = None, criterion: str = "zero", Ts: float = 1.0
) -> Autocorrelation:
    """Delay from the autocorrelation function.

    ``criterion="zero"``: the first lag with r(lag) <= 0 (a quarter period for a sine);
    ``criterion="1/e"``: the first lag with r(lag) <= 1/e. If the criterion is not met up to
    ``max_lag``, the first local minimum of r, and failing that ``max_lag``.
    """
    if criterion not in ("zero", "1/e"):
        raise ParameterError("criterion", criterion, "one of zero, 1/e")
    x = check_series(series)
    max_lag = _default_max_lag(x.size) if max_lag is None else _whole("max_lag", max_lag, 1)
    if max_lag >= x.size - 1:
        raise ParameterError("max_lag", max_lag, f"< n - 1 = {x.size - 1} samples")
    xc = x - x.mean()
    nfft = 1 << int(math.ceil(math.log2(2 * x.size)))
    spec = np.fft.rfft(xc, nfft)
    acov = np.fft.irfft(spec * np.conj(spec), nfft)[: max_lag + 1]
    acf = acov / acov[0]
    level = 0.0 if criterion == "zero" else 1.0 / math.e
    hit = np.flatnonzero(acf[1:] <= level)
    if hit.size:
        k, method = int(hit[0]) + 1, f"first lag with r <= {'0' if level == 0 else '1/e'}"
    else:
        k = _first_local_minimum(acf)
        if k is not None:
            method = "criterion not met up to max_lag: first local minimum of r"
        else:
            k, method = max_lag, "criterion not met and no minimum up to max_lag: max_lag"
    return Autocorrelation(lags=np.arange(max_lag + 1), acf=acf, lag=int(k), Ts=float(Ts),
                           criterion=criterion, method=method)


# ---------------------------------------------------------------------------------------------
# Dimension: false nearest neighbours and Cao
# ---------------------------------------------------------------------------------------------
def _nearest_valid(points: np.ndarray, query: np.ndarray, theiler: int, p: float,
                   zero: float):
    """Nearest neighbour of each row ``query`` of ``points`` among all rows more than
    ``theiler`` samples away in time and farther than ``zero`` (repeats of the same state say
    nothing about the dimension).

    Returns (index, distance) aligned with ``query``; index -1 where there is none.
    """
    n = points.shape[0]
    tree = cKDTree(points)
    nn = np.full(query.size, -1, dtype=np.int64)
    dist = np.full(query.size, np.inf)
    todo = np.arange(query.size)
    k = min(n, 2 * theiler + 10)
    while todo.size:
        rows_q = query[todo]
        d, j = tree.query(points[rows_q], k=k, p=p)
        d, j = d.reshape(todo.size, -1), j.reshape(todo.size, -1)
        ok = (j < n) & (np.abs(j - rows_q[:, None]) > theiler) & (d > zero)
        has = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        rows = np.flatnonzero(has)
        nn[todo[rows]] = j[rows, first[rows]]
        dist[todo[rows]] = d[rows, first[rows]]
        todo = todo[~has]
        if k >= n:
            break
        k = min(n, 4 * k)
    return nn, dist


def _query_rows(n: int, max_points: int) -> np.ndarray:
    """All of 0 .. n-1, or ``max_points`` of them evenly spread."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).astype(np.int64))


@dataclass(frozen=True)
class FalseNearestNeighbours:
    """Fraction of false nearest neighbours vs embedding dimension (Kennel et al. 1992).

    Attributes
    ----------
    dims : ndarray of int
        1 .. max_dim.
    fraction : ndarray
        Fraction of points whose nearest neighbour is false by either test.
    fraction_distance, fraction_size : ndarray
        The first test (distance ratio > ``rtol``) and the second (distance in d+1 dimensions
        > ``atol`` x the standard deviation of the series) alone.
    dim : int
        First dimension with ``fraction <= threshold`` (see ``method``).
    """

    dims: np.ndarray
    fraction: np.ndarray
    fraction_distance: np.ndarray
    fraction_size: np.ndarray
    dim: int
    lag: int
    rtol: float
    atol: float
    threshold: float
    method: str

    def to_dict(self) -> dict:
        return {"dims": self.dims.tolist(), "fraction": self.fraction.tolist(),
                "fraction_distance": self.fraction_distance.tolist(),
                "fraction_size": self.fraction_size.tolist(), "dim": self.dim,
                "lag": self.lag, "rtol": self.rtol, "atol": self.atol,
                "threshold": self.threshold, "method": self.method}


def false_nearest_neighbours(
    series: Any,
    lag: int,
    max_dim: int = 8,
    rtol: float = 15.0,
    atol: float = 2.0,
    theiler: int | None = None,
    threshold: float = 0.01,
    max_points: int = 5000,
) -> FalseNearestNeighbours:
    """False nearest neighbours for dimensions 1 .. max_dim at delay ``lag`` samples.

    At dimension d the nearest neighbour of each delay vector (Euclidean, outside a Theiler
    window of ``theiler`` samples, default ``lag``) is false when adding the coordinate
    x[t - d lag] stretches the distance R_d by more than ``rtol`` (|dx| / R_d > rtol), or makes
    the distance in d+1 dimensions exceed ``atol`` times the standard deviation of the series.
    Only points that exist in d+1 dimensions are used; their neighbours are searched among
    all of them, for at most ``max_points`` of them evenly spread in time (bounding the cost).

    The chosen dimension is the first whose fraction is at most ``threshold``; if none is, the
    dimension of the smallest fraction (``method`` says which).
    """
    x = check_series(series)
    lag = _whole("lag", lag, 1)
    max_dim = _whole("max_dim", max_dim, 1)
    theiler = lag if theiler is None else _whole("theiler", theiler, 0)
    _check_length_for(x, max_dim, lag, points=2 * theiler + 32, extra=1)
    r_a = float(np.std(x))
    zero = 1e-9 * float(np.ptp(x))
    dims = np.arange(1, max_dim + 1)
    frac, frac_r, frac_a = (np.empty(max_dim) for _ in range(3))
    for i, d in enumerate(dims):
        emb = delay_embed(x, int(d), lag)[lag:]   # times t = d lag .. n-1, as in d+1 dimensions
        extra = x[: x.size - d * lag]              # x[t - d lag] at those times
        query = _query_rows(emb.shape[0], max_points)
        nn, dist = _nearest_valid(emb, query, theiler, 2, zero)
        ok = nn >= 0
        if not ok.any():
            raise ParameterError("series", f"{x.size} samples",
                                 "enough distinct states for a nearest neighbour",
                                 f"none found at dimension {d}")
        dx = np.abs(extra[query[ok]] - extra[nn[ok]])
        r_d = dist[ok]
        test_r = dx / r_d > rtol
        test_a = np.sqrt(r_d**2 + dx**2) / r_a > atol
        frac_r[i], frac_a[i] = float(np.mean(test_r)), float(np.mean(test_a))
        frac[i] = float(np.mean(test_r | test_a))
    below = np.flatnonzero(frac <= threshold)
    if below.size:
        dim, method = int(dims[below[0]]), f"first dimension with a fraction <= {threshold:g}"
    else:
        dim = int(dims[np.argmin(frac)])
        method = f"no dimension reached {threshold:g}: the dimension of the smallest fraction"
    return FalseNearestNeighbours(dims=dims, fraction=frac, fraction_distance=frac_r,
                                  fraction_size=frac_a, dim=dim, lag=lag, rtol=float(rtol),
                                  atol=float(atol), threshold=float(threshold), method=method)


@dataclass(frozen=True)
class CaoResult:
    """Cao's (1997) E1(d) and E2(d), d = 1 .. max_dim.

    E1(d) = E(d+1) / E(d) levels off near 1 once d is a sufficient dimension: ``dim`` is the
    first d with E1(d) >= ``threshold``. E2(d) stays near 1 for every d on a random series and
    departs from 1 for some d on a deterministic one: ``deterministic`` is whether any
    |E2 - 1| exceeds 0.1.
    """

    dims: np.ndarray
    E1: np.ndarray
    E2: np.ndarray
    dim: int
    lag: int
    threshold: float
    deterministic: bool
    method: str

    def to_dict(self) -> dict:
        return {"dims": self.dims.tolist(), "E1": self.E1.tolist(), "E2": self.E2.tolist(),
                "dim": self.dim, "lag": self.lag, "threshold": self.threshold,
                "deterministic": self.deterministic, "method": self.method}


def cao_embedding(
    series: Any,
    lag: int,
    max_dim: int = 8,
    theiler: int | None = None,
    threshold: float = 0.9,
    max_points: int = 5000,
) -> CaoResult:
    """Cao's method: E1 and E2 vs dimension, with maximum-norm nearest neighbours.

    For each d, a(i, d) = |y_i(d+1) - y_n(d+1)|_inf / |y_i(d) - y_n(d)|_inf, n the nearest
    neighbour of i in d dimensions (outside a Theiler window of ``theiler`` samples, default
    ``lag``, at a non-zero distance); E(d) is the mean of a(i, d) and E*(d) the mean of
    |x_i - x_n| over the coordinate that d+1 adds. E1(d) = E(d+1)/E(d), E2(d) = E*(d+1)/E*(d).
    All dimensions use the same points (those that exist in max_dim + 2 dimensions), at most
    ``max_points`` of them evenly spread in time as queries.
    """
    x = check_series(series)
    lag = _whole("lag", lag, 1)
    max_dim = _whole("max_dim", max_dim, 1)
    theiler = lag if theiler is None else _whole("theiler", theiler, 0)
    _check_length_for(x, max_dim, lag, points=2 * theiler + 32, extra=2)
    zero = 1e-9 * float(np.ptp(x))
    n_common = x.size - (max_dim + 1) * lag
    query = _query_rows(n_common, max_points)
    E = np.empty(max_dim + 1)
    E_star = np.empty(max_dim + 1)
    for i, d in enumerate(range(1, max_dim + 2)):
        emb = delay_embed(x, d, lag)[-n_common:]
        extra = x[x.size - n_common - d * lag: x.size - d * lag]   # x[t - d lag]
        nn, dist = _nearest_valid(emb, query, theiler, np.inf, zero)
        ok = nn >= 0
        if not ok.any():
            raise ParameterError("series", f"{x.size} samples",
                                 "enough distinct states for a nearest neighbour",
                                 f"none found at dimension {d}")
        dx = np.abs(extra[query[ok]] - extra[nn[ok]])
        E[i] = float(np.mean(np.maximum(dist[ok], dx) / dist[ok]))
        E_star[i] = float(np.mean(dx))
    E1 = E[1:] / E[:-1]
    E2 = np.divide(E_star[1:], E_star[:-1], out=np.ones(max_dim), where=E_star[:-1] > 0)
    dims = np.arange(1, max_dim + 1)
    hit = np.flatnonzero(E1 >= threshold)
    if hit.size:
        dim, method = int(dims[hit[0]]), f"first dimension with E1 >= {threshold:g}"
    else:
        dim, method = int(dims[np.argmax(E1)]), f"E1 never reached {threshold:g}: its maximum"
    return CaoResult(dims=dims, E1=E1, E2=E2, dim=dim, lag=lag, threshold=float(threshold),
                     deterministic=bool(np.any(np.abs(E2 - 1.0) > 0.1)), method=method)


# ---------------------------------------------------------------------------------------------
# q, N and ridge: rolling-origin one-step validation
# ---------------------------------------------------------------------------------------------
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
    n_blocks = _whole("n_blocks", n_blocks, 2)
    qs = tuple(_whole("q", q, 1) for q in qs)
    Ns = tuple(_whole("N", N, 2) for N in Ns)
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
    the controller runs (:func:`dobcore.compiled.predict_series`), when it is built and takes this
    q; else through the specification (:func:`dobcore.predictors.predict_series`; equal within
    rounding, tests/test_kernel_predict_series.py)."""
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


# ---------------------------------------------------------------------------------------------
# All together
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DelayCandidate:
    """One delay tried by :func:`recommend`: the rule that gave it, its dimension suggestions
    and its screening validation (best one-step NRMSE over q at one N and ridge).

    Attributes
    ----------
    rule : str
        One of the values of :data:`DELAY_RULES`.
    lag : int
        The delay in samples.
    fnn_dim, cao_dim : int
        What false nearest neighbours and Cao's E1 suggest at this delay.
    nrmse : float
        Best screening NRMSE over q (NaN when there was no screening).
    q : int
        The q of that error (0 when there was no screening).
    """

    rule: str
    lag: int
    fnn_dim: int
    cao_dim: int
    nrmse: float = math.nan
    q: int = 0

    def to_dict(self) -> dict:
        return {"rule": self.rule, "lag": self.lag, "fnn_dim": self.fnn_dim,
                "cao_dim": self.cao_dim,
                "nrmse": self.nrmse if math.isfinite(self.nrmse) else None, "q": self.q}


@dataclass(frozen=True)
class Recommendation:
    """Embedding parameters chosen from a series, with the analyses behind them.

    Attributes
    ----------
    params : AttractorParams
        The recommended predictor settings, validated against ``Ts``.
    q, lag, tau, N, ridge
        The chosen values (``lag`` in samples, ``tau`` = lag x Ts in s).
    mutual_information, autocorrelation, fnn, cao, validation
        The analyses (``validation`` is None when it was skipped; ``fnn`` and ``cao`` at the
        chosen delay).
    notes : tuple of str
        Why each value was chosen, in words.
    delay_rule : str
        The rule whose delay was kept (see :class:`DelayCandidate`).
    delay_candidates : tuple of DelayCandidate
        Every delay tried, the primary rule's first.
    nrmse, persistence : float
        One-step NRMSE of ``params`` exactly as they run (gate included) on the validation's
        scored samples, and that of persistence d(k+1) = d(k) (what feeding back the DOB
        estimate does) there; NaN without validation.
    helps : bool (property)
        Whether the predictor helps: ``nrmse < (1 - HELPS_MARGIN) persistence`` as it runs
        (True without a validation, when there is no figure to say otherwise). When it does not, the
        recommendation is the DOB estimate (``predictor``).
    """

    Ts: float
    params: AttractorParams
    lag: int
    mutual_information: MutualInformation
    autocorrelation: Autocorrelation
    fnn: FalseNearestNeighbours
    cao: CaoResult
    validation: Validation | None
    notes: tuple
    delay_rule: str = "mutual information"
    delay_candidates: tuple = ()
    nrmse: float = math.nan
    persistence: float = math.nan

    @property
    def q(self) -> int:
        return self.params.q

    @property
    def tau(self) -> float:
        return self.params.tau

    @property
    def N(self) -> int:
        return self.params.N

    @property
    def ridge(self) -> float:
        return self.params.ridge

    @property
    def helps(self) -> bool:
        if not (math.isfinite(self.nrmse) and math.isfinite(self.persistence)):
            return True
        return self.nrmse < (1.0 - HELPS_MARGIN) * self.persistence

    @property
    def predictor(self) -> str:
        """What the recommendation runs: ``"attractor"`` when :attr:`helps`, else
        ``"estimate"`` (the DOB estimate fed back: persistence)."""
        return "attractor" if self.helps else "estimate"

    def to_dict(self) -> dict:
        """Everything, JSON-ready: the choice, the settings, the curves and the notes."""
        return {
            "Ts": self.Ts,
            "choice": {"q": self.q, "tau": self.tau, "lag_samples": self.lag, "N": self.N,
                       "ridge": self.ridge, "delay_rule": self.delay_rule,
                       "nrmse": _finite_or_none(self.nrmse),
                       "persistence_nrmse": _finite_or_none(self.persistence),
                       "helps": self.helps, "predictor": self.predictor},
            "predictor": dataclasses.asdict(self.params),
            "notes": list(self.notes),
            "delay_candidates": [c.to_dict() for c in self.delay_candidates],
            "mutual_information": self.mutual_information.to_dict(),
            "autocorrelation": self.autocorrelation.to_dict(),
            "false_nearest_neighbours": self.fnn.to_dict(),
            "cao": self.cao.to_dict(),
            "validation": None if self.validation is None else self.validation.to_dict(),
        }

    def to_json(self, indent: int = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    def to_toml(self, table: str = "predictor") -> str:
        """A TOML fragment: ``[predictor]`` with every AttractorParams field as a key."""
        lines = [f"# Embedding chosen from data (Ts = {self.Ts:g} s) by harness.embedding_selection."]
        lines += [f"# {note}" for note in self.notes]
        lines.append(f"[{table}]")
        for f in dataclasses.fields(self.params):
            lines.append(f"{f.name} = {_toml_value(getattr(self.params, f.name))}")
        return "\n".join(lines) + "\n"


def _finite_or_none(v: float):
    return float(v) if math.isfinite(v) else None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else
                                                  ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"no TOML form for {v!r}")


#: A delay from a fallback rule replaces the primary rule's only when its screening NRMSE is
#: below the primary's divided by DELAY_FACTOR and below it by more than DELAY_MARGIN (in
#: standard deviations of the series): on a smooth flow most delays forecast one step well
#: (Lorenz x at dt = 0.01: 0.0023 at the mutual information's 17 samples, 0.009 at the
#: autocorrelation's 1/e time, 31), and there the geometric delay is kept; on a map the mutual
#: information's first minimum can be noise (Henon x: lag 20, NRMSE 0.28, against 0.005 at
#: one sample).
DELAY_FACTOR = 2.0
DELAY_MARGIN = 0.002
#: Samples within which the autocorrelation falls to 1/e on a map-like series (a map, or a
#: flow sampled about as slowly as it decorrelates). One sample used to be tried as a delay
#: only there; it is now tried on every series (each delay screened against lag 1), and this
#: stays for callers that read it.
MAP_LIKE_SAMPLES = 2
#: The delay rules, in the order they are tried (the first is ``delay_method``'s).
DELAY_RULES = {"mi": "mutual information", "acf": "autocorrelation zero",
               "mi-plain": "mutual information, plain histogram",
               "acf-1/e": "autocorrelation 1/e", "one": "one sample"}


def default_base(Ts: float) -> AttractorParams:
    """The production predictor's settings (``AttractorParams()``, read when called) with the
    Theiler window rounded to a whole number of samples of ``Ts`` s (so that any Ts works,
    e.g. Ts = 1 for a map)."""
    base = AttractorParams()
    w = max(0, int(round(base.theiler / Ts)))
    return dataclasses.replace(base, theiler=float(round(w * Ts, 12)))


def validation_base(base: AttractorParams) -> AttractorParams:
    """The settings the grid is scored with: ``base`` with its distance gate off.

    The gate falls back to persistence where the neighbours are far, more often the higher
    q (the library is sparser there), so a gated score measures the fallback as much as the
    embedding and pushes q down (Lorenz x: q = 2 with the gate 0.1, 3 without). The choice
    keeps ``base``'s gate, and :attr:`Recommendation.nrmse` scores the choice with it.
    """
    return dataclasses.replace(base, gate=0.0)


def _delay_candidates(x, mi, ac_zero, ac_e, delay_method: str, fallback: bool):
    """(rule key, lag) to try: the primary rule's first, then the fallbacks (the mutual
    information without the blur, whose first minimum the blur can wash out on a short series:
    Lorenz x over 30 time units, 17 samples plain and 28 blurred for some starts; the
    autocorrelation's 1/e time; one sample, always: every delay is screened by its one-step
    skill against lag 1), no repeats."""
    keys = [delay_method]
    if fallback:
        keys += ["mi-plain", "acf-1/e", "one"]
    lags = {"mi": mi.lag, "acf": ac_zero.lag, "acf-1/e": ac_e.lag, "one": 1}
    if "mi-plain" in keys:
        lags["mi-plain"] = average_mutual_information(x, max_lag=int(mi.lags[-1]),
                                                      bandwidth=0.0).lag
    out, seen = [], set()
    for key in keys:
        if lags[key] not in seen:
            seen.add(lags[key])
            out.append((key, int(lags[key])))
    return out


def _geometry(x, lag: int, max_dim: int):
    return false_nearest_neighbours(x, lag, max_dim=max_dim), cao_embedding(x, lag, max_dim=max_dim)


def _screen(seg, Ts, lag, fnn, cao, max_dim, Ns, ridges, base, warmup):
    """Best NRMSE over q = 1 .. the larger suggestion + 1 at the middle N and ridge."""
    hi = max(fnn.dim, cao.dim)
    val = validate_predictor(seg, Ts, _seconds(lag, Ts), qs=tuple(range(1, min(max_dim, hi + 1) + 1)),
                             Ns=(sorted(Ns)[len(Ns) // 2],), ridges=(sorted(ridges)[len(ridges) // 2],),
                             base=base, warmup=warmup)
    per_q = val.nrmse_vs_q()
    return float(np.nanmin(per_q)), int(val.qs[int(np.nanargmin(per_q))])


def _choose_delay(x, seg, Ts, tried, max_dim, Ns, ridges, base, warmup, screen: bool):
    """Geometry (and, when ``screen`` and there are several, a screening validation) of each
    tried delay; returns (kept candidate, its fnn, its cao, every candidate).

    A delay too long for the series is left out (the primary's too: a 200-sample sine's mutual
    information minimum of 20 samples at dimension 8); when none fits, the primary's error is
    raised."""
    cands, geo, first_error = [], {}, None
    for key, lag in tried:
        try:
            fnn, cao = _geometry(x, lag, max_dim)
        except ParameterError as exc:
            first_error = first_error or exc
            continue
        geo[lag] = (fnn, cao)
        cands.append(DelayCandidate(DELAY_RULES[key], lag, fnn.dim, cao.dim))
    if not cands:
        raise first_error
    if screen and len(cands) > 1:
        scored = []
        for c in cands:
            try:
                err, q = _screen(seg, Ts, c.lag, *geo[c.lag], max_dim, Ns, ridges, base, warmup)
            except ParameterError:
                err, q = math.inf, 0
            scored.append(dataclasses.replace(c, nrmse=err, q=q))
        cands = scored
    kept = cands[0]
    for c in cands[1:]:
        if c.nrmse * DELAY_FACTOR < kept.nrmse and c.nrmse + DELAY_MARGIN < kept.nrmse:
            kept = c
    return kept, geo[kept.lag][0], geo[kept.lag][1], tuple(cands)


def _delay_note(kept, cands, Ts, mi, ac) -> str:
    head = f"tau = {_seconds(kept.lag, Ts):g} s ({kept.lag} samples) by the {kept.rule}"
    if kept.rule == "mutual information":
        head += f" ({mi.method})"
    elif kept.rule == "autocorrelation zero":
        head += f" ({ac.method})"
    if len(cands) == 1:
        return head + f"; the mutual information gives {mi.lag} samples, the " \
                      f"autocorrelation's zero {ac.lag}"
    tried = ", ".join(f"{c.rule} {c.lag} samples: {c.nrmse:.3g} (q = {c.q})" for c in cands)
    why = ("kept: no other delay forecast better by a factor "
           f"{DELAY_FACTOR:g} and {DELAY_MARGIN:g}") if kept is cands[0] else \
        f"it forecast better than the {cands[0].rule} by more than a factor {DELAY_FACTOR:g}"
    return f"{head}; screening one-step NRMSE (best over q) {tried}; {why}"


def recommend(
    series: Any,
    Ts: float,
    *,
    base: AttractorParams | None = None,
    max_lag: int | None = None,
    delay_method: str = "mi",
    delay_fallback: bool = True,
    max_dim: int = 8,
    qs: Sequence[int] | None = None,
    Ns: Sequence[int] = (8, 16, 32),
    ridges: Sequence[float] = (1e-3, 1e-2, 1e-1),
    validate: bool = True,
    choose_gate: bool = False,
    warmup: float = 0.5,
    max_validation_samples: int = 20000,
    name: str = "series",
) -> Recommendation:
    """Choose q, tau, N and ridge for the attractor predictor from a recorded series.

    1. The delay from the first minimum of the mutual information (``delay_method="mi"``) or
       the first zero of the autocorrelation (``"acf"``). With ``delay_fallback`` and
       ``validate``, the plain-histogram mutual information's first minimum, the
       autocorrelation's 1/e time and one sample (every series: the delay is screened by its
       one-step skill against lag 1) are tried too: each delay's
       q range (below) is screened by one-step validation at the middle N and ridge, and a
       fallback replaces the primary delay only when it forecasts better by a factor
       :data:`DELAY_FACTOR` and by more than :data:`DELAY_MARGIN` (a spurious first minimum
       of the mutual information, as on a map). The notes and ``delay_rule`` say which won.
    2. False nearest neighbours and Cao's E1 at that delay suggest a dimension each.
    3. If ``validate``, rolling-origin one-step validation over ``qs`` (default 1 .. the
       larger suggestion + 1, at most ``max_dim``), ``Ns`` and ``ridges`` picks q, N and the
       ridge, scored with :func:`validation_base` (``base`` with the gate off). Validation
       decides which q are admissible (within its tolerance of the best); among them the one
       nearest the smaller geometric suggestion wins, and a q below that suggestion is
       raised to it unless it forecasts better by a factor :data:`DELAY_FACTOR`
       (:func:`_geometric_floor`). Below the geometric dimension a
       one-step error can look small on a smooth series although the reconstruction is not
       an embedding (two branches of the orbit share a delay vector), which is fragile in
       closed loop; above it, sparse neighbours cost accuracy. The choice is then scored once
       with ``base`` as it runs (gate included): :attr:`Recommendation.nrmse` beside
       :attr:`Recommendation.persistence`; when it is not below persistence's the
       recommendation is the estimate (:attr:`Recommendation.predictor`). On a series too
       short to fill ``base.min_library`` the recommendation lowers it to what the validation
       ran with (:func:`_fillable`). Without validation q is the larger suggestion, N
       and ridge from ``base``.

    Parameters
    ----------
    series : array_like, shape (n,)
        The recorded disturbance (or any scalar series), sampled every ``Ts`` seconds.
    Ts : float
        Sample time in s.
    base : AttractorParams, optional
        Settings that are not chosen here (library_size, theiler, gate, expansion, ...);
        default :func:`default_base` (the production predictor's).
    choose_gate : bool
        Also choose the gate and the neighbour search as they run (:func:`_choose_as_run`:
        ``base``'s, the gate off, the exact search, both; another than ``base``'s only when it
        forecasts better by more than :data:`AS_RUN_GAIN`). ``attractor-dob embed`` does; the
        ``auto`` predictor keeps the run's own (its closed-loop trial judges them).
    max_validation_samples : int
        The validation runs on at most this many of the newest samples (its cost is one
        online pass of the predictor per grid point).
    name : str
        How error messages call the series.

    Returns
    -------
    Recommendation
    """
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) \
            or Ts <= 0:
        raise ParameterError("Ts", Ts, "a finite number of seconds > 0")
    if delay_method not in ("mi", "acf"):
        raise ParameterError("delay_method", delay_method, "one of mi, acf")
    x = check_series(series, name=name)
    base = base or default_base(Ts)
    mi = average_mutual_information(x, max_lag=max_lag, Ts=Ts)
    ac = autocorrelation_delay(x, max_lag=mi.lags[-1], Ts=Ts)
    ac_e = autocorrelation_delay(x, max_lag=mi.lags[-1], criterion="1/e", Ts=Ts)
    seg = x[-_whole("max_validation_samples", max_validation_samples, 64):]
    tried = _delay_candidates(x, mi, ac, ac_e, delay_method, delay_fallback and validate)
    kept, fnn, cao, cands = _choose_delay(x, seg, Ts, tried, max_dim, Ns, ridges,
                                          validation_base(base), warmup, screen=validate)
    lag = kept.lag
    notes = [_delay_note(kept, cands, Ts, mi, ac)]
    notes.append(f"false nearest neighbours suggest q = {fnn.dim} ({fnn.method}); "
                 f"Cao's E1 suggests q = {cao.dim} ({cao.method})"
                 + ("" if cao.deterministic else "; E2 stays near 1: the series looks random"))
    tau = _seconds(lag, Ts)
    val, err, pers = None, math.nan, math.nan
    if validate:
        val, (q, N, ridge), err, pers, note = _validate_choice(
            seg, x.size, Ts, tau, fnn, cao, qs, max_dim, Ns, ridges, base, warmup)
        notes.append(note)
        base = _fillable(base, seg, Ts, tau, q, N, warmup, notes)
        if choose_gate:
            base, err, pers = _choose_as_run(seg, Ts, tau, (q, N, ridge), base, warmup, err,
                                             pers, notes)
    else:
        q, N, ridge = max(fnn.dim, cao.dim), max(base.N, max(fnn.dim, cao.dim) + 1), base.ridge
        notes.append(f"no validation: q = the larger suggestion, N = {N}, ridge = {ridge:g}")
    params = dataclasses.replace(base, q=q, tau=tau, N=N, ridge=ridge).validate(Ts)
    return Recommendation(Ts=float(Ts), params=params, lag=int(lag), mutual_information=mi,
                          autocorrelation=ac, fnn=fnn, cao=cao, validation=val,
                          notes=tuple(notes), delay_rule=kept.rule, delay_candidates=cands,
                          nrmse=err, persistence=pers)


#: A gate or search other than the base's is recommended only when its one-step NRMSE as it
#: runs is below the base's by more than this fraction (:func:`_choose_as_run`).
AS_RUN_GAIN = 0.05
#: The recommendation names the estimate unless the as-run NRMSE is below persistence's by
#: more than this fraction (:attr:`Recommendation.helps`): an equal score is persistence.
HELPS_MARGIN = 0.01


def _choose_as_run(seg, Ts, tau, choice, base, warmup, err, pers, notes: list):
    """(settings, as-run NRMSE, persistence's): ``base`` or, of the gate off, the exact search
    and both, the one whose one-step NRMSE as it runs is least when it beats ``base``'s
    ``err`` by more than :data:`AS_RUN_GAIN` (the 0.2 gate turns a noisy map's or a short
    series' predictions into persistence: pyEDM's block_3sp 1.84 with it, 0.56 without)."""
    q, N, ridge = choice
    best, best_err = base, err
    for over in ({"gate": 0.0}, {"search": "exact"}, {"gate": 0.0, "search": "exact"}):
        trial = dataclasses.replace(base, **over)
        if trial == base:
            continue
        run = validate_predictor(seg, Ts, tau, qs=(q,), Ns=(N,), ridges=(ridge,), base=trial,
                                 warmup=warmup)
        e = float(run.nrmse[0, 0, 0])
        if e < best_err and e < (1.0 - AS_RUN_GAIN) * err:
            best, best_err = trial, e
    if best is not base:
        notes.append(f"as it runs: gate {best.gate:g}, {best.search} search give NRMSE "
                     f"{best_err:.3g} against {err:.3g} with gate {base.gate:g}, {base.search}")
    return best, best_err, pers


def _fillable(base: AttractorParams, seg, Ts, tau, q, N, warmup, notes: list) -> AttractorParams:
    """``base`` with ``min_library`` lowered to what the validation ran with when the series is
    too short to fill the production one (a 200-sample series and min_library 200: the
    predictor would never switch on, pure persistence), so that the recommendation runs as it
    was scored; a note says so."""
    _, used = _warmup_split(seg, Ts, tau, (q,), (N,), base, warmup, 5)
    if used >= base.min_library:
        return base
    notes.append(f"min_library {base.min_library} -> {used}: the series' first "
                 f"{warmup:.0%} cannot fill {base.min_library} library points; the "
                 f"validation ran with {used}")
    return dataclasses.replace(base, min_library=used)


def _validate_choice(seg, n, Ts, tau, fnn, cao, qs, max_dim, Ns, ridges, base, warmup):
    """The validation over the grid (gate off), the choice (q, N, ridge) after the geometric
    floor, its NRMSE as it runs and persistence's, and the note that says so."""
    lo, hi = min(fnn.dim, cao.dim), max(fnn.dim, cao.dim)
    if qs is None:
        qs = tuple(range(1, min(max_dim, hi + 1) + 1))
    val = validate_predictor(seg, Ts, tau, qs=qs, Ns=Ns, ridges=ridges,
                             base=validation_base(base), warmup=warmup, prefer_q=lo)
    choice = _geometric_floor(val, lo)
    q, N, ridge = choice
    run = validate_predictor(seg, Ts, tau, qs=(q,), Ns=(N,), ridges=(ridge,), base=base,
                             warmup=warmup)
    err = float(run.nrmse[0, 0, 0])
    note = _validation_note(val, seg.size, n, warmup, qs, lo, base, err, choice)
    return val, choice, err, run.persistence, note


def _geometric_floor(val: Validation, lo: int) -> tuple:
    """(q, N, ridge): the validation's choice, or the smaller geometric dimension ``lo`` (with
    its best N and ridge) when the choice is below it and forecasts better by less than a
    factor :data:`DELAY_FACTOR`. One step ahead on a smooth flow, a delay vector too short to
    embed the attractor can forecast well (Lorenz x at dt = 0.01 over 30 time units: q = 2 by
    1.8x over q = 3 for some starts, where false nearest neighbours and Cao both say 3); as with
    the delay, the geometry stands unless validation shows a clear gain."""
    if val.q >= lo or lo not in val.qs:
        return val.q, val.N, val.ridge
    per_q = val.nrmse_vs_q()
    i = val.qs.index(lo)
    if not per_q[i] <= DELAY_FACTOR * per_q[val.qs.index(val.q)]:
        return val.q, val.N, val.ridge
    iN, ir = np.unravel_index(np.nanargmin(val.nrmse[i]), val.nrmse[i].shape)
    return lo, val.Ns[int(iN)], val.ridges[int(ir)]


def _validation_note(val, n_seg, n, warmup, qs, lo, base, err, choice) -> str:
    q, N, ridge = choice
    where = "" if n_seg == n else f" of the newest {n_seg} samples"
    per_q = val.nrmse_vs_q()
    err_q = float(per_q[val.qs.index(q)])
    gate = f"; with the gate {base.gate:g} as it runs: {err:.3g}" if base.gate > 0 else ""
    floor = "" if q == val.q else (
        f"; raised from q = {val.q} (NRMSE {per_q[val.qs.index(val.q)]:.3g}) to the geometric "
        f"q = {lo}: less than a factor {DELAY_FACTOR:g} worse")
    return (f"one-step validation (gate off) on the last {1 - warmup:.0%}{where} over q in "
            f"{list(qs)} gives q = {q}, N = {N}, ridge = {ridge:g}: NRMSE {err_q:.3g} (best {val.best_nrmse:.3g}, "
            f"persistence {val.persistence:.3g}{gate}); of the q within {val.tolerance:.2g} of "
            f"the best, the one nearest the geometric q = {lo}{floor}")
