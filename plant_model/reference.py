"""Python reference of the double-pendulum plant (eqs. 5 and 6 of Bando & Hori).

This is the equation-level reference that the C plant FMU must match, and the plant of the
pure-Python reference closed loop.

Conventions (SI units throughout)
---------------------------------
* ``theta1`` [rad]: absolute angle of link 1 from the downward vertical.
* ``theta2`` [rad]: angle of link 2 relative to link 1 (the joint angle an encoder reads).
* ``omega = d theta / dt`` [rad/s], ``alpha = d omega / dt`` [rad/s^2].
* State ``x = [theta1, theta2, omega1, omega2]``, torques ``tau = [tau1, tau2]`` [N m].
* External disturbance torques ``d_ext = [d_ext1, d_ext2]`` [N m] (default 0; the FMU's inputs
  ``d_ext1``, ``d_ext2``): joint ``i`` feels ``tau_i + d_ext_i``. A DOB that knows only ``tau``
  therefore sees ``-d_ext_i`` in its disturbance ``d_i = tau_i - Jn_i alpha_i``, and the energy
  changes by the work ``integral of omega . (tau + d_ext) dt`` minus the friction losses.

Equations of motion::

    J(theta) alpha + c(theta, omega) + g(theta) + f(omega) = tau + d_ext

with, for link ``i`` of mass ``m_i``, length ``l_i``, centre of mass at ``lc_i`` from its joint,
inertia ``I_i`` about its centre of mass, and reflected motor inertia ``Jm_i`` (diagonal only)::

    J11 = Jm1 + I1 + m1 lc1^2 + I2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos theta2)
    J12 = J21 = I2 + m2 (lc2^2 + l1 lc2 cos theta2)
    J22 = Jm2 + I2 + m2 lc2^2
    c1 = -h sin theta2 (2 omega1 omega2 + omega2^2),  c2 = h sin theta2 omega1^2,  h = m2 l1 lc2
    g1 = (m1 lc1 + m2 l1) g sin theta1 + m2 lc2 g sin(theta1 + theta2),  g2 = m2 lc2 g sin(theta1 + theta2)
    f_i = b_i omega_i + fc_i tanh(omega_i / coulomb_width)

With the defaults (the paper plant of the design setting) ``J11 = 1.25 + 0.5 cos theta2``,
``J12 = 0.25 + 0.25 cos theta2``, ``J22 = 0.25``.

Examples
--------
>>> import numpy as np
>>> p = PlantParams()
>>> mass_matrix(0.0, p)
array([[1.75, 0.5 ],
       [0.5 , 0.25]])
>>> float(energy(np.zeros(4), p))
0.0
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = [
    "PlantParameterError",
    "PlantParams",
    "mass_matrix",
    "accelerations",
    "derivatives",
    "energy",
    "rk4_step",
    "nominal_inertia",
    "disturbance",
]


class PlantParameterError(ValueError):
    """A plant parameter is outside its allowed range; the message names it, its value and the range."""


#: (lower bound, strict?) for each parameter that has one; every parameter must also be finite.
_LOWER_BOUNDS: dict[str, tuple[float, bool]] = {
    "m1": (0.0, True), "m2": (0.0, True),
    "l1": (0.0, True), "l2": (0.0, True),
    "lc1": (0.0, False), "lc2": (0.0, False),
    "I1": (0.0, False), "I2": (0.0, False),
    "Jm1": (0.0, False), "Jm2": (0.0, False),
    "b1": (0.0, False), "b2": (0.0, False),
    "fc1": (0.0, False), "fc2": (0.0, False),
    "g": (0.0, False),
    "coulomb_width": (0.0, True),
}


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the double pendulum (SI units).

    Attributes
    ----------
    m1, m2 : float
        Link masses [kg], > 0.
    l1, l2 : float
        Link lengths, joint to joint / joint to tip [m], > 0.
    lc1, lc2 : float
        Distance from the link's joint to its centre of mass [m], in ``[0, l_i]`` (the centre of mass
        lies on the link; a value outside is almost always a unit slip, so it is refused).
    I1, I2 : float
        Inertia of each link about its own centre of mass [kg m^2], >= 0 (0 is a point mass).
    Jm1, Jm2 : float
        Reflected motor inertia of each joint [kg m^2], >= 0; adds to ``J11`` / ``J22`` only.
    b1, b2 : float
        Viscous friction [N m s/rad], >= 0.
    fc1, fc2 : float
        Coulomb friction level [N m], >= 0, smoothed as ``fc * tanh(omega / coulomb_width)``.
    g : float
        Gravitational acceleration [m/s^2], >= 0 (0: the arm moves in a horizontal plane).
    coulomb_width : float
        Velocity scale of the Coulomb smoothing [rad/s], > 0. Default 0.01 rad/s: the friction
        reaches 76 % of ``fc`` at 0.01 rad/s and 99.9 % at 0.04 rad/s, sharp on the scale of the
        paper's motions (~1 rad/s) yet smooth enough for RK4 at 0.25 ms with ``fc`` ~ 1 N m.

    Defaults are the paper plant of the design setting: point masses of 1 kg at the tips of 0.5 m links,
    a 0.5 kg m^2 geared motor on axis 1, viscous friction 0.01 / 0.1 N m s/rad, no Coulomb friction.
    """

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 0.5
    l2: float = 0.5
    lc1: float = 0.5
    lc2: float = 0.5
    I1: float = 0.0
    I2: float = 0.0
    Jm1: float = 0.5
    Jm2: float = 0.0
    b1: float = 0.01
    b2: float = 0.1
    fc1: float = 0.0
    fc2: float = 0.0
    g: float = 9.81
    coulomb_width: float = 0.01

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> "PlantParams":
        """Check every parameter; raise :class:`PlantParameterError` naming the first bad one.

        Returns ``self`` so that ``PlantParams(...).validate()`` chains.
        """
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise PlantParameterError(f"{f.name} = {value!r} is not a number; a finite float is required") from None
            if not math.isfinite(v):
                raise PlantParameterError(f"{f.name} = {v} is not allowed: it must be finite")
            if f.name in _LOWER_BOUNDS:
                lower, strict = _LOWER_BOUNDS[f.name]
                if (strict and v <= lower) or (not strict and v < lower):
                    op = ">" if strict else ">="
                    raise PlantParameterError(f"{f.name} = {v} is not allowed: it must be {op} {lower:g}")
        for i in (1, 2):
            lc, length = getattr(self, f"lc{i}"), getattr(self, f"l{i}")
            if lc > length:
                raise PlantParameterError(
                    f"lc{i} = {lc} is not allowed: the centre of mass must lie on the link, 0 <= lc{i} <= l{i} = {length}")
        # J is positive definite for all theta2 iff J22 > 0 and det J > 0 at cos theta2 = +-1
        # (det J is concave in cos theta2).
        j22 = self.Jm2 + self.I2 + self.m2 * self.lc2 ** 2
        if j22 <= 0.0:
            raise PlantParameterError(
                f"J22 = Jm2 + I2 + m2 lc2^2 = {j22} is not allowed: it must be > 0 "
                f"(lc2 = {self.lc2}, I2 = {self.I2}, Jm2 = {self.Jm2}; give link 2 an offset or an inertia)")
        for c in (-1.0, 1.0):
            m = _mass_matrix_cos(c, self)
            det = m[0, 0] * m[1, 1] - m[0, 1] ** 2
            if det <= 1e-12 * (m[0, 0] * m[1, 1]):
                raise PlantParameterError(
                    f"the mass matrix is singular at cos(theta2) = {c:g} (det = {det:.3g}): "
                    f"J11 - J12^2/J22 must be > 0; give link 1 an offset lc1 = {self.lc1} or an inertia "
                    f"I1 + Jm1 = {self.I1 + self.Jm1}")
        return self


def mass_matrix(theta2: float, p: PlantParams) -> np.ndarray:
    """Inertia matrix ``J(theta)`` [kg m^2], shape (2, 2); depends on the joint angle ``theta2`` [rad] only."""
    return _mass_matrix_cos(math.cos(theta2), p)


def _mass_matrix_cos(c2: float, p: PlantParams) -> np.ndarray:
    h = p.m2 * p.l1 * p.lc2
    j12 = p.I2 + p.m2 * p.lc2 * p.lc2 + h * c2
    j11 = p.Jm1 + p.I1 + p.m1 * p.lc1 * p.lc1 + p.I2 + p.m2 * (p.l1 * p.l1 + p.lc2 * p.lc2) + 2.0 * h * c2
    j22 = p.Jm2 + p.I2 + p.m2 * p.lc2 * p.lc2
    return np.array([[j11, j12], [j12, j22]])


def _bias(x: np.ndarray, p: PlantParams) -> np.ndarray:
    """``c(theta, omega) + g(theta) + f(omega)`` [N m], shape (2,); the C model's arithmetic."""
    th1, th2, w1, w2 = (float(v) for v in x)
    s1, c1, s2, c2 = math.sin(th1), math.cos(th1), math.sin(th2), math.cos(th2)
    s12 = s1 * c2 + c1 * s2  # sin(theta1 + theta2)
    hs = p.m2 * p.l1 * p.lc2 * s2
    cor1 = -hs * (2.0 * w1 * w2 + w2 * w2)
    cor2 = hs * w1 * w1
    g2 = p.m2 * p.lc2 * p.g * s12
    g1 = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g * s1 + g2
    f1, f2 = p.b1 * w1, p.b2 * w2
    if p.fc1 != 0.0:
        f1 += p.fc1 * math.tanh(w1 / p.coulomb_width)
    if p.fc2 != 0.0:
        f2 += p.fc2 * math.tanh(w2 / p.coulomb_width)
    return np.array([cor1 + g1 + f1, cor2 + g2 + f2])


def accelerations(x, tau, p: PlantParams, d_ext=None) -> np.ndarray:
    """Joint accelerations ``alpha = J^-1 (tau + d_ext - c - g - f)`` [rad/s^2], shape (2,).

    Parameters
    ----------
    x : array_like, shape (4,)
        ``[theta1, theta2, omega1, omega2]`` [rad, rad, rad/s, rad/s].
    tau : array_like, shape (2,)
        Joint torques [N m].
    d_ext : array_like, shape (2,), optional
        External disturbance torques [N m] added to ``tau`` (the C model's ``tau_i + d_ext_i``);
        ``None`` is zero.
    """
    x = np.asarray(x, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if d_ext is not None:
        tau = tau + np.asarray(d_ext, dtype=float)
    m = mass_matrix(x[1], p)
    r = tau - _bias(x, p)
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    # Cramer's rule, the same arithmetic as the C model.
    return np.array([(m[1, 1] * r[0] - m[0, 1] * r[1]) / det, (m[0, 0] * r[1] - m[1, 0] * r[0]) / det])


def derivatives(x, tau, p: PlantParams, d_ext=None) -> np.ndarray:
    """State derivative ``[omega1, omega2, alpha1, alpha2]``, shape (4,) (``d_ext``: see
    :func:`accelerations`)."""
    x = np.asarray(x, dtype=float)
    a = accelerations(x, tau, p, d_ext)
    return np.array([x[2], x[3], a[0], a[1]])


def energy(x, p: PlantParams) -> float:
    """Total energy [J]: kinetic energy of links and motors plus potential energy, zero hanging down."""
    x = np.asarray(x, dtype=float)
    th1, th2, w1, w2 = x
    w = x[2:]
    kinetic = 0.5 * float(w @ mass_matrix(th2, p) @ w)
    potential = ((p.m1 * p.lc1 + p.m2 * p.l1) * p.g * (1.0 - math.cos(th1))
                 + p.m2 * p.lc2 * p.g * (1.0 - math.cos(th1 + th2)))
    return kinetic + potential


def rk4_step(x, tau, h: float, p: PlantParams, d_ext=None) -> np.ndarray:
    """One classical Runge-Kutta step of length ``h`` [s] with the torques ``tau`` [N m] (and the
    external disturbance torques ``d_ext`` [N m], default zero) held; shape (4,)."""
    x = np.asarray(x, dtype=float)
    k1 = derivatives(x, tau, p, d_ext)
    k2 = derivatives(x + 0.5 * h * k1, tau, p, d_ext)
    k3 = derivatives(x + 0.5 * h * k2, tau, p, d_ext)
    k4 = derivatives(x + h * k3, tau, p, d_ext)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def nominal_inertia(p: PlantParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """Coefficients of the diagonal of ``J(theta)``: ``J_ii = a_i + b_i cos(theta2)`` [kg m^2].

    Returns ``((a1, b1), (a2, b2))``; for the defaults ``((1.25, 0.5), (0.25, 0.0))``.
    """
    a1 = p.Jm1 + p.I1 + p.m1 * p.lc1 ** 2 + p.I2 + p.m2 * (p.l1 ** 2 + p.lc2 ** 2)
    b1 = 2.0 * p.m2 * p.l1 * p.lc2
    a2 = p.Jm2 + p.I2 + p.m2 * p.lc2 ** 2
    return (a1, b1), (a2, 0.0)


def disturbance(x, tau, alpha, Jn) -> np.ndarray:
    """Disturbance seen by each axis' DOB: ``d = tau - Jn * alpha`` [N m], shape (2,).

    ``tau`` is the torque the DOB knows (the controller's); with an external disturbance
    torque ``d_ext`` acting, ``alpha`` includes its effect and ``d`` contains ``-d_ext``.

    ``x`` is accepted for symmetry with the other functions and is unused; ``Jn`` [kg m^2] is the
    nominal (diagonal) inertia, a scalar or shape (2,).
    """
    del x
    return np.asarray(tau, dtype=float) - np.asarray(Jn, dtype=float) * np.asarray(alpha, dtype=float)
