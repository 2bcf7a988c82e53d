"""The controller FMU's variables: the one table that the slave registers, the modelDescription
is completed from, and the harness connects by. No FMI import here: plain data.

Value references are the positions in :data:`VARIABLES` (pythonfmu numbers variables in the
order they are registered). Parameters map one-to-one onto fields of
:class:`~dobcore.params.ControllerParams` (``field``) or of its ``attractor`` sub-object
(``attractor.<field>``).

Parameters are of two kinds: those a user of the FMU sets (the plant's nominal model, gains,
references, the predictor and its embedding), and ``advanced`` ones, implementation choices whose
defaults are the tested design (search, solver, re-seeding, the local fit's regularisation,
gate and Theiler window, the library's switch-on, the backend). An advanced parameter keeps its
name and value reference; its description starts with ``advanced:`` in the modelDescription,
and the README's table lists only the others (docs/fmu/parameters.md lists every variable).
"""
from __future__ import annotations

from dataclasses import dataclass

import math

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams, ControllerParams

__all__ = ["FmuVariable", "VARIABLES", "BY_NAME", "INPUTS", "OUTPUTS", "PARAMETERS",
           "STATUS_VARIABLE", "value_reference", "params_from_values", "check_value", "ANGLE_MAX",
           "RATE_MAX", "STRING_MAX"]


@dataclass(frozen=True)
class FmuVariable:
    """One FMU variable. ``type`` is Real, Integer, Boolean or String; ``field`` is the
    ControllerParams path a parameter sets (None for inputs and outputs)."""

    name: str
    causality: str
    type: str
    description: str
    unit: str | None = None
    start: object = None
    min: float | None = None
    max: float | None = None
    field: str | None = None
    advanced: bool = False

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        if self.type == "Real":
            return "continuous"
        return "discrete"

    @property
    def initial(self) -> str | None:
        if self.causality == "parameter":
            return "exact"
        if self.causality in ("output", "local"):
            return "exact"
        return None


_C = ControllerParams()
_A = AttractorParams()

#: bounds of the measured inputs and references: |angle| <= ANGLE_MAX rad, |rate| <= RATE_MAX rad/s.
#: Far beyond any manipulator, and small enough that the observer and the PD law stay finite.
ANGLE_MAX = 1e6
RATE_MAX = 1e6
#: longest String parameter value (bytes of UTF-8)
STRING_MAX = 64


def _par(name, type_, description, unit=None, field=None, min=None, max=None, advanced=False):
    field = field or name
    obj, attr = (_A, field.split(".", 1)[1]) if field.startswith("attractor.") else (_C, field)
    if advanced:
        description = "advanced: " + description
    return FmuVariable(name, "parameter", type_, description, unit, getattr(obj, attr), min, max,
                       field, advanced)


VARIABLES: tuple[FmuVariable, ...] = (
    # measured inputs and external references
    FmuVariable("theta1", "input", "Real", "measured angle of link 1 from the downward vertical", "rad", 0.0, -ANGLE_MAX, ANGLE_MAX),
    FmuVariable("theta2", "input", "Real", "measured joint angle of link 2 relative to link 1", "rad", 0.0, -ANGLE_MAX, ANGLE_MAX),
    FmuVariable("omega1", "input", "Real", "measured rate of axis 1", "rad/s", 0.0, -RATE_MAX, RATE_MAX),
    FmuVariable("omega2", "input", "Real", "measured rate of axis 2", "rad/s", 0.0, -RATE_MAX, RATE_MAX),
    FmuVariable("theta1_ref", "input", "Real", "reference of axis 1 (used when ref_source = input)", "rad", 0.0,
                -ANGLE_MAX, ANGLE_MAX),
    FmuVariable("theta2_ref", "input", "Real", "reference of axis 2 (used when ref_source = input)", "rad", 0.0,
                -ANGLE_MAX, ANGLE_MAX),
    # outputs
    FmuVariable("tau1", "output", "Real", "torque command of axis 1, held over the sample", "N.m", 0.0),
    FmuVariable("tau2", "output", "Real", "torque command of axis 2 (0 when passive)", "N.m", 0.0),
    FmuVariable("d_est1", "output", "Real", "DOB estimate of the disturbance on axis 1", "N.m", 0.0),
    FmuVariable("d_est2", "output", "Real", "DOB estimate of the disturbance on axis 2", "N.m", 0.0),
    FmuVariable("d_fb1", "output", "Real", "disturbance fed back on axis 1 (predicted or estimated)", "N.m", 0.0),
    FmuVariable("d_fb2", "output", "Real", "disturbance fed back on axis 2 (0 when passive)", "N.m", 0.0),
    FmuVariable("ref1", "output", "Real", "reference of axis 1 in use", "rad", 0.0),
    FmuVariable("ref2", "output", "Real", "reference of axis 2 in use", "rad", 0.0),
    FmuVariable("predictor_ready", "output", "Boolean",
                "true once every actuated axis's predictor makes its own predictions", None, False),
    # parameters: controller
    _par("Ts", "Real", "controller sample time; the controller samples at k*Ts", "s", min=0.0, max=100.0),
    _par("Jn1", "Real", "nominal inertia of axis 1, constant part (Jn1 + Jn1_cos cos theta2)", "kg.m2", min=0.0,
         max=1e6),
    _par("Jn1_cos", "Real", "nominal inertia of axis 1, coefficient of cos theta2", "kg.m2", min=-1e6,
         max=1e6),
    _par("Jn2", "Real", "nominal inertia of axis 2, constant part", "kg.m2", min=0.0, max=1e6),
    _par("Jn2_cos", "Real", "nominal inertia of axis 2, coefficient of cos theta2", "kg.m2", min=-1e6,
         max=1e6),
    _par("dob_cutoff", "Real", "DOB low-pass cutoff g (with both axes actuated: below the computed stable bound)",
         "rad/s", min=0.0, max=1e6),
    _par("kp1", "Real", "PD stiffness of axis 1 (acceleration level)", "1/s2", min=0.0, max=1e9),
    _par("kd1", "Real", "PD damping of axis 1 (acceleration level)", "1/s", min=0.0, max=1e6),
    _par("kp2", "Real", "PD stiffness of axis 2", "1/s2", min=0.0, max=1e9),
    _par("kd2", "Real", "PD damping of axis 2", "1/s", min=0.0, max=1e6),
    _par("tau_max1", "Real", "torque limit of axis 1", "N.m", min=0.0, max=1e9),
    _par("tau_max2", "Real", "torque limit of axis 2", "N.m", min=0.0, max=1e9),
    _par("actuated1", "Boolean", "axis 1 is actuated"),
    _par("actuated2", "Boolean", "axis 2 is actuated (the paper leaves it passive)"),
    _par("ref_source", "String", "reference source: internal (sine with ramp-in) or input"),
    _par("ref_amp1", "Real", "amplitude of the internal sine reference of axis 1", "rad", min=0.0,
         max=1e3),
    _par("ref_freq1", "Real", "frequency of the internal sine reference of axis 1", "Hz", min=0.0,
         max=1e3),
    _par("ref_amp2", "Real", "amplitude of the internal sine reference of axis 2", "rad", min=0.0,
         max=1e3),
    _par("ref_freq2", "Real", "frequency of the internal sine reference of axis 2", "Hz", min=0.0,
         max=1e3),
    _par("ref_ramp", "Real", "ramp-in time of the internal references (smoothstep)", "s", min=0.0,
         max=1e9),
    _par("predictor", "String",
         "fed-back disturbance: none | estimate | linear | attractor | attractor_literal"),
    # parameters: attractor predictor
    _par("q", "Integer", "embedding dimension", field="attractor.q", min=1, max=32),
    _par("tau", "Real", "embedding delay (a whole multiple of Ts; the default is rounded to whole samples)", "s",
         field="attractor.tau", min=0.0,
         max=1e4),
    _par("N", "Integer", "number of nearest neighbours (>= q + 1)", field="attractor.N", min=2, max=1000),
    _par("library_size", "Integer", "cap of the sliding attractor library (points)",
         field="attractor.library_size", min=1, max=1_000_000),
    _par("ridge", "Real", "ridge regularisation relative to the trace of the scatter matrix",
         field="attractor.ridge", min=0.0, max=1e6, advanced=True),
    _par("expansion", "String", "centroid | nearest (eq. 4 as printed)", field="attractor.expansion",
         advanced=True),
    _par("shrink_to", "String", "persistence | zero: what the ridge pulls the local map toward",
         field="attractor.shrink_to", advanced=True),
    _par("theiler", "Real", "Theiler window (a whole multiple of Ts; the default is rounded to whole samples)", "s",
         field="attractor.theiler",
         min=0.0, max=1e4, advanced=True),
    _par("gate", "Real", "distance gate in global standard deviations (0 = off)",
         field="attractor.gate", min=0.0, max=1e6, advanced=True),
    _par("min_library", "Integer", "library points before the predictor switches on",
         field="attractor.min_library", min=1, max=1_000_000, advanced=True),
    _par("search", "String", "tracking (O(N) per sample) | exact (scan the library)",
         field="attractor.search", advanced=True),
    _par("reseed_every", "Integer", "samples between exact neighbour re-seeds (0 = automatic)",
         field="attractor.reseed_every", min=0, max=1_000_000_000, advanced=True),
    _par("solver", "String", "normal (closed form) | lstsq (SVD)", field="attractor.solver",
         advanced=True),
    # status for the native loader: nonzero after a call that failed (fmi2Error)
    FmuVariable("error_status", "local", "Integer",
                "1 when the last call failed (the loader returns fmi2Error then); 0 otherwise",
                None, 0),
    # added after error_status so that every earlier value reference stays as it was
    _par("backend", "String", "implementation of the per-sample path: compiled (C kernel) | python "
         "(the readable reference, slow); same algorithm, results equal to rounding", advanced=True),
    # appended so that every earlier value reference stays as it was
    _par("output_delay", "Integer", "samples between the controller's output and its application at "
         "the plant: -1 = auto (detected from the controller's own data, see output_delay_detected), "
         "0 = none (Gauss-Seidel masters), 1 = one sample (Jacobi masters at h = Ts)", min=-1, max=1),
    # appended so that every earlier value reference stays as it was
    _par("blend_time", "Real", "time constant of the evidence that moves the fed-back value between "
         "the DOB estimate and the attractor prediction (0 = the prediction as it is)", "s",
         field="attractor.blend_time", min=0.0, max=1e6),
    # appended so that every earlier value reference stays as it was
    _par("rate_source", "String", "where each axis's rate comes from: input (omega1, omega2) | angle "
         "(formed from the sampled angle inside the observer; omega1, omega2 not read) | angle_lead "
         "(the same with its half sample of lag removed, at 1.9x the angle noise)"),
    # appended so that every earlier value reference stays as it was
    FmuVariable("output_delay_detected", "output", "Integer",
                "output delay compensated in the last sample (0 or 1): with output_delay = -1 (auto) "
                "the controller's detection, else the setting", None, 0),
)

BY_NAME = {v.name: v for v in VARIABLES}
INPUTS = tuple(v for v in VARIABLES if v.causality == "input")
OUTPUTS = tuple(v for v in VARIABLES if v.causality == "output")
PARAMETERS = tuple(v for v in VARIABLES if v.causality == "parameter")
STATUS_VARIABLE = BY_NAME["error_status"]


def value_reference(name: str) -> int:
    """Value reference of a variable (its position in :data:`VARIABLES`)."""
    for i, v in enumerate(VARIABLES):
        if v.name == name:
            return i
    raise KeyError(f"the controller FMU has no variable {name!r}")


def params_from_values(values: dict) -> ControllerParams:
    """ControllerParams from a {parameter name: value} mapping (FMU names)."""
    from dataclasses import replace
    top, att = {}, {}
    for name, value in values.items():
        field = BY_NAME[name].field
        if field.startswith("attractor."):
            att[field.split(".", 1)[1]] = value
        else:
            top[field] = value
    return replace(ControllerParams(), attractor=replace(AttractorParams(), **att), **top)


def _check_number(v: FmuVariable, value):
    """A Real as float (finite) or an Integer as int, or ParameterError."""
    if v.type == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(v.name, value, "a real number")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(v.name, value, "a finite number")
    elif isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(v.name, value, "a whole number")
    return value


def _check_string(v: FmuVariable, value) -> str:
    if not isinstance(value, str):
        raise ParameterError(v.name, value, "a string")
    if len(value.encode("utf-8", "surrogatepass")) > STRING_MAX or "\x00" in value:
        raise ParameterError(v.name, value[:80], f"a string of at most {STRING_MAX} bytes without NUL")
    return value


def check_value(v: FmuVariable, value):
    """``value`` as variable ``v`` holds it, or :class:`~dobcore.errors.ParameterError` naming
    the variable, the value and what is allowed: the type, finiteness, the table's min/max
    (the modelDescription's bounds) and, for strings, at most :data:`STRING_MAX` bytes. The one
    check of the FMU interface: the setters, initialisation and the state reader use it."""
    if v.type == "Boolean":
        if not isinstance(value, (bool, int)) or isinstance(value, int) and value not in (0, 1):
            raise ParameterError(v.name, value, "true or false")
        return bool(value)
    if v.type not in ("Real", "Integer"):
        return _check_string(v, value)
    value = _check_number(v, value)
    lo = -math.inf if v.min is None else v.min
    hi = math.inf if v.max is None else v.max
    if not lo <= value <= hi:
        unit = f" {v.unit}" if v.unit else ""
        raise ParameterError(v.name, value, f"within [{lo:g}, {hi:g}]{unit} (the modelDescription's min/max)")
    return value
