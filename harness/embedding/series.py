"""Checks of a recorded series and the small helpers every analysis of :mod:`harness.embedding` shares."""
from __future__ import annotations

from typing import Any

import numpy as np

from dobcore.errors import ParameterError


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


def whole(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < low:
        raise ParameterError(name, value, f"a whole number >= {low}")
    return int(value)


def check_length_for(x: np.ndarray, dim: int, lag: int, points: int, extra: int = 0,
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


def default_max_lag(n: int) -> int:
    return int(max(2, min(n // 10, 1000)))


def seconds(lag: int, Ts: float) -> float:
    return float(round(lag * Ts, 12))


def first_local_minimum(y: np.ndarray) -> int | None:
    """First index k >= 1 with y[k-1] > y[k] <= y[k+1]; None if there is none."""
    for k in range(1, y.size - 1):
        if y[k - 1] > y[k] <= y[k + 1]:
            return k
    return None
