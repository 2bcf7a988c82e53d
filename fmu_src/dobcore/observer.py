"""Discrete disturbance observer (DOB) of one axis.

With nominal inertia Jn the axis is modelled as ``Jn * alpha = tau - d``. At sample k the raw
estimate is the pseudo-derivative form

    d_raw(k) = u(k-1) - Jn(k-1) * (omega(k) - omega(k-1)) / Ts,

which, for a torque u(k-1) held over [t_{k-1}, t_k] and a constant Jn, is exactly the mean of
``tau - Jn * alpha`` over that interval. It is filtered by the first-order low-pass
``g / (s + g)`` discretised exactly (zero-order hold, pole ``p = exp(-g Ts)``), applied without
an extra sample of delay because d_raw(k) already averages the interval that ends at k:

    d_hat(k) = p * d_hat(k-1) + (1 - p) * d_raw(k).

Fed back at sample k, d_hat(k) is therefore one sample late (it describes [t_{k-1}, t_k] while
the torque acts on [t_k, t_{k+1}]); removing that sample is the predictors' job.
"""
from __future__ import annotations

import math

from .errors import ParameterError

__all__ = ["DisturbanceObserver", "discretise_lowpass"]


def discretise_lowpass(cutoff: float, Ts: float) -> tuple[float, float]:
    """Zero-order-hold discretisation of ``cutoff / (s + cutoff)``, in closed form.

    Returns ``(p, b)``: the discrete pole and the numerator gain of ``b / (z - p)``:
    ``p = exp(-cutoff * Ts)`` and ``b = 1 - p``. python-control's ZOH discretisation is the check
    (tests/test_core_observer.py: equal to 2 ulp); it is not needed at run time.
    """
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ParameterError("dob_cutoff", cutoff, "a finite number > 0 (rad/s)")
    if not (math.isfinite(Ts) and Ts > 0):
        raise ParameterError("Ts", Ts, "a finite number > 0 (s)")
    p = math.exp(-cutoff * Ts)
    return p, 1.0 - p


class DisturbanceObserver:
    """DOB of one axis with nominal inertia ``Jn(theta2) = a + b cos(theta2)``.

    Parameters
    ----------
    Ts : float
        Sample time, s.
    cutoff : float
        Low-pass cutoff g, rad/s.
    """

    __slots__ = ("Ts", "cutoff", "pole", "gain", "d_hat", "raw", "_omega_prev", "_u_prev",
                 "_Jn_prev", "_started")

    def __init__(self, Ts: float, cutoff: float):
        self.Ts = float(Ts)
        self.cutoff = float(cutoff)
        self.pole, self.gain = discretise_lowpass(self.cutoff, self.Ts)
        self.reset()

    def reset(self) -> None:
        self.d_hat = 0.0
        self.raw = 0.0  # d_raw of the last update (0 before the second): not part of any state image
        self._omega_prev = 0.0
        self._u_prev = 0.0
        self._Jn_prev = 0.0
        self._started = False

    def update(self, omega: float) -> float:
        """Take the measured rate omega(k) (rad/s); return d_hat(k) (N m).

        The first call only records omega(0) and returns 0.
        """
        self.raw = 0.0
        if self._started:
            raw = self.raw = self._u_prev - self._Jn_prev * (omega - self._omega_prev) / self.Ts
            self.d_hat = self.pole * self.d_hat + self.gain * raw
        self._started = True
        self._omega_prev = omega
        return self.d_hat

    def applied(self, u: float, Jn: float) -> None:
        """Record the torque u(k) applied over the coming interval and the nominal inertia
        Jn(k) it was computed with (both used at the next :meth:`update`)."""
        self._u_prev = u
        self._Jn_prev = Jn
