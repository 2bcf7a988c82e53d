"""A result against a reference: a tolerance band (a "tube") around each reference signal.

The result is interpolated linearly onto the reference's time grid. At each reference time t_i
the band of a signal is

    [min ref(t) - dv, max ref(t) + dv]   over t in [t_i - dt, t_i + dt],

with ``dv = rel_tol * (max ref - min ref) + abs_tol`` (the signal's own range sets the scale)
and ``dt`` the signal's time tolerance: 0 for a continuous signal (a pure value band), one sample
for a sampled, piecewise-constant one, so that a tool that writes a sample's new value one row
early or late (hosts differ on which side of a communication point they record) still passes,
while a result that is late by more than a sample does not. A result that does not cover the
reference's time span, or that is not finite where the reference is, leaves the band.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tolerance", "Deviation", "band", "compare_signal"]


@dataclass(frozen=True)
class Tolerance:
    """``rel_tol`` (fraction of the signal's range), ``abs_tol`` (signal units), ``dt`` (s)."""

    rel_tol: float = 1e-3
    abs_tol: float = 1e-9
    dt: float = 0.0

    def __post_init__(self):
        for name in ("rel_tol", "abs_tol", "dt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} {v!r} must be a finite number >= 0")


@dataclass(frozen=True)
class Deviation:
    """Where one signal leaves its band: the first time out (s), the worst time and how far
    outside it is there (signal units), how many of the reference's points are out."""

    signal: str
    first_time: float
    worst_time: float
    worst_excess: float
    n_out: int
    n_points: int

    def describe(self) -> str:
        return (f"{self.signal}: leaves the band at t = {self.first_time:.6g} s; worst at t = "
                f"{self.worst_time:.6g} s, {self.worst_excess:.3g} outside; {self.n_out} of "
                f"{self.n_points} points out")


def band(t: np.ndarray, ref: np.ndarray, tol: Tolerance) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper edge of the band at each reference time (see the module docstring)."""
    finite = ref[np.isfinite(ref)]
    span = float(finite.max() - finite.min()) if finite.size else 0.0
    dv = tol.rel_tol * span + tol.abs_tol
    if tol.dt == 0:
        return ref - dv, ref + dv
    slack = tol.dt * (1 + 1e-9)          # a grid point exactly dt away stays in the window
    lo_idx = np.searchsorted(t, t - slack, side="left")
    hi_idx = np.searchsorted(t, t + slack, side="right")
    lower = np.array([ref[a:b].min() for a, b in zip(lo_idx, hi_idx)])
    upper = np.array([ref[a:b].max() for a, b in zip(lo_idx, hi_idx)])
    return lower - dv, upper + dv


def _on_grid(t_ref, t_res, values) -> np.ndarray:
    """The result at the reference times: linear interpolation, NaN outside its time span
    (a repeated time keeps its last value, the one after a discontinuity)."""
    keep = np.append(np.diff(t_res) > 0, True)
    t_res, values = t_res[keep], values[keep]
    out = np.interp(t_ref, t_res, values)
    tiny = 1e-9 * max(1.0, float(np.max(np.abs(t_ref))))
    out[(t_ref < t_res[0] - tiny) | (t_ref > t_res[-1] + tiny)] = np.nan
    return out


def compare_signal(name: str, t_ref, ref, t_res, res, tol: Tolerance, where=None) -> Deviation | None:
    """None when the result stays in the band at every reference time (those where ``where``
    is true, when given), else the :class:`Deviation`."""
    t_ref, ref = np.asarray(t_ref, float), np.asarray(ref, float)
    got = _on_grid(t_ref, np.asarray(t_res, float), np.asarray(res, float))
    lower, upper = band(t_ref, ref, tol)
    excess = np.maximum(lower - got, got - upper)
    out = ~(excess <= 0)          # NaN (not covered, not finite) counts as out
    if where is not None:
        out &= where
    if not out.any():
        return None
    worst = np.where(out, np.where(np.isfinite(excess), excess, np.inf), -np.inf)
    i_first, i_worst = int(np.argmax(out)), int(np.argmax(worst))
    return Deviation(signal=name, first_time=float(t_ref[i_first]), worst_time=float(t_ref[i_worst]),
                     worst_excess=float(worst[i_worst]), n_out=int(out.sum()),
                     n_points=int(t_ref.size if where is None else where.sum()))
