"""The whole paper loop in plain Python: the ground truth of the FMU co-simulation.

The plant (``plant_model.reference``) is integrated with fixed-step RK4 at ``solver_step``; the
controller (``dobcore.fmu.runtime.make_controller``: the C kernel or the Python controller, as
``ctrl.backend`` says) samples at k*Ts and its torques are held over
[k*Ts, (k+1)*Ts) (zero-order hold). This is the Gauss-Seidel semantics the harness's default
master reproduces with the FMUs: u(k) is computed from theta(t_k) and acts on the interval
that starts at t_k.

The RK4 here works on plain floats for speed (a numpy call per stage would cost ~100 us per
step); ``tests/harness/engine/test_reference_loop.py`` checks it against ``plant_model.reference.rk4_step``.

Exogenous inputs (:mod:`harness.scenario.disturbances`), as the harness master applies them: an external
disturbance torque ``d_ext`` (the plant feels tau + d_ext; its value at t_k held over the sample)
and measurement noise added to theta and omega before the controller reads them (the draw of
sample k). The record then has the extra columns :data:`~harness.engine.record.DISTURBANCE_COLUMNS` /
:data:`~harness.engine.record.NOISE_COLUMNS` after :data:`~harness.engine.record.COLUMNS`.
"""
from __future__ import annotations

import math
import numpy as np

from dobcore.fmu.runtime import make_controller
from dobcore.params import ControllerParams
from harness.engine.record import COLUMNS, DISTURBANCE_COLUMNS, NOISE_COLUMNS, LoopResult
from plant_model.reference import PlantParams

__all__ = ["run_reference_loop", "substeps", "PlantIntegrator"]

def substeps(step: float, h: float) -> tuple[int, float]:
    """Split a step of ``step`` seconds into ``n`` RK4 steps of ``h`` and a remainder.

    Returns ``(n, rest)`` with ``n * h + rest == step``; ``rest`` is 0 when ``step`` is a
    whole multiple of ``h`` within 1e-9 relative, else in (0, h).
    """
    ratio = step / h
    n = round(ratio)
    if abs(ratio - n) <= 1e-9 * max(1.0, ratio):
        return int(n), 0.0
    n = int(math.floor(ratio))
    return n, step - n * h


class PlantIntegrator:
    """Fixed-step RK4 of the double pendulum on plain floats (same equations as
    :mod:`plant_model.reference`)."""

    def __init__(self, p: PlantParams):
        p.validate()
        self.p = p
        self.h2 = p.m2 * p.l1 * p.lc2
        self.j11a = p.Jm1 + p.I1 + p.m1 * p.lc1 ** 2 + p.I2 + p.m2 * (p.l1 ** 2 + p.lc2 ** 2)
        self.j11b = 2.0 * self.h2
        self.j12a = p.I2 + p.m2 * p.lc2 ** 2
        self.j22 = p.Jm2 + p.I2 + p.m2 * p.lc2 ** 2
        self.g1 = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g
        self.g2 = p.m2 * p.lc2 * p.g

    def accel(self, th1, th2, w1, w2, t1, t2):
        """Joint accelerations (rad/s^2) for the state and torques given as floats."""
        p = self.p
        c2, s2 = math.cos(th2), math.sin(th2)
        hs = self.h2 * s2
        s12 = math.sin(th1 + th2)
        r1 = t1 - (-hs * (2.0 * w1 * w2 + w2 * w2) + self.g1 * math.sin(th1) + self.g2 * s12
                   + p.b1 * w1 + p.fc1 * math.tanh(w1 / p.coulomb_width))
        r2 = t2 - (hs * w1 * w1 + self.g2 * s12 + p.b2 * w2 + p.fc2 * math.tanh(w2 / p.coulomb_width))
        m11 = self.j11a + self.j11b * c2
        m12 = self.j12a + self.h2 * c2
        m22 = self.j22
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def step(self, x, t1, t2, h):
        """One RK4 step of ``h`` s from ``x = (th1, th2, w1, w2)`` with torques held."""
        a = self.accel
        th1, th2, w1, w2 = x
        k1a, k1b = a(th1, th2, w1, w2, t1, t2)
        hh = 0.5 * h
        k2a, k2b = a(th1 + hh * w1, th2 + hh * w2, w1 + hh * k1a, w2 + hh * k1b, t1, t2)
        v1, v2 = w1 + hh * k1a, w2 + hh * k1b
        k3a, k3b = a(th1 + hh * v1, th2 + hh * v2, w1 + hh * k2a, w2 + hh * k2b, t1, t2)
        u1, u2 = w1 + hh * k2a, w2 + hh * k2b
        k4a, k4b = a(th1 + h * u1, th2 + h * u2, w1 + h * k3a, w2 + h * k3b, t1, t2)
        z1, z2 = w1 + h * k3a, w2 + h * k3b
        h6 = h / 6.0
        return (th1 + h6 * (w1 + 2.0 * v1 + 2.0 * u1 + z1),
                th2 + h6 * (w2 + 2.0 * v2 + 2.0 * u2 + z2),
                w1 + h6 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
                w2 + h6 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b))

    def advance(self, x, t1, t2, step, h):
        """Integrate over ``step`` s in RK4 steps of ``h`` (a shorter last one if needed)."""
        n, rest = substeps(step, h)
        for _ in range(n):
            x = self.step(x, t1, t2, h)
        if rest > 0.0:
            x = self.step(x, t1, t2, rest)
        return x


def run_reference_loop(ctrl: ControllerParams, plant: PlantParams | None = None, *,
                       t_end: float = 60.0, solver_step: float = 0.25e-3,
                       x0=(0.0, 0.0, 0.0, 0.0), omega_limit: float = 1e3,
                       noise=None, disturbance=None, encoder=None,
                       reference=None) -> LoopResult:
    """Run the closed loop for ``t_end`` s (whole samples); return the per-sample record.

    A state with |omega| > ``omega_limit`` rad/s stops the run; the record is truncated
    there and ``error`` says why. ``noise`` (:class:`harness.scenario.disturbances.MeasurementNoise`)
    adds its draw of sample k to (theta1, theta2, omega1, omega2) before the controller reads
    them; ``disturbance`` (:class:`harness.scenario.disturbances.DisturbanceSeries`) is the plant's
    d_ext over [t_k, t_k+1), its value at t_k; ``encoder`` (:class:`harness.scenario.encoder.Encoder`)
    is what the controller reads before the noise is added, ``reference``
    (:class:`harness.scenario.reference_input.ScenarioReference`) its theta1_ref, theta2_ref at t_k (all
    as the harness master applies them).
    """
    plant = plant or PlantParams()
    c = make_controller(ctrl)
    Ts = c.params.Ts
    integ = PlantIntegrator(plant)
    n = int(round(t_end / Ts))
    draws, dext, extra = _exogenous(noise, disturbance, n, Ts)
    read, refs, extra = _sensors(encoder, reference, n, Ts, extra)
    cols = {k: np.full(n, np.nan) for k in COLUMNS + extra}
    jn = (c.params.Jn1, c.params.Jn1_cos, c.params.Jn2, c.params.Jn2_cos)
    x = tuple(float(v) for v in x0)
    error = None
    k = 0
    for k in range(n):
        x = _sample(c, integ, x, k, Ts, solver_step, cols, jn,
                    None if draws is None else draws[k], None if dext is None else dext[k],
                    read, None if refs is None else refs[k])
        if not all(math.isfinite(v) for v in x) or max(abs(x[2]), abs(x[3])) > omega_limit:
            error = f"state left the bounds at t = {(k + 1) * Ts:g} s: {x}"
            k += 1
            break
    else:
        k = n
    return LoopResult({name: v[:k] for name, v in cols.items()}, error)


def _exogenous(noise, disturbance, n: int, Ts: float):
    """``(noise draws per sample or None, d_ext per sample or None, the extra columns)``."""
    noisy = noise is not None and noise.active
    draws = dext = None
    if noisy:
        from harness.scenario.disturbances import MEASURED
        draws = noise.for_outputs(n, MEASURED).tolist()
    if disturbance is not None:
        from harness.scenario.disturbances import communication_times
        dext = disturbance.at(communication_times(n, 1, Ts)).tolist()
    extra = (DISTURBANCE_COLUMNS if disturbance is not None else ()) + \
        (NOISE_COLUMNS if noisy else ())
    return draws, dext, extra


def _sensors(encoder, reference, n: int, Ts: float, extra: tuple):
    """``(the encoder's per-sample reader or None, the reference per sample or None, the
    extra columns with the *_meas ones when an encoder reads)``."""
    read = encoder.reader(Ts) if encoder is not None else None
    if read is not None and NOISE_COLUMNS[0] not in extra:
        extra += NOISE_COLUMNS
    refs = None
    if reference is not None:
        from harness.scenario.disturbances import communication_times
        refs = reference.at(communication_times(n, 1, Ts)).tolist()
    return read, refs, extra


def _sample(c, integ, x, k, Ts, solver_step, cols, jn, z, d, read=None, r=None):
    """Sample k: the controller reads x (through the encoder ``read``, plus the draw ``z``;
    the reference ``r`` = (theta1_ref, theta2_ref) when given), its torques (plus ``d_ext =
    d``) act over [t_k, t_k+1); the row of sample k is written into ``cols``; returns the
    state at t_k+1."""
    m = x if read is None else read(k, *x)
    if z is not None:
        m = (m[0] + z[0], m[1] + z[1], m[2] + z[2], m[3] + z[3])
    if z is not None or read is not None:
        for name, v in zip(NOISE_COLUMNS, m):
            cols[name][k] = v
    o = c.sample(*m) if r is None else c.sample(*m, r[0], r[1])
    row = (k * Ts, x[0], x[1], x[2], x[3], o.tau1, o.tau2, o.d_est1, o.d_est2, o.d_fb1,
           o.d_fb2, o.ref1, o.ref2, float(o.predictor_ready))
    for name, v in zip(COLUMNS, row):
        cols[name][k] = v
    if d is not None:
        d1, d2 = d
        cols["d_ext1"][k], cols["d_ext2"][k] = d1, d2
        # the plant feels tau + d_ext: the C model's (tau_i + d_ext_i) - (...)
        x_next = integ.advance(x, o.tau1 + d1, o.tau2 + d2, Ts, solver_step)
    else:
        x_next = integ.advance(x, o.tau1, o.tau2, Ts, solver_step)
    a1, b1, a2, b2 = jn
    cth = math.cos(x[1])
    cols["d_true1"][k] = o.tau1 - (a1 + b1 * cth) * (x_next[2] - x[2]) / Ts
    cols["d_true2"][k] = o.tau2 - (a2 + b2 * cth) * (x_next[3] - x[3]) / Ts
    return x_next
