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

__all__ = ["DisturbanceObserver", "AngleObserver", "RATE_SOURCES", "discretise_lowpass"]

#: where the controller takes each axis's rate from (the parameter ``rate_source``): measured, or
#: formed from the angle (``angle``), or formed from the angle with the half sample of lag removed
#: (``angle_lead``); see :class:`AngleObserver`
RATE_SOURCES = ("input", "angle", "angle_lead")


def discretise_lowpass(cutoff: float, Ts: float) -> tuple[float, float]:
    """Zero-order-hold discretisation of ``cutoff / (s + cutoff)``, in closed form.

    Returns ``(p, b)``: the discrete pole and the numerator gain of ``b / (z - p)``:
    ``p = exp(-cutoff * Ts)`` and ``b = 1 - p``. python-control's ZOH discretisation is the check
    (tests/core/test_observer.py: equal to 2 ulp); it is not needed at run time.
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


class AngleObserver(DisturbanceObserver):
    """DOB of one axis that reads the angle only (``rate_source = angle | angle_lead``, an
    encoder rig).

    The rate is the pseudo-derivative of the sampled angle, formed inside the observer's own
    low-pass filter: no filter of its own, so no lag beyond the DOB's ``g / (s + g)`` and the
    half sample a difference of samples has. At sample k (angles in rad, Ts in s, torques in N m,
    inertias in kg m^2):

    * mean rate over [t_k-1, t_k] (rad/s): ``w(k) = (theta(k) - theta(k-1)) / Ts``;
    * the second difference ``(w(k) - w(k-1)) / Ts`` is the mean of the acceleration over
      [t_k-2, t_k] under a hat weight centred on t_k-1. With the torques u(k-1), u(k-2) held over
      the last two intervals, their nominal inertias J1 = Jn(k-1), J2 = Jn(k-2) and a = (u - d) / J:

          e(k) = (u(k-1)/J1 + u(k-2)/J2 - 2 (w(k) - w(k-1)) / Ts) / (1/J1 + 1/J2)    [N m]

      (with J1 = J2 = Jn: ``(u(k-1) + u(k-2)) / 2 - Jn (theta(k) - 2 theta(k-1) + theta(k-2)) /
      Ts^2``) is d(t_k-1) exactly for a disturbance linear in time: half a sample older than the
      rate path's raw estimate, the mean of d over [t_k-1, t_k]. ``rate_source = angle`` filters
      it as it is, ``d_raw(k) = e(k)``;
    * ``angle_lead`` moves it forward by that half sample, ``d_raw(k) = 1.5 e(k) - 0.5 e(k-1)``
      (``= e(2)`` at the first, k = 2): the rate path's raw estimate exactly for such a d. The
      price is noise: the angle enters d_raw with the weights (1.5, -3.5, 2.5, -0.5) / Ts^2, a
      norm 1.9x that of the plain second difference (1, -2, 1);
    * the same filter follows, ``d_hat(k) = p d_hat(k-1) + (1 - p) d_raw(k)``, from k = 2 on (0
      before);
    * the rate at t_k the PD law uses (rad/s): ``omega_hat(k) = w(k) + (Ts / 2) (u(k-1) -
      d_hat(k)) / J1``, the mean rate moved to the end of its interval under the nominal model
      (exact for a constant acceleration over it); ``omega_hat(0) = 0`` (the axis at rest at t_0).
    """

    __slots__ = ("lead", "_theta_prev", "_w_prev", "_u_prev2", "_Jn_prev2", "_e_prev", "_n")

    def __init__(self, Ts: float, cutoff: float, lead: bool = False):
        self.lead = bool(lead)
        super().__init__(Ts, cutoff)

    def reset(self) -> None:
        super().reset()
        self._theta_prev = 0.0
        self._w_prev = 0.0
        self._u_prev2 = 0.0
        self._Jn_prev2 = 0.0
        self._e_prev = 0.0
        self._n = 0

    def update_angle(self, theta: float) -> tuple[float, float]:
        """Take the measured angle theta(k) (rad); return ``(d_hat(k), omega_hat(k))`` (N m, rad/s)."""
        Ts, n = self.Ts, self._n
        w = (theta - self._theta_prev) / Ts if n >= 1 else 0.0
        if n >= 2:
            i1, i2 = 1.0 / self._Jn_prev, 1.0 / self._Jn_prev2
            e = (self._u_prev * i1 + self._u_prev2 * i2 - 2.0 * (w - self._w_prev) / Ts) / (i1 + i2)
            raw = 1.5 * e - 0.5 * self._e_prev if self.lead and n >= 3 else e
            self.d_hat = self.pole * self.d_hat + self.gain * raw
            self._e_prev = e
        omega_hat = w + 0.5 * Ts * (self._u_prev - self.d_hat) / self._Jn_prev if n >= 1 else 0.0
        self._theta_prev, self._w_prev = theta, w
        self._n = n + 1 if n < 3 else 3
        self._started = True
        return self.d_hat, omega_hat

    def applied(self, u: float, Jn: float) -> None:
        self._u_prev2, self._Jn_prev2 = self._u_prev, self._Jn_prev
        super().applied(u, Jn)
