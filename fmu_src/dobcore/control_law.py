"""Reference generator and the acceleration-level PD torque law of one axis."""
from __future__ import annotations

import math

__all__ = ["SineReference", "pd_torque"]


class SineReference:
    """``ref(t) = A * r(t) * sin(2 pi f t)`` with a smooth ramp-in ``r`` over ``T`` seconds.

    ``r(t) = 3 s^2 - 2 s^3`` with ``s = min(t / T, 1)`` (``r = 1`` when T = 0), so ref, ref' and
    ref'' are continuous. :meth:`at` returns ``(ref, ref', ref'')`` in rad, rad/s, rad/s^2.
    """

    __slots__ = ("amp", "freq", "ramp")

    def __init__(self, amp: float, freq: float, ramp: float):
        self.amp, self.freq, self.ramp = float(amp), float(freq), float(ramp)

    def at(self, t: float) -> tuple[float, float, float]:
        w = 2.0 * math.pi * self.freq
        sn, cs = math.sin(w * t), math.cos(w * t)
        if self.ramp > 0.0 and t < self.ramp:
            T = self.ramp
            s = max(t, 0.0) / T
            r, dr, ddr = 3 * s * s - 2 * s ** 3, (6 * s - 6 * s * s) / T, (6 - 12 * s) / (T * T)
        else:
            r, dr, ddr = 1.0, 0.0, 0.0
        A = self.amp
        return (A * r * sn,
                A * (dr * sn + r * w * cs),
                A * (ddr * sn + 2 * dr * w * cs - r * w * w * sn))


def pd_torque(Jn: float, ref: tuple[float, float, float], theta: float, omega: float,
              kp: float, kd: float, d_fb: float, tau_max: float) -> float:
    """Torque of one axis: ``u = Jn (ref'' + kp e + kd e') + d_fb``, clipped to +-tau_max.

    ``e = ref - theta`` (rad), ``e' = ref' - omega`` (rad/s); Jn in kg m^2, d_fb and the result
    in N m.
    """
    a_ref = ref[2] + kp * (ref[0] - theta) + kd * (ref[1] - omega)
    u = Jn * a_ref + d_fb
    if u > tau_max:
        return tau_max
    if u < -tau_max:
        return -tau_max
    return u
