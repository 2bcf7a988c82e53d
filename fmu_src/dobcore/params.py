"""Validated parameter objects of the controller core.

Each object is a frozen dataclass with defaults equal to the paper scenario at the project's
design setting (Ts = 10 ms, g = 100 rad/s, q = 3, tau = 80 ms, N = 16) and a
``validate`` method that raises :class:`~dobcore.errors.ParameterError` naming the parameter,
the value and what is allowed. Times are in seconds, angles in rad, inertias in kg m^2,
torques in N m.

Rounding rule for delays: a delay given in seconds must be a whole multiple of Ts within a
relative tolerance of 1e-9; otherwise it is refused (no silent rounding). See
:func:`seconds_to_samples`. The one exception is a delay left at its default (``tau = 0.08 s``,
``theiler = 0.1 s``), which reads as "about that long": at a Ts it is not a multiple of, it is
rounded to the nearest whole number of samples (halves to even, at least 1 sample for tau when
q > 1; :func:`default_samples`), so that any Ts runs at the defaults (Ts = 15 ms: tau 5 samples =
75 ms, Theiler window 7 samples = 105 ms). Where the default is a multiple (Ts = 10 ms) nothing
changes. A value set away from the default must still be a whole multiple.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from .errors import ParameterError

__all__ = [
    "PREDICTOR_KINDS",
    "BACKENDS",
    "AUTO",
    "AttractorParams",
    "AttractorNumbers",
    "ControllerParams",
    "seconds_to_samples",
    "default_samples",
    "literal_attractor_params",
    "literal_overrides",
    "LITERAL_FIELDS",
]

#: ``output_delay = AUTO``: the controller detects its output delay (0 or 1) from its own data
#: (an Integer, as hosts have always set it; -1 because 0 and 1 count samples of delay).
AUTO = -1

#: Predictor kinds, as the FMU parameter ``predictor`` spells them.
PREDICTOR_KINDS = ("none", "estimate", "linear", "attractor", "attractor_literal")

#: Longest delay-vector span and Theiler window, in samples: bounds the history the predictor
#: keeps (8 bytes a sample and axis), so that no setting asks for more memory than a machine has.
MAX_WINDOW_SAMPLES = 10_000_000

#: Implementations of the per-sample path (the parameter ``backend``).
BACKENDS = ("compiled", "python")


def _finite(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "a real number")
    if not math.isfinite(value):
        raise ParameterError(name, value, "a finite number")


def _positive(name, value):
    _finite(name, value)
    if value <= 0:
        raise ParameterError(name, value, "> 0")


def _nonneg(name, value):
    _finite(name, value)
    if value < 0:
        raise ParameterError(name, value, ">= 0")


def _int_at_least(name, value, low, why=""):
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(name, value, "a whole number")
    if value < low:
        raise ParameterError(name, value, f">= {low}", why)
    return value


def seconds_to_samples(name: str, seconds: float, Ts: float, minimum: int = 0) -> int:
    """Convert a duration in seconds to a whole number of samples of period ``Ts``.

    Raises :class:`ParameterError` when ``seconds`` is not a whole multiple of ``Ts``
    (relative tolerance 1e-9) or gives fewer than ``minimum`` samples.

    >>> seconds_to_samples("tau", 0.08, 0.01)
    8
    """
    _nonneg(name, seconds)
    ratio = seconds / Ts
    n = round(ratio)
    if abs(ratio - n) > 1e-9 * max(1.0, abs(ratio)):
        raise ParameterError(
            name, seconds, f"a whole multiple of Ts = {Ts:g} s",
            f"{seconds:g} s is {ratio:.6g} samples")
    if n < minimum:
        raise ParameterError(name, seconds, f">= {minimum} x Ts = {minimum * Ts:g} s")
    return int(n)


def default_samples(name: str, seconds: float, default: float, Ts: float, minimum: int = 0) -> int:
    """Like :func:`seconds_to_samples`, but a duration equal to its ``default`` is rounded to the
    nearest whole number of samples (Python's round: halves to even; at least ``minimum``)
    instead of being refused when it is not a whole multiple of Ts (see the module docstring).

    >>> default_samples("theiler", 0.1, 0.1, 0.015), default_samples("tau", 0.08, 0.08, 0.015, 1)
    (7, 5)
    """
    if seconds == default and math.isfinite(Ts) and Ts > 0:
        return max(int(minimum), int(round(seconds / Ts)))
    return seconds_to_samples(name, seconds, Ts, minimum)


@dataclass(frozen=True)
class AttractorNumbers:
    """What :meth:`AttractorParams.run_numbers` derives for a sample time: the delay ``lag``
    and the Theiler window ``theiler`` in samples (lag 1 when q = 1), the samples between
    exact re-seeds ``reseed_every`` (0 in the parameters: max(50, library_size / 100)), the
    value the ridge pulls the first coefficient toward ``prior`` (1 for persistence, 0 for
    zero), the squared gate over all q coordinates ``gate2 = gate^2 q``, and the per-sample
    weight of the evidence blend's exponential averages ``blend_alpha = 1 - exp(-Ts /
    blend_time)`` (0 when ``blend_time`` is 0: no blend)."""

    lag: int
    theiler: int
    reseed_every: int
    prior: float
    gate2: float
    blend_alpha: float = 0.0


@dataclass(frozen=True)
class AttractorParams:
    """Reconstructed-attractor predictor (eqs. 2 and 4).

    Attributes
    ----------
    q : int
        Embedding dimension (>= 1).
    tau : float
        Embedding delay in s, a whole multiple of Ts (>= Ts when q > 1).
    N : int
        Number of nearest neighbours (>= q + 1, so the local affine fit is determined).
    library_size : int
        Cap of the sliding library, in embedded points (>= N + Theiler window + 1).
    ridge : float
        Tikhonov regularisation, relative to the trace of the neighbours' scatter matrix
        (default 2e-3: 1e-2 cost 1.5..3.3x in one-step NRMSE on smooth chaotic series, 1e-3
        lost the gain under rate noise of 10 mrad/s; harness/bench/bench_forecast.py).
    expansion : str
        ``"centroid"`` (affine fit about the neighbours' centroid) or ``"nearest"`` (eq. 4 as
        printed: about the nearest neighbour).
    shrink_to : str
        ``"persistence"`` (ridge pulls the map toward d(k+1) = d(k)) or ``"zero"`` (plain ridge).
    theiler : float
        Theiler window in s: neighbours are at least this much older than the query.
    gate : float
        Distance gate, as a fraction of the global standard deviation of the series; when the
        farthest neighbour is farther than ``gate * std`` per coordinate, the predictor falls
        back to the last value. 0 disables the gate. Default 0.2: at 0.1 it fell back on 5..10 %
        of the samples of smooth chaotic series (21..42x pyEDM's NRMSE); the evidence blend of
        the controller now does the rest of its old job.
    min_library : int
        Points in the library before the predictor switches on (``ready``); until then it
        returns the last value (the DOB estimate).
    search : str
        ``"tracking"`` (fast: candidates are the time-successors of the last neighbours, with an
        exact re-seed every ``reseed_every`` samples) or ``"exact"`` (brute force every sample).
    reseed_every : int
        Samples between exact re-seeds of the tracked neighbours; 0 picks max(50, library_size/100).
    solver : str
        ``"normal"`` (normal equations, fast) or ``"lstsq"`` (SVD least squares, accurate).
    blend_time : float
        Time constant in s of the evidence that moves the fed-back value between the DOB
        estimate and the prediction (:class:`dobcore.predictors.EvidenceBlend`): exponentially
        weighted over about this long. 0 feeds the prediction back as it is (no blend).
    """

    q: int = 3
    tau: float = 0.08
    N: int = 16
    library_size: int = 3000
    ridge: float = 2e-3
    expansion: str = "centroid"
    shrink_to: str = "persistence"
    theiler: float = 0.1
    gate: float = 0.2
    min_library: int = 200
    search: str = "tracking"
    reseed_every: int = 0
    solver: str = "normal"
    blend_time: float = 1.0

    def lag_samples(self, Ts: float) -> int:
        """Delay in samples, round(tau / Ts) refused unless exact, or the default rounded (see
        the module docstring)."""
        return default_samples("tau", self.tau, _DEFAULT_TAU, Ts, minimum=1 if self.q > 1 else 0)

    def theiler_samples(self, Ts: float) -> int:
        """Theiler window in samples, refused unless exact, or the default rounded."""
        return default_samples("theiler", self.theiler, _DEFAULT_THEILER, Ts)

    def run_numbers(self, Ts: float) -> "AttractorNumbers":
        """The derived numbers both implementations of the predictor run on
        (:class:`dobcore.predictors.AttractorPredictor` and the compiled kernel)."""
        q = self.q
        return AttractorNumbers(
            lag=self.lag_samples(Ts) if q > 1 else 1,
            theiler=self.theiler_samples(Ts),
            reseed_every=self.reseed_every or max(50, self.library_size // 100),
            prior=1.0 if self.shrink_to == "persistence" else 0.0,
            gate2=(self.gate ** 2) * q,
            blend_alpha=-math.expm1(-Ts / self.blend_time) if self.blend_time > 0 else 0.0,
        )

    def validate(self, Ts: float) -> "AttractorParams":
        """Check every field against ``Ts``; return ``self`` (normalised ints) or raise."""
        q = _int_at_least("q", self.q, 1)
        N = _int_at_least("N", self.N, q + 1, "N must be at least q + 1 for the local linear fit")
        span = self.lag_samples(Ts) * (q - 1)
        if span > MAX_WINDOW_SAMPLES:
            raise ParameterError("tau", self.tau, f"(q - 1) x tau <= {MAX_WINDOW_SAMPLES} samples of Ts",
                                 f"the delay vector would span {span} samples of history")
        w = self.theiler_samples(Ts)
        if w > MAX_WINDOW_SAMPLES:
            raise ParameterError("theiler", self.theiler, f"<= {MAX_WINDOW_SAMPLES} samples of Ts")
        need = N + w + 1
        lib = _int_at_least("library_size", self.library_size, need,
                            f"N + Theiler window + 1 = {N} + {w} + 1 points")
        mn = _int_at_least("min_library", self.min_library, N,
                           "the predictor needs N neighbours before it switches on")
        if mn > lib:
            raise ParameterError("min_library", self.min_library, f"<= library_size = {lib}")
        _nonneg("ridge", self.ridge)
        _nonneg("gate", self.gate)
        _nonneg("blend_time", self.blend_time)
        for name, allowed in (("expansion", ("centroid", "nearest")),
                              ("shrink_to", ("persistence", "zero")),
                              ("search", ("tracking", "exact")),
                              ("solver", ("normal", "lstsq"))):
            if getattr(self, name) not in allowed:
                raise ParameterError(name, getattr(self, name), "one of " + ", ".join(allowed))
        rs = _int_at_least("reseed_every", self.reseed_every, 0)
        return replace(self, q=q, N=N, library_size=lib, min_library=mn, reseed_every=rs)


_DEFAULT_TAU = AttractorParams.tau
_DEFAULT_THEILER = AttractorParams.theiler


def literal_attractor_params(base: AttractorParams | None = None) -> AttractorParams:
    """The literal form of eq. 4: expansion about the nearest neighbour, ridge toward zero,
    switched on after 50 points (or N, if larger), no distance gate, the prediction fed back as
    it is (no evidence blend, ``blend_time = 0``). N is kept as given (the first prototype ran
    the literal form with N = 8; the harness's mode sets that). :func:`literal_overrides` says
    which given settings this replaces."""
    base = base or AttractorParams()
    return replace(base, expansion="nearest", shrink_to="zero",
                   min_library=max(50, int(base.N)), gate=0.0, blend_time=0.0)


#: the settings predictor = attractor_literal fixes (literal_attractor_params)
LITERAL_FIELDS = ("expansion", "shrink_to", "min_library", "gate", "blend_time")


def literal_overrides(given: AttractorParams) -> list[tuple[str, object, object]]:
    """(name, given value, value used) of each setting that ``predictor = attractor_literal``
    replaces although it was set away from its default: the override is then said (the FMUs
    log a warning at fmi2ExitInitializationMode, the harness a note), never silent. A setting
    left at its default is not reported."""
    default, used = AttractorParams(), literal_attractor_params(given)
    out = []
    for name in LITERAL_FIELDS:
        g, d, u = getattr(given, name), getattr(default, name), getattr(used, name)
        if g != d and g != u:
            out.append((name, g, u))
    return out


@dataclass(frozen=True)
class ControllerParams:
    """The sampled controller: observer, predictor, PD law and reference, for two axes.

    Nominal inertia of axis i (eq. 7, diag J(theta)): ``Jn_i(theta2) = Jn{i} + Jn{i}_cos *
    cos(theta2)`` in kg m^2. Defaults are the paper plant of the design setting (point masses 1 kg at
    0.5 m, motor inertia 0.5 kg m^2 on axis 1): Jn1 = 1.25, Jn1_cos = 0.5, Jn2 = 0.25.
    The PD law is at acceleration level: a_ref = ref'' + kp e + kd e', u = Jn a_ref + d_fb.

    ``backend`` chooses the implementation of the per-sample path (:func:`dobcore.fmu.runtime.
    make_controller`): ``"compiled"`` (the C kernel ``dobcore._ckernel``, default) or
    ``"python"`` (:class:`dobcore.controller.Controller`, the readable reference). Both compute
    the same algorithm; they differ at rounding level (``tests/kernel/test_compiled_kernel.py``).

    ``output_delay`` is the number of samples between the controller's output and its
    application at the plant: 0 when u(k) acts on [t_k, t_k+1) (a Gauss-Seidel master, the
    paper's sampled loop), 1 when it acts on [t_k+1, t_k+2) (a Jacobi master at h = Ts, or a
    unit delay that breaks the algebraic loop). With 1 the controller compensates the delay
    (see :class:`dobcore.controller.Controller`). ``AUTO`` (-1, the default) starts as 0 and
    switches to 1 and back on the evidence of :mod:`dobcore.delay_detector`.

    ``rate_source`` is where each axis's rate comes from: ``"input"`` (the inputs omega1, omega2,
    a tachometer or the rig's own rate), ``"angle"`` (formed from the sampled angle inside the
    observer, :class:`dobcore.observer.AngleObserver`; omega1, omega2 are then not read) or
    ``"angle_lead"`` (the same with its half sample of lag removed, at 1.9x the angle noise).
    """

    Ts: float = 0.01
    Jn1: float = 1.25
    Jn1_cos: float = 0.5
    Jn2: float = 0.25
    Jn2_cos: float = 0.0
    dob_cutoff: float = 100.0
    kp1: float = 225.0
    kd1: float = 30.0
    kp2: float = 225.0
    kd2: float = 30.0
    tau_max1: float = 30.0
    tau_max2: float = 30.0
    actuated1: bool = True
    actuated2: bool = False
    ref_source: str = "internal"
    ref_amp1: float = 0.3
    ref_freq1: float = 0.7
    ref_amp2: float = 0.0
    ref_freq2: float = 0.7
    ref_ramp: float = 3.0
    predictor: str = "attractor"
    attractor: AttractorParams = field(default_factory=AttractorParams)
    backend: str = "compiled"
    output_delay: int = -1  # AUTO
    rate_source: str = "input"

    def validate(self) -> "ControllerParams":
        _positive("Ts", self.Ts)
        for i in (1, 2):
            a, b = getattr(self, f"Jn{i}"), getattr(self, f"Jn{i}_cos")
            _positive(f"Jn{i}", a)
            _finite(f"Jn{i}_cos", b)
            if abs(b) >= a:
                raise ParameterError(f"Jn{i}_cos", b, f"|Jn{i}_cos| < Jn{i} = {a:g}",
                                     "the nominal inertia must stay positive for every theta2")
            _nonneg(f"kp{i}", getattr(self, f"kp{i}"))
            _nonneg(f"kd{i}", getattr(self, f"kd{i}"))
            _positive(f"tau_max{i}", getattr(self, f"tau_max{i}"))
            _nonneg(f"ref_amp{i}", getattr(self, f"ref_amp{i}"))
            _nonneg(f"ref_freq{i}", getattr(self, f"ref_freq{i}"))
            if not isinstance(getattr(self, f"actuated{i}"), bool):
                raise ParameterError(f"actuated{i}", getattr(self, f"actuated{i}"), "true or false")
        _positive("dob_cutoff", self.dob_cutoff)
        _nonneg("ref_ramp", self.ref_ramp)
        if self.ref_source not in ("internal", "input"):
            raise ParameterError("ref_source", self.ref_source, "one of internal, input")
        if self.rate_source not in ("input", "angle", "angle_lead"):
            raise ParameterError("rate_source", self.rate_source, "one of input, angle, angle_lead")
        if self.backend not in BACKENDS:
            raise ParameterError("backend", self.backend, "one of " + ", ".join(BACKENDS))
        if self.predictor not in PREDICTOR_KINDS:
            raise ParameterError("predictor", self.predictor, "one of " + ", ".join(PREDICTOR_KINDS))
        delay = self._output_delay()
        att = self.attractor
        if self.predictor == "attractor_literal":
            att = literal_attractor_params(att)
        att = att.validate(self.Ts)
        if delay and self.predictor.startswith("attractor") and att.theiler_samples(self.Ts) < 1:
            raise ParameterError("theiler", att.theiler, f">= Ts = {self.Ts:g} s with output_delay = "
                                 f"{'-1 (auto, the default; 0 needs no window)' if delay == AUTO else 1}",
                                 "the two-step fit needs d(j+2) of the newest library row, known one "
                                 "sample after the Theiler window")
        return replace(self, attractor=att, output_delay=delay)

    def _output_delay(self) -> int:
        """``output_delay`` checked: -1 (auto), 0 or 1. The detection of auto reads the measured
        rates: with the rate formed from the angle (``rate_source`` angle, angle_lead) auto is 0
        (docs/fmu/delay-compensation.md)."""
        delay = _int_at_least("output_delay", self.output_delay, AUTO,
                              "-1 (auto), 0 or 1: samples between the controller's output and its application")
        if delay > 1:
            raise ParameterError("output_delay", self.output_delay, "-1 (auto), 0 or 1",
                                 "samples between the controller's output and its application")
        if delay == AUTO and self.rate_source != "input":
            return 0
        return delay

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))
