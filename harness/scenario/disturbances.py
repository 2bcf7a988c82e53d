"""What the harness puts between and beside the FMUs: external disturbance torques and
measurement noise.

External disturbance (the plant's inputs ``d_ext1``, ``d_ext2``, N m)
    Joint i of the plant feels ``tau_i + d_ext_i`` (:mod:`plant_model.reference`): the DOB,
    which knows only ``tau_i``, sees ``-d_ext_i`` in its disturbance ``d_i = tau_i - Jn_i
    alpha_i`` (and so does the record's ``d_true_i``). A :class:`DisturbanceSeries` is a sampled
    series (t [s], d [N m] per joint) read linearly interpolated; it comes from a CSV file
    (:func:`read_csv`) or is generated from a chaotic system (:func:`chaotic_series`: Lorenz x,
    Mackey-Glass with delay 17, Rossler x, scaled to a given RMS and time scale). The master
    (:meth:`harness.engine.master.CosimSession.run`) sets the plant's ``d_ext`` inputs at every
    communication point t_i = i h (h = Ts / comm_divisor) to the series' value at t_i, held
    over [t_i, t_i + h); the reference loop (:func:`harness.engine.reference.run_reference_loop`)
    does the same at its one communication point per sample.

Measurement noise (:class:`MeasurementNoise`)
    Gaussian noise added to the plant's outputs theta1, theta2 (sigma ``theta_sigma``, rad) and
    omega1, omega2 (``omega_sigma``, rad/s) on their way to the controller; the record keeps the
    true state, and the controller's inputs as ``theta1_meas`` ... ``omega2_meas``. The draws are
    one per controller sample k (held over the sample's communication steps), from
    ``numpy.random.default_rng(seed).standard_normal((n, 4))`` in the order theta1, theta2,
    omega1, omega2, times the sigmas: the same numbers whatever the engine, the master ordering or
    the communication step. Zero sigmas are no noise at all (nothing is added).

A scenario asks for them with two tables (:mod:`harness.scenario.scenarios`)::

    [noise]
    theta_sigma = 0.0     # rad
    omega_sigma = 0.005   # rad/s
    seed = 1

    [disturbance]
    source = "lorenz"     # none | file | lorenz | mackey-glass | rossler | square
    rms = 1.0             # N m, on the attractor (generated sources)
    time_scale = 1.0      # s of run time per time unit of the system (generated sources);
                          # square: the period (s), rms its amplitude (N m)
    joint = 1             # the joint it acts on (generated sources)
    seed = 1              # initial condition (generated sources)
    # file = "path.csv"   # source = "file": columns t, d1[, d2]; relative to the working folder

:func:`loop_inputs` turns a scenario into the ``noise`` and ``disturbance`` arguments of the
two loops. Engines that run an SSP (fmpy-ssp, libcosim) cannot feed either and refuse such a
scenario (:meth:`harness.engine.Engine.check_inputs`).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["DisturbanceError", "DisturbanceSeries", "MeasurementNoise", "read_csv", "from_arrays",
           "lorenz", "rossler", "mackey_glass", "chaotic_series", "GENERATORS", "SOURCES",
           "communication_times", "check_noise_table", "check_disturbance_table",
           "noise_of", "disturbance_of", "loop_inputs", "has_inputs", "NOISE_KEYS",
           "DISTURBANCE_KEYS", "MEASURED"]

#: the plant outputs the controller measures, in the order of the noise draws
MEASURED = ("theta1", "theta2", "omega1", "omega2")


class DisturbanceError(ValueError):
    """A disturbance series or noise setting is wrong; the message says which and why."""


# ---------------------------------------------------------------------------------------------
# Sampled series
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DisturbanceSeries:
    """A disturbance torque per joint, sampled: ``t`` [s] strictly increasing, ``d`` [N m] of
    shape (len(t), 2) (column i - 1 for joint i), read by linear interpolation between samples.
    ``source`` says where it came from (for the record)."""

    t: np.ndarray
    d: np.ndarray
    source: str = ""

    def at(self, times) -> np.ndarray:
        """The torques [N m] at ``times`` [s], shape (len(times), 2), linearly interpolated;
        a time outside [t[0], t[-1]] raises :class:`DisturbanceError` (no extrapolation)."""
        times = np.asarray(times, dtype=float)
        if times.size and (times.min() < self.t[0] or times.max() > self.t[-1]):
            raise DisturbanceError(
                f"disturbance {self.source}: asked for t in [{times.min():g}, {times.max():g}] s, "
                f"the series covers [{self.t[0]:g}, {self.t[-1]:g}] s only")
        out = np.empty((times.size, 2))
        for i in range(2):
            out[:, i] = np.interp(times, self.t, self.d[:, i])
        return out

    def check_covers(self, t_end: float) -> None:
        """DisturbanceError unless the series covers [0, t_end] s."""
        if self.t[0] > 0.0 or self.t[-1] < t_end:
            raise DisturbanceError(
                f"disturbance {self.source}: covers [{self.t[0]:g}, {self.t[-1]:g}] s, the run "
                f"needs [0, {t_end:g}] s (t_end)")

    def rms(self) -> tuple[float, float]:
        """RMS of each joint's samples [N m]."""
        return tuple(float(np.sqrt(np.mean(self.d[:, i] ** 2))) for i in range(2))


def from_arrays(t, d1, d2=None, source: str = "arrays") -> DisturbanceSeries:
    """A :class:`DisturbanceSeries` from sample times ``t`` [s] and torques ``d1`` (joint 1)
    and ``d2`` (joint 2, default zero) [N m], checked: at least two samples, ``t`` strictly
    increasing, every value finite, equal lengths."""
    t = np.array(t, dtype=float).ravel()
    d1 = np.array(d1, dtype=float).ravel()
    d2 = np.zeros_like(d1) if d2 is None else np.array(d2, dtype=float).ravel()
    if not (len(t) == len(d1) == len(d2)):
        raise DisturbanceError(f"disturbance {source}: t, d1, d2 have {len(t)}, {len(d1)}, "
                               f"{len(d2)} values; they must have as many")
    if len(t) < 2:
        raise DisturbanceError(f"disturbance {source}: {len(t)} sample(s); at least 2 are needed "
                               f"to interpolate")
    for name, v in (("t", t), ("d1", d1), ("d2", d2)):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise DisturbanceError(f"disturbance {source}: {name} is not finite at sample "
                                   f"{bad[0]} ({float(v[bad[0]])!r}); every value must be finite")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = bad[0]
        raise DisturbanceError(f"disturbance {source}: t is not strictly increasing: sample "
                               f"{i + 1} (t = {float(t[i + 1])!r} s) after sample {i} (t = {float(t[i])!r} s)")
    return DisturbanceSeries(t, np.column_stack([d1, d2]), source)


def read_csv(path) -> DisturbanceSeries:
    """Read a disturbance file: CSV with columns ``t`` [s], ``d1`` [N m] and optionally ``d2``
    [N m], one sample per row; an optional first row of column names (``t, d1[, d2]``), and
    lines starting with ``#`` are skipped. Checked as :func:`from_arrays` checks; a row with
    another number of fields or a field that is not a number raises :class:`DisturbanceError`
    naming the line."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DisturbanceError(f"disturbance file {path}: cannot be read ({exc.strerror or exc})") \
            from None
    rows = _csv_rows(text, path)
    if not rows:
        raise DisturbanceError(f"disturbance file {path}: no samples")
    a = np.array(rows)
    return from_arrays(a[:, 0], a[:, 1], a[:, 2] if a.shape[1] == 3 else None,
                       source=f"file {path}")


def _csv_rows(text: str, path: Path) -> list[list[float]]:
    """The numeric rows of a disturbance file's ``text`` (comments, blank lines and the optional
    header skipped), each of the width the header or the first row sets (2 or 3)."""
    rows, width = [], None
    for lineno, fields in enumerate(csv.reader(text.splitlines()), start=1):
        if not fields or not "".join(fields).strip() or fields[0].lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in fields]
        if width is None and not rows and not _is_number(fields[0]):
            width = _header_width(fields, path, lineno)
            continue
        if width is None:
            width = len(fields)
        rows.append(_csv_row(fields, width, path, lineno))
    return rows


def _header_width(fields: list[str], path: Path, lineno: int) -> int:
    """The number of columns a header row names (2 or 3); any other header is an error."""
    names = [f.lower() for f in fields]
    if names not in (["t", "d1"], ["t", "d1", "d2"]):
        raise DisturbanceError(f"disturbance file {path}, line {lineno}: header "
                               f"{fields!r}: expected t, d1 or t, d1, d2")
    return len(names)


def _csv_row(fields: list[str], width: int, path: Path, lineno: int) -> list[float]:
    """One data row as numbers, checked: ``width`` fields (2 or 3), each a number."""
    if len(fields) != width or width not in (2, 3):
        raise DisturbanceError(f"disturbance file {path}, line {lineno}: {len(fields)} fields; "
                               f"expected {width if width in (2, 3) else '2 or 3'} (t, d1[, d2])")
    try:
        return [float(f) for f in fields]
    except ValueError:
        raise DisturbanceError(f"disturbance file {path}, line {lineno}: {fields!r} is not "
                               f"all numbers") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


# ---------------------------------------------------------------------------------------------
# Chaotic systems (dimensionless time); RK4 at a fixed step
# ---------------------------------------------------------------------------------------------
def lorenz(n: int, dt: float = 0.005, x0=(1.0, 1.0, 1.0), sigma: float = 10.0,
           rho: float = 28.0, beta: float = 8.0 / 3.0) -> np.ndarray:
    """The Lorenz system ``x' = sigma (y - x), y' = x (rho - z) - y, z' = x y - beta z``, ``n``
    RK4 steps of ``dt`` (dimensionless time) from ``x0``; returns shape (n + 1, 3). On its
    attractor (the classical parameters) |x| < 20, |y| < 28, 0 < z < 50, and the largest
    Lyapunov exponent is about 0.91 per time unit."""
    x, y, z = map(float, x0)
    out = np.empty((n + 1, 3))
    out[0] = x, y, z
    h2, h6 = 0.5 * dt, dt / 6.0
    for i in range(1, n + 1):
        a1, b1, c1 = sigma * (y - x), x * (rho - z) - y, x * y - beta * z
        xa, ya, za = x + h2 * a1, y + h2 * b1, z + h2 * c1
        a2, b2, c2 = sigma * (ya - xa), xa * (rho - za) - ya, xa * ya - beta * za
        xa, ya, za = x + h2 * a2, y + h2 * b2, z + h2 * c2
        a3, b3, c3 = sigma * (ya - xa), xa * (rho - za) - ya, xa * ya - beta * za
        xa, ya, za = x + dt * a3, y + dt * b3, z + dt * c3
        a4, b4, c4 = sigma * (ya - xa), xa * (rho - za) - ya, xa * ya - beta * za
        x += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        y += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        z += h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        out[i] = x, y, z
    return out


def rossler(n: int, dt: float = 0.01, x0=(1.0, 1.0, 0.0), a: float = 0.2, b: float = 0.2,
            c: float = 5.7) -> np.ndarray:
    """The Rossler system ``x' = -y - z, y' = x + a y, z' = b + z (x - c)``, ``n`` RK4 steps of
    ``dt`` from ``x0``; returns shape (n + 1, 3). On its attractor (the classical a = b = 0.2,
    c = 5.7) x and y turn about the origin about once per 6.1 time units, |x| < 13."""
    x, y, z = map(float, x0)
    out = np.empty((n + 1, 3))
    out[0] = x, y, z
    h2, h6 = 0.5 * dt, dt / 6.0

    def f(x, y, z):
        return -y - z, x + a * y, b + z * (x - c)
    for i in range(1, n + 1):
        k1 = f(x, y, z)
        k2 = f(x + h2 * k1[0], y + h2 * k1[1], z + h2 * k1[2])
        k3 = f(x + h2 * k2[0], y + h2 * k2[1], z + h2 * k2[2])
        k4 = f(x + dt * k3[0], y + dt * k3[1], z + dt * k3[2])
        x += h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        y += h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        z += h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        out[i] = x, y, z
    return out


def mackey_glass(n: int, dt: float = 0.1, history=1.2, tau: float = 17.0, beta: float = 0.2,
                 gamma: float = 0.1, power: float = 10.0) -> np.ndarray:
    """The Mackey-Glass delay equation ``x'(t) = beta x(t - tau) / (1 + x(t - tau)^power) -
    gamma x(t)``, ``n`` RK4 steps of ``dt`` (``tau / dt`` must be a whole number; the delayed
    value at a half step is the mean of its two neighbours). ``history`` is x on [-tau, 0]: a
    number, or an array of ``tau / dt + 1`` values. Returns x at t = 0, dt, ..., n dt, shape
    (n + 1,). With tau = 17 the motion is chaotic, 0.2 < x < 1.45, mean about 0.9, and its
    dominant period about 50 time units."""
    m = round(tau / dt)
    if m < 1 or abs(m * dt - tau) > 1e-9 * tau:
        raise DisturbanceError(f"mackey_glass: tau / dt = {tau / dt!r} must be a whole number")
    hist = np.full(m + 1, float(history)) if np.ndim(history) == 0 else \
        np.array(history, dtype=float)
    if hist.shape != (m + 1,):
        raise DisturbanceError(f"mackey_glass: history has {hist.size} values, {m + 1} needed")
    x = hist.tolist() + [0.0] * n          # x[i] is x at t = (i - m) dt (floats: fast)
    h2, h6 = 0.5 * dt, dt / 6.0

    def g(xd):
        return beta * xd / (1.0 + xd ** power)
    for i in range(m, n + m):
        xi, d0, d1 = x[i], x[i - m], x[i - m + 1]
        dm = 0.5 * (d0 + d1)
        gd0, gdm, gd1 = g(d0), g(dm), g(d1)
        k1 = gd0 - gamma * xi
        k2 = gdm - gamma * (xi + h2 * k1)
        k3 = gdm - gamma * (xi + h2 * k2)
        k4 = gd1 - gamma * (xi + dt * k3)
        x[i + 1] = xi + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return np.array(x[m:])


#: per generated source: (model step, transient discarded, calibration span [both in time
#: units of the system], function of (steps, step, rng) -> the observed coordinate)
GENERATORS = {
    "lorenz": (0.005, 50.0, 1000.0, lambda n, dt, rng: lorenz(
        n, dt, x0=(1.0, 1.0, 1.0) + rng.uniform(-1.0, 1.0, 3))[:, 0]),
    "mackey-glass": (0.1, 1000.0, 5000.0, lambda n, dt, rng: mackey_glass(
        n, dt, history=1.2 + rng.uniform(-0.1, 0.1))),
    "rossler": (0.01, 200.0, 1000.0, lambda n, dt, rng: rossler(
        n, dt, x0=(1.0, 1.0, 0.0) + rng.uniform(-0.5, 0.5, 3))[:, 0]),
}
#: every ``disturbance.source``: ``square`` is a square wave of +-rms (a square wave's RMS is
#: its amplitude) and period time_scale s, starting at +rms (:func:`square_wave`)
SOURCES = ("none", "file") + tuple(GENERATORS) + ("square",)


def square_wave(*, t_end: float, amp: float, period: float, joint: int = 1) -> DisturbanceSeries:
    """A square-wave torque of +-``amp`` [N m] and ``period`` [s] on ``joint``, +amp over the
    first half period, covering [0, t_end] s; each edge is a ramp of 1e-6 period (the series is
    read by linear interpolation)."""
    if not (math.isfinite(period) and period > 0 and math.isfinite(amp)):
        raise DisturbanceError(f"square wave: amp = {amp!r} N m, period = {period!r} s: finite, "
                               f"period > 0")
    halves = int(math.ceil(t_end / (0.5 * period))) + 1
    if halves > 10_000_000:
        raise DisturbanceError(f"square wave: {halves:,} half periods: raise time_scale")
    edge = 1e-6 * period
    t, d = [0.0], [amp]
    for i in range(1, halves + 1):
        te, sign = i * 0.5 * period, (-1.0) ** (i - 1)
        t += [te - edge, te]
        d += [sign * amp, -sign * amp]
    zero = np.zeros(len(t))
    d = np.array(d)
    d1, d2 = (d, zero) if joint == 1 else (zero, d)
    return from_arrays(t, d1, d2, source=f"square wave (+-{amp:g} N m, period {period:g} s, "
                                         f"joint {joint})")


def chaotic_series(kind: str, *, t_end: float, rms: float = 1.0, time_scale: float = 1.0,
                   seed: int = 1, joint: int = 1) -> DisturbanceSeries:
    """A chaotic disturbance torque on ``joint`` (1 or 2; the other joint gets zero), covering
    [0, t_end] s.

    ``kind``: ``"lorenz"`` (x of the Lorenz system), ``"mackey-glass"`` (tau = 17) or
    ``"rossler"`` (x of the Rossler system), integrated by RK4 at the step :data:`GENERATORS`
    gives, from an initial condition drawn with ``numpy.random.default_rng(seed)``, a transient
    (:data:`GENERATORS`, in time units of the system) discarded. ``time_scale`` [s] is the run
    time of one time unit of the system (Lorenz x, time_scale = 1 s: about 1.3 turns a second
    about a lobe; Mackey-Glass at 0.02 s: its period of about 50 units is about 1 s). The
    samples, spaced model step x time_scale s, are shifted and scaled so that they have mean 0
    and RMS ``rms`` [N m] over the calibration span that follows the transient (1000 time units
    of the system, 5000 for Mackey-Glass: the attractor's statistics, not those of the run), so
    that the series does not depend on ``t_end``: a shorter run (an ``auto`` mode's warm-up)
    sees the start of a longer one's, and the RMS over a run is ``rms`` only approximately
    (:meth:`DisturbanceSeries.rms`). Cached: the same arguments give the same array object."""
    if kind not in GENERATORS:
        raise DisturbanceError(f"chaotic_series: kind {kind!r}: allowed {', '.join(GENERATORS)}")
    return _chaotic(kind, float(t_end), float(rms), float(time_scale), int(seed), int(joint))


@lru_cache(maxsize=16)
def _chaotic(kind, t_end, rms, time_scale, seed, joint):
    for name, v in (("t_end", t_end), ("rms", rms), ("time_scale", time_scale)):
        if not (math.isfinite(v) and (v > 0 or (name == "rms" and v == 0))):
            raise DisturbanceError(f"chaotic_series: {name} = {v!r} must be a finite number "
                                   f"{'>= 0' if name == 'rms' else '> 0'}")
    if joint not in (1, 2):
        raise DisturbanceError(f"chaotic_series: joint = {joint!r}: 1 or 2")
    dt, transient, calibration, make = GENERATORS[kind]
    n_keep = int(math.ceil(t_end / (dt * time_scale))) + 1
    n_skip = int(round(transient / dt))
    n_cal = int(round(calibration / dt))
    if n_keep + n_skip > 50_000_000:
        raise DisturbanceError(f"chaotic_series: {n_keep:,} samples (t_end / (step x "
                               f"time_scale)) is too many: raise time_scale")
    x = make(max(n_keep, n_cal) + n_skip, dt, np.random.default_rng(seed))[n_skip:]
    cal = x[:n_cal]
    mean = float(cal.mean())
    s = float(np.sqrt(np.mean((cal - mean) ** 2)))
    x = x[:n_keep] - mean
    x = x * (rms / s) if s > 0 else x
    t = np.arange(n_keep) * (dt * time_scale)
    zero = np.zeros_like(x)
    d1, d2 = (x, zero) if joint == 1 else (zero, x)
    src = f"{kind} (rms {rms:g} N m, time scale {time_scale:g} s, seed {seed}, joint {joint})"
    series = from_arrays(t, d1, d2, source=src)
    series.t.setflags(write=False)
    series.d.setflags(write=False)
    return series


def communication_times(n: int, comm_divisor: int, Ts: float) -> np.ndarray:
    """The communication points of ``n`` samples: t_i = i h, h = Ts / comm_divisor, i = 0 ..
    n comm_divisor - 1 [s], the same floats as the master's ``(k M + j) h``."""
    return np.arange(n * comm_divisor) * (Ts / comm_divisor)


# ---------------------------------------------------------------------------------------------
# Measurement noise
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian measurement noise on the controller's inputs: ``theta_sigma`` [rad] on theta1
    and theta2, ``omega_sigma`` [rad/s] on omega1 and omega2, draws from ``seed``."""

    theta_sigma: float = 0.0
    omega_sigma: float = 0.0
    seed: int = 1

    @property
    def active(self) -> bool:
        """False when both sigmas are zero: then nothing is added at all."""
        return self.theta_sigma != 0.0 or self.omega_sigma != 0.0

    def draws(self, n: int) -> np.ndarray:
        """The noise of ``n`` samples, shape (n, 4), columns theta1, theta2, omega1, omega2
        [rad, rad, rad/s, rad/s]: ``default_rng(seed).standard_normal((n, 4))`` times the
        sigmas (so a longer run extends a shorter one's draws)."""
        z = np.random.default_rng(self.seed).standard_normal((n, 4))
        return z * np.array([self.theta_sigma, self.theta_sigma, self.omega_sigma,
                             self.omega_sigma])

    def for_outputs(self, n: int, names) -> np.ndarray:
        """:meth:`draws` with one column per name of ``names`` (plant output names; a name
        that is not measured gets 0), C-contiguous float64."""
        d = self.draws(n)
        out = np.zeros((n, len(names)))
        for j, name in enumerate(names):
            if name in MEASURED:
                out[:, j] = d[:, MEASURED.index(name)]
        return np.ascontiguousarray(out)


# ---------------------------------------------------------------------------------------------
# Scenario tables
# ---------------------------------------------------------------------------------------------
#: keys of ``[noise]`` and their types
NOISE_KEYS = {"theta_sigma": float, "omega_sigma": float, "seed": int}
#: keys of ``[disturbance]`` and their types
DISTURBANCE_KEYS = {"source": str, "file": str, "rms": float, "time_scale": float,
                    "joint": int, "seed": int}


def _typed(where: str, key: str, value, want):
    if want is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise DisturbanceError(f"{where}.{key} = {value!r}: a finite number is required")
        return float(value)
    if want is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise DisturbanceError(f"{where}.{key} = {value!r}: a whole number is required")
        return value
    if not isinstance(value, str):
        raise DisturbanceError(f"{where}.{key} = {value!r}: a string is required")
    return value


def check_noise_table(table: dict, where: str = "noise") -> dict:
    """The ``[noise]`` table checked (known keys, types, sigmas >= 0, seed >= 0), as plain data."""
    out = {}
    for k, v in table.items():
        if k not in NOISE_KEYS:
            raise DisturbanceError(f"{where}.{k}: unknown key (known: {', '.join(NOISE_KEYS)})")
        out[k] = _typed(where, k, v, NOISE_KEYS[k])
    for k in ("theta_sigma", "omega_sigma"):
        if out.get(k, 0.0) < 0:
            unit = "rad" if k.startswith("theta") else "rad/s"
            raise DisturbanceError(f"{where}.{k} = {out[k]!r}: a standard deviation ({unit}) "
                                   f"is >= 0")
    if out.get("seed", 1) < 0:
        raise DisturbanceError(f"{where}.seed = {out['seed']!r}: a seed is >= 0")
    return out


def check_disturbance_table(table: dict, where: str = "disturbance") -> dict:
    """The ``[disturbance]`` table checked (known keys, types, ranges, the keys its source
    uses), as plain data; a file is not read here (:func:`disturbance_of` reads it)."""
    out = {}
    for k, v in table.items():
        if k not in DISTURBANCE_KEYS:
            raise DisturbanceError(f"{where}.{k}: unknown key (known: "
                                   f"{', '.join(DISTURBANCE_KEYS)})")
        out[k] = _typed(where, k, v, DISTURBANCE_KEYS[k])
    _check_source_keys(out, where)
    _check_generator_ranges(out, where)
    return out


def _check_source_keys(out: dict, where: str) -> None:
    """The source is known and the table has exactly the keys it uses: ``file`` for a file, the
    generator keys (rms, time_scale, joint, seed) only for a generated source."""
    source = out.get("source", "file" if "file" in out else "none")
    if source not in SOURCES:
        raise DisturbanceError(f"{where}.source = {source!r}: allowed {', '.join(SOURCES)}")
    if source == "file" and "file" not in out:
        raise DisturbanceError(f"{where}.source = \"file\" needs {where}.file (a CSV of t, d1[, d2])")
    generated = ("rms", "time_scale", "joint", "seed")
    if source == "square" and "seed" in out:
        raise DisturbanceError(f"{where}.seed applies to a chaotic source, not to a square wave")
    if source in ("none", "file"):
        extra = [k for k in generated if k in out]
        if extra:
            raise DisturbanceError(f"{where}.{extra[0]} applies to a generated source "
                                   f"({', '.join(GENERATORS)}), not to source = {source!r}")
    if source != "file" and "file" in out:
        raise DisturbanceError(f"{where}.file applies to source = \"file\", not {source!r}")


def _check_generator_ranges(out: dict, where: str) -> None:
    """The generator keys in range: rms >= 0 [N m], time_scale > 0 [s], joint 1 or 2, seed >= 0."""
    if out.get("rms", 1.0) < 0:
        raise DisturbanceError(f"{where}.rms = {out['rms']!r}: an RMS (N m) is >= 0")
    if out.get("time_scale", 1.0) <= 0:
        raise DisturbanceError(f"{where}.time_scale = {out['time_scale']!r}: must be > 0 s")
    if out.get("joint", 1) not in (1, 2):
        raise DisturbanceError(f"{where}.joint = {out['joint']!r}: 1 or 2")
    if out.get("seed", 1) < 0:
        raise DisturbanceError(f"{where}.seed = {out['seed']!r}: a seed is >= 0")


def noise_of(scenario) -> MeasurementNoise | None:
    """The scenario's measurement noise, or None when it has none (both sigmas 0)."""
    table = getattr(scenario, "noise", None) or {}
    n = MeasurementNoise(float(table.get("theta_sigma", 0.0)), float(table.get("omega_sigma", 0.0)),
                         int(table.get("seed", 1)))
    return n if n.active else None


@lru_cache(maxsize=16)
def _read_cached(path: str, mtime_ns: int, size: int) -> DisturbanceSeries:
    del mtime_ns, size  # the cache key only
    return read_csv(path)


def disturbance_of(scenario, t_end: float | None = None) -> DisturbanceSeries | None:
    """The scenario's external disturbance covering [0, t_end] s (default the scenario's
    t_end), or None when it has none; a file is read (and cached per path, modification time
    and size) and checked to cover the run."""
    table = getattr(scenario, "disturbance", None) or {}
    source = table.get("source", "file" if "file" in table else "none")
    t_end = float(scenario.t_end if t_end is None else t_end)
    if source == "none":
        return None
    if source == "file":
        path = Path(table["file"])
        try:
            st = path.stat()
        except OSError as exc:
            raise DisturbanceError(f"disturbance.file = {table['file']!r}: "
                                   f"{exc.strerror or exc}") from None
        series = _read_cached(str(path), st.st_mtime_ns, st.st_size)
    elif source == "square":
        series = square_wave(t_end=t_end, amp=table.get("rms", 1.0),
                             period=table.get("time_scale", 1.0), joint=table.get("joint", 1))
    else:
        series = chaotic_series(source, t_end=t_end, rms=table.get("rms", 1.0),
                                time_scale=table.get("time_scale", 1.0),
                                seed=table.get("seed", 1), joint=table.get("joint", 1))
    series.check_covers(t_end)
    return series


def has_inputs(scenario) -> bool:
    """True when the scenario asks for measurement noise, an external disturbance, an encoder
    or a reference input."""
    table = getattr(scenario, "disturbance", None) or {}
    source = table.get("source", "file" if "file" in table else "none")
    return noise_of(scenario) is not None or source != "none" \
        or bool(getattr(scenario, "encoder", None)) or bool(getattr(scenario, "reference", None))


def loop_inputs(scenario) -> dict:
    """``{"noise": MeasurementNoise | None, "disturbance": DisturbanceSeries | None}`` for
    :meth:`harness.engine.master.CosimSession.run` and
    :func:`harness.engine.reference.run_reference_loop`, and ``"encoder"``
    (:func:`harness.scenario.encoder.encoder_of`) and ``"reference"``
    (:func:`harness.scenario.reference_input.reference_of`, ramped in over the run's ``ref_ramp``) when
    the scenario (or RunSpec) has them."""
    from harness.scenario.encoder import encoder_of
    from harness.scenario.reference_input import reference_of
    out = {"noise": noise_of(scenario), "disturbance": disturbance_of(scenario)}
    enc = encoder_of(scenario)
    if enc is not None:
        out["encoder"] = enc
    if getattr(scenario, "reference", None):
        out["reference"] = reference_of(scenario, ramp=_ref_ramp(scenario))
    return out


def _ref_ramp(scenario) -> float:
    """The ramp-in (s) of the run's (a RunSpec's) or the scenario's controller values."""
    from dobcore.fmu.variables import params_from_values
    ctrl = dict(getattr(scenario, "controller", {}) or {})
    ctrl["predictor"] = "estimate"
    return float(params_from_values(ctrl).ref_ramp)
