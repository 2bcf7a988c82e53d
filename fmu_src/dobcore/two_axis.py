"""Two actuated axes: the range of the DOB cutoff g for which the sampled loop is stable.

With both axes actuated (``actuated1 = actuated2 = true``) each axis's DOB works with its own
diagonal nominal inertia, while the arm couples the axes through the off-diagonal of its inertia
matrix. Fast DOBs then destabilise the loop long before they would on one axis (the paper
plant at Ts = 10 ms: stable for g < 25.0 rad/s, not at the default g = 100).

The model checked, linearised about rest (all quantities SI: s, rad, kg m^2, N m):

* the plant ``M theta'' = u`` with the inertia matrix the nominal model implies for the
  standard two-link arm: ``M11 = Jn1 + Jn1_cos c``, ``M22 = Jn2 + Jn2_cos c`` (the nominal
  diagonal), ``M12 = Jn2 + (Jn1_cos / 2) c`` with ``c = cos theta2`` (M11's cos term is
  ``2 m2 l1 lc2``, M12's half of it; M12's constant part is axis 2's link inertia, taken equal
  to Jn2, i.e. no rotor inertia on axis 2, the largest coupling the nominal model allows). Gravity
  and friction are left out: they move the bound by < 0.1 % on the paper plant (measured
  with ``scipy.linalg.expm`` of the linearised plant, tests/controller_fmu/test_two_axis.py). A ``c`` whose M is
  not positive definite cannot be such an arm and is skipped;
* its exact zero-order-hold discretisation over Ts (a double integrator);
* per axis the DOB of :class:`dobcore.observer.DisturbanceObserver` (``d_hat(k) = p d_hat(k-1)
  + (1 - p) (u(k-1) - Jn_i (omega_i(k) - omega_i(k-1)) / Ts)``, ``p = exp(-g Ts)``) and the PD law
  ``u_i(k) = Jn_i (-kp_i theta_i(k) - kd_i omega_i(k)) + d_hat_i(k)`` (the fed-back value is
  the estimate: the predictors follow it at low frequency).

The state ``z = (theta, omega, omega(k-1), d_hat(k-1), u(k-1))`` (10 numbers) evolves as
``z(k+1) = F z(k)``; the loop is stable iff the spectral radius of F is < 1. The radius is
computed by repeated squaring, ``rho = lim ||F^(2^m)||^(2^-m)`` (40 squarings, normalised),
which needs no eigenvalue solver and runs the same in the C of the native FMU
(``fmu_src/native/adob_params.c``). The check runs over ``c`` on :data:`COS_GRID`; the stable set
of g is an interval (0, g_max) (scanned on the paper plant), whose upper end is found by
bisection. The model is that of ``rate_source = input`` and ``output_delay = 0``; the check is
applied to the other settings as it is (not derived for them).
"""
from __future__ import annotations

import math

from .errors import ParameterError
from .params import ControllerParams

__all__ = ["COS_GRID", "loop_matrix", "spectral_radius", "cutoff_limit", "check_two_axis"]

#: values of cos(theta2) the check runs over (the operating points)
COS_GRID = tuple(-1.0 + 0.25 * i for i in range(9))
#: squarings of the loop matrix in :func:`spectral_radius`
SQUARINGS = 40
#: relative precision of the bisection for g_max
BISECT_RTOL = 1e-4


def implied_inertia(p: ControllerParams, c: float):
    """``(M11, M12, M22)`` the nominal model implies at cos(theta2) = c (module docstring)."""
    return p.Jn1 + p.Jn1_cos * c, p.Jn2 + 0.5 * p.Jn1_cos * c, p.Jn2 + p.Jn2_cos * c


def loop_matrix(p: ControllerParams, g: float, c: float) -> list[list[float]]:
    """The 10 x 10 matrix F of the linearised sampled loop at cos(theta2) = c, DOB cutoff g
    (rad/s), as nested lists (state order: theta1, theta2, omega1, omega2, omega(k-1) x 2,
    d_hat(k-1) x 2, u(k-1) x 2)."""
    Ts = p.Ts
    m11, m12, m22 = implied_inertia(p, c)
    det = m11 * m22 - m12 * m12
    Mi = ((m22 / det, -m12 / det), (-m12 / det, m11 / det))
    Jn, kp, kd = (m11, m22), (p.kp1, p.kp2), (p.kd1, p.kd2)
    pole = math.exp(-g * Ts)
    n = 10
    D = [[0.0] * n for _ in range(2)]  # d_hat(k) as a row over z
    for i in range(2):
        D[i][6 + i] += pole
        D[i][8 + i] += 1.0 - pole
        D[i][2 + i] -= (1.0 - pole) * Jn[i] / Ts
        D[i][4 + i] += (1.0 - pole) * Jn[i] / Ts
    U = [row[:] for row in D]  # u(k)
    for i in range(2):
        U[i][i] -= Jn[i] * kp[i]
        U[i][2 + i] -= Jn[i] * kd[i]
    F = [[0.0] * n for _ in range(n)]
    for i in range(2):
        F[i][i] = 1.0
        F[i][2 + i] = Ts
        F[2 + i][2 + i] = 1.0
        F[4 + i][2 + i] = 1.0
        F[6 + i] = D[i][:]
        F[8 + i] = U[i][:]
        for j in range(n):  # + Bd u(k): theta gains Ts^2/2 M^-1 u, omega Ts M^-1 u
            acc = Mi[i][0] * U[0][j] + Mi[i][1] * U[1][j]
            F[i][j] += 0.5 * Ts * Ts * acc
            F[2 + i][j] += Ts * acc
    return F


def _matmul(A, B):
    Bt = list(zip(*B))
    return [[sum(a * b for a, b in zip(row, col)) for col in Bt] for row in A]


def spectral_radius(F) -> float:
    """Spectral radius of a square matrix by repeated squaring: after m squarings, each
    normalised by its largest entry s_m, ``log rho ~ L_m / 2^m`` with ``L_m = 2 L_m-1 + log s_m``."""
    A, L = [row[:] for row in F], 0.0
    for _ in range(SQUARINGS):
        A = _matmul(A, A)
        s = max(abs(v) for row in A for v in row)
        if s == 0.0:
            return 0.0
        A = [[v / s for v in row] for row in A]
        L = 2.0 * L + math.log(s)
    return math.exp(L / 2.0 ** SQUARINGS)


def _stable(p: ControllerParams, g: float, c: float) -> bool:
    return spectral_radius(loop_matrix(p, g, c)) < 1.0


def cutoff_limit(p: ControllerParams) -> tuple[float, float]:
    """``(g_max, c)``: the largest stable cutoff (rad/s) over :data:`COS_GRID`, to
    :data:`BISECT_RTOL`, and the cos(theta2) where it is smallest; ``(inf, nan)`` when the
    configured cutoff is stable everywhere (no bisection then), ``(0, c)`` when no g is."""
    worst, at = math.inf, math.nan
    for c in COS_GRID:
        m11, m12, m22 = implied_inertia(p, c)
        if m11 * m22 - m12 * m12 <= 0.0 or _stable(p, p.dob_cutoff, c):
            continue
        lo, hi = 0.0, p.dob_cutoff
        probe = min(1e-3, 1e-3 * hi)
        if not _stable(p, probe, c):
            return 0.0, c
        lo = probe
        while hi - lo > BISECT_RTOL * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _stable(p, mid, c) else (lo, mid)
        if lo < worst:
            worst, at = lo, c
    return worst, at


def check_two_axis(p: ControllerParams) -> None:
    """Refuse (:class:`~dobcore.errors.ParameterError` on ``dob_cutoff``) a cutoff for which the
    two-axis loop is unstable, naming g, Ts, the nominal inertias, the PD gains and the stable
    range; nothing to check unless both axes are actuated."""
    if not (p.actuated1 and p.actuated2):
        return
    g_max, c = cutoff_limit(p)
    if g_max == math.inf:
        return
    allowed = (f"< {g_max:.4g} rad/s with both axes actuated" if g_max > 0 else
               "none: no cutoff is stable with both axes actuated and these PD gains")
    raise ParameterError("dob_cutoff", p.dob_cutoff, allowed, two_axis_detail(p, c))


def two_axis_detail(p: ControllerParams, c: float) -> str:
    return (f"the linearised sampled loop is unstable at Ts = {p.Ts:g} s, nominal inertias Jn1 = "
            f"{p.Jn1:g} + {p.Jn1_cos:g} cos theta2, Jn2 = {p.Jn2:g} + {p.Jn2_cos:g} cos theta2 kg m^2, "
            f"kp = {p.kp1:g}, {p.kp2:g}, kd = {p.kd1:g}, {p.kd2:g}, worst at cos theta2 = {c:g}")
