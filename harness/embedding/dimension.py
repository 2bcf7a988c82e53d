"""The dimension: false nearest neighbours (Kennel, Brown and Abarbanel 1992) and Cao's E1/E2 (Cao 1997)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from dobcore.embedding import delay_embed
from dobcore.errors import ParameterError
from harness.embedding.series import check_length_for, whole, check_series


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
    lag = whole("lag", lag, 1)
    max_dim = whole("max_dim", max_dim, 1)
    theiler = lag if theiler is None else whole("theiler", theiler, 0)
    check_length_for(x, max_dim, lag, points=2 * theiler + 32, extra=1)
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
    lag = whole("lag", lag, 1)
    max_dim = whole("max_dim", max_dim, 1)
    theiler = lag if theiler is None else whole("theiler", theiler, 0)
    check_length_for(x, max_dim, lag, points=2 * theiler + 32, extra=2)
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
