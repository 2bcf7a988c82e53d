"""The delay: the first minimum of the average mutual information, or the autocorrelation's zero or 1/e time."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter

from dobcore.errors import ParameterError
from harness.embedding.series import (
    MI_BANDWIDTH,
    default_max_lag,
    first_local_minimum,
    seconds,
    whole,
    check_series,
)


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
        return seconds(self.lag, self.Ts)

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
    max_lag = default_max_lag(x.size) if max_lag is None else whole("max_lag", max_lag, 1)
    bins = whole("bins", bins, 4)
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
    k = first_local_minimum(ami)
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
        return seconds(self.lag, self.Ts)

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
    max_lag = default_max_lag(x.size) if max_lag is None else whole("max_lag", max_lag, 1)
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
        k = first_local_minimum(acf)
        if k is not None:
            method = "criterion not met up to max_lag: first local minimum of r"
        else:
            k, method = max_lag, "criterion not met and no minimum up to max_lag: max_lag"
    return Autocorrelation(lags=np.arange(max_lag + 1), acf=acf, lag=int(k), Ts=float(Ts),
                           criterion=criterion, method=method)
