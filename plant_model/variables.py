"""The plant FMU's variables: the one table from which modelDescription.xml and the C tables follow.

:data:`VARIABLES` lists every variable of ``DoublePendulum.fmu`` once, with its value reference,
causality, unit, start value and lower bound. :func:`model_description_xml` writes the FMI 2.0
modelDescription from it; :func:`c_header` and :func:`c_table` write ``variables.h`` (the
``ValueReference`` enum) and ``variables.c`` (names, units, bounds and start values that the C glue uses
to validate ``fmi2SetReal`` and to set start values). Parameter start values are the defaults of
:class:`plant_model.reference.PlantParams`, so the Python reference and the FMU start identical.

The C model handles each value reference in a ``switch`` compiled with ``-Wswitch-enum -Werror``: a
variable added here and not handled in ``model.c`` fails the build.
"""
from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass, fields
from xml.sax.saxutils import quoteattr

from .reference import PlantParams

__all__ = ["Variable", "VARIABLES", "BY_NAME", "MODEL_IDENTIFIER", "OMEGA_MAX_DEFAULT",
           "model_description_xml", "guid", "c_header", "c_table", "build_description_xml"]

MODEL_IDENTIFIER = "DoublePendulum"

#: Default blow-up bound on |omega1|, |omega2| [rad/s] (about 160 rev/s: far beyond any motion the
#: paper's plant reaches under the 30 N m torque limit, ~10 rad/s, yet far below overflow).
OMEGA_MAX_DEFAULT = 1000.0

#: Default Co-Simulation RK4 step [s] (the prototype's 0.25 ms).
SOLVER_STEP_DEFAULT = 0.25e-3

#: Kinds, as the C glue sees them: a state (output, set only through its start parameter), a computed
#: output, an input, or a fixed parameter.
KINDS = ("state", "output", "input", "parameter")


@dataclass(frozen=True)
class Variable:
    """One scalar Real variable of the FMU.

    ``lower`` is the smallest allowed value (``strict``: the value must be greater than it); ``None``
    means any finite value. ``depends`` lists, for outputs, the states and inputs it depends on.
    """

    name: str
    kind: str
    unit: str
    description: str
    start: float | None = None
    lower: float | None = None
    strict: bool = False
    derivative_of: str | None = None
    depends: tuple[str, ...] = ()


_P = PlantParams()
_STATES = ("theta1", "theta2", "omega1", "omega2")
#: the inputs: the controller's torques, then the external disturbance torques (appended later)
_INPUTS = ("tau1", "tau2", "d_ext1", "d_ext2")
_ALL_IN = _STATES + _INPUTS

_PARAM_DOC = {
    "m1": ("kg", "mass of link 1 (> 0)", 0.0, True),
    "m2": ("kg", "mass of link 2 (> 0)", 0.0, True),
    "l1": ("m", "length of link 1, joint 1 to joint 2 (> 0)", 0.0, True),
    "l2": ("m", "length of link 2, joint 2 to tip (> 0)", 0.0, True),
    "lc1": ("m", "joint 1 to centre of mass of link 1, 0 <= lc1 <= l1", 0.0, False),
    "lc2": ("m", "joint 2 to centre of mass of link 2, 0 <= lc2 <= l2", 0.0, False),
    "I1": ("kg.m2", "inertia of link 1 about its centre of mass (>= 0, 0 = point mass)", 0.0, False),
    "I2": ("kg.m2", "inertia of link 2 about its centre of mass (>= 0, 0 = point mass)", 0.0, False),
    "Jm1": ("kg.m2", "reflected motor inertia of joint 1, adds to J11 only (>= 0)", 0.0, False),
    "Jm2": ("kg.m2", "reflected motor inertia of joint 2, adds to J22 only (>= 0)", 0.0, False),
    "b1": ("N.m.s/rad", "viscous friction of joint 1 (>= 0)", 0.0, False),
    "b2": ("N.m.s/rad", "viscous friction of joint 2 (>= 0)", 0.0, False),
    "fc1": ("N.m", "Coulomb friction of joint 1, fc1*tanh(omega1/coulomb_width) (>= 0)", 0.0, False),
    "fc2": ("N.m", "Coulomb friction of joint 2, fc2*tanh(omega2/coulomb_width) (>= 0)", 0.0, False),
    "g": ("m/s2", "gravitational acceleration, pointing down (>= 0)", 0.0, False),
    "coulomb_width": ("rad/s", "velocity scale of the Coulomb friction smoothing (> 0)", 0.0, True),
}

VARIABLES: tuple[Variable, ...] = (
    Variable("theta1", "state", "rad", "angle of link 1 from the downward vertical (state)",
             depends=("theta1",)),
    Variable("theta2", "state", "rad", "angle of link 2 relative to link 1, the joint angle (state)",
             depends=("theta2",)),
    Variable("omega1", "state", "rad/s", "angular rate of joint 1, der(theta1) (state)",
             derivative_of="theta1", depends=("omega1",)),
    Variable("omega2", "state", "rad/s", "angular rate of joint 2, der(theta2) (state)",
             derivative_of="theta2", depends=("omega2",)),
    Variable("alpha1", "output", "rad/s2", "angular acceleration of joint 1, der(omega1)",
             derivative_of="omega1", depends=_ALL_IN),
    Variable("alpha2", "output", "rad/s2", "angular acceleration of joint 2, der(omega2)",
             derivative_of="omega2", depends=_ALL_IN),
    Variable("energy", "output", "J",
             "kinetic energy of links and motors plus potential energy, 0 when both links hang down",
             depends=_STATES),
    Variable("tau1", "input", "N.m", "torque on joint 1", start=0.0),
    Variable("tau2", "input", "N.m", "torque on joint 2 (link 2 on link 1)", start=0.0),
    *(Variable(name, "parameter", unit, doc, start=float(getattr(_P, name)), lower=lo, strict=st)
      for name, (unit, doc, lo, st) in _PARAM_DOC.items()),
    Variable("theta1_0", "parameter", "rad", "initial theta1", start=0.0),
    Variable("theta2_0", "parameter", "rad", "initial theta2", start=0.0),
    Variable("omega1_0", "parameter", "rad/s", "initial omega1 (|omega1_0| <= omega_max)", start=0.0),
    Variable("omega2_0", "parameter", "rad/s", "initial omega2 (|omega2_0| <= omega_max)", start=0.0),
    Variable("solver_step", "parameter", "s",
             "fixed RK4 step of Co-Simulation (> 0); a communication step that is not a multiple "
             "ends with one shorter RK4 step", start=SOLVER_STEP_DEFAULT, lower=0.0, strict=True),
    Variable("omega_max", "parameter", "rad/s",
             "blow-up bound: a state with |omega1| or |omega2| above it is an error (> 0)",
             start=OMEGA_MAX_DEFAULT, lower=0.0, strict=True),
    # appended after omega_max so that every earlier value reference stays as it was
    Variable("d_ext1", "input", "N.m",
             "external disturbance torque on joint 1: the joint feels tau1 + d_ext1, so a DOB that "
             "knows tau1 sees -d_ext1 in its disturbance tau1 - Jn1 alpha1", start=0.0),
    Variable("d_ext2", "input", "N.m",
             "external disturbance torque on joint 2: the joint feels tau2 + d_ext2, so a DOB that "
             "knows tau2 sees -d_ext2 in its disturbance tau2 - Jn2 alpha2", start=0.0),
)

BY_NAME: dict[str, Variable] = {v.name: v for v in VARIABLES}

#: Value reference of each variable: its position in the table.
VALUE_REFERENCES: dict[str, int] = {v.name: i for i, v in enumerate(VARIABLES)}

#: Units: name -> SI base-unit exponents.
UNITS: dict[str, dict[str, int]] = {
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg": {"kg": 1}, "m": {"m": 1}, "kg.m2": {"kg": 1, "m": 2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "m/s2": {"m": 1, "s": -2}, "s": {"s": 1},
}

#: C source files of the FMU, in compile order (relative to ``sources/``).
C_SOURCES = ("variables.c", "model.c", "fmi2_glue.c")

#: Log categories the FMU declares (the same meanings in the three FMUs). Errors and warnings reach the host's
#: logger whatever is enabled. fmi2SetDebugLogging(true) without a list enables ``logAll``; with a list, exactly
#: the categories named (fmi2_glue.c, CATEGORIES).
LOG_CATEGORIES = (
    ("logEvents", "one-time information: initialised at which time (on with logging on and no category list)"),
    ("logSteps", "one line per fmi2DoStep: its time, step and RK4 sub-steps (only when named in "
                 "fmi2SetDebugLogging)"),
    ("logAll", "every category except logSteps"),
    ("logStatusWarning", "warnings (always delivered; the plant issues none)"),
    ("logStatusDiscard", "discarded steps (always delivered; the plant discards none)"),
    ("logStatusError", "errors: bad input, bad calls, blow-up (always delivered)"),
    ("logStatusFatal", "fatal errors (always delivered; the plant has none)"),
    ("logInfo", "the former name of logEvents, still accepted"),
)

_CAUSALITY = {"state": ("output", "continuous", "calculated"),
              "output": ("output", "continuous", "calculated"),
              "input": ("input", "continuous", None),
              "parameter": ("parameter", "fixed", "exact")}

_PHYSICAL = tuple(_PARAM_DOC)
_ENERGY_PARAMS = tuple(n for n in _PHYSICAL if not n.startswith(("b", "fc", "coulomb")))


def _init_depends(v: Variable) -> tuple[str, ...]:
    """Knowns at initialisation an initial unknown depends on: start parameters, inputs, parameters."""
    deps: list[str] = []
    for d in v.depends:
        deps.append(f"{d}_0" if d in _STATES else d)
    if v.name.startswith("alpha"):
        deps += _PHYSICAL
    elif v.name == "energy":
        deps += _ENERGY_PARAMS
    return tuple(deps)


def _fmt(x: float) -> str:
    return repr(float(x))


def _model_variables_xml() -> list[str]:
    index = {v.name: i + 1 for i, v in enumerate(VARIABLES)}
    out = ["  <ModelVariables>"]
    for vr, v in enumerate(VARIABLES):
        causality, variability, initial = _CAUSALITY[v.kind]
        attrs = f'name="{v.name}" valueReference="{vr}" causality="{causality}" variability="{variability}"'
        if initial:
            attrs += f' initial="{initial}"'
        attrs += f" description={quoteattr(v.description)}"
        real = f'unit="{v.unit}"'
        if v.lower is not None:
            real += f' min="{_fmt(v.lower)}"'
        if v.start is not None:
            real += f' start="{_fmt(v.start)}"'
        if v.derivative_of:
            real += f' derivative="{index[v.derivative_of]}"'
        out.append(f"    <!-- {index[v.name]} --><ScalarVariable {attrs}><Real {real}/></ScalarVariable>")
    out.append("  </ModelVariables>")
    return out


def _model_structure_xml() -> list[str]:
    index = {v.name: i + 1 for i, v in enumerate(VARIABLES)}

    def unknown(v: Variable, deps: tuple[str, ...]) -> str:
        return f'      <Unknown index="{index[v.name]}" dependencies="{" ".join(str(index[d]) for d in deps)}"/>'

    out = ["  <ModelStructure>", "    <Outputs>"]
    out += [unknown(v, v.depends) for v in VARIABLES if v.kind in ("state", "output")]
    out += ["    </Outputs>", "    <Derivatives>"]
    out += [unknown(v, v.depends) for v in VARIABLES if v.derivative_of]
    out += ["    </Derivatives>", "    <InitialUnknowns>"]
    out += [unknown(v, _init_depends(v)) for v in VARIABLES if v.kind in ("state", "output")]
    out += ["    </InitialUnknowns>", "  </ModelStructure>"]
    return out


def _body_xml() -> list[str]:
    files = "".join(f'<File name="{f}"/>' for f in C_SOURCES)
    common = (f'modelIdentifier="{MODEL_IDENTIFIER}" canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
              'canNotUseMemoryManagementFunctions="false" providesDirectionalDerivative="false"')
    out = [
        f'  <ModelExchange {common} completedIntegratorStepNotNeeded="true">',
        f"    <SourceFiles>{files}</SourceFiles>",
        "  </ModelExchange>",
        f'  <CoSimulation {common} canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" '
        'maxOutputDerivativeOrder="0" canRunAsynchronuously="false">',
        f"    <SourceFiles>{files}</SourceFiles>",
        "  </CoSimulation>",
        "  <UnitDefinitions>",
    ]
    for name, exps in UNITS.items():
        base = " ".join(f'{k}="{e}"' for k, e in exps.items())
        out.append(f'    <Unit name="{name}"><BaseUnit {base}/></Unit>')
    out.append("  </UnitDefinitions>")
    out.append("  <LogCategories>")
    out += [f'    <Category name="{n}" description={quoteattr(d)}/>' for n, d in LOG_CATEGORIES]
    out.append("  </LogCategories>")
    out.append('  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.01"/>')
    return out + _model_variables_xml() + _model_structure_xml()


def guid() -> str:
    """GUID of the FMU: a hash of everything in the modelDescription except the GUID itself."""
    digest = hashlib.sha256("\n".join(_body_xml()).encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16], version=5)) + "}"


def model_description_xml() -> str:
    """The FMI 2.0 ``modelDescription.xml`` of ``DoublePendulum.fmu``."""
    head = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_IDENTIFIER}" guid="{guid()}"',
        '  description="Double pendulum / two-link arm (Bando and Hori eqs. 5-6): theta1 absolute from the '
        'downward vertical, theta2 relative; viscous and smoothed Coulomb friction; reflected motor inertias; '
        'external disturbance torques d_ext1, d_ext2 (inputs) added to tau1, tau2"',
        '  generationTool="attractor-dob plant_model" version="1.0" variableNamingConvention="flat" '
        'numberOfEventIndicators="0">',
    ]
    return "\n".join(head + _body_xml() + ["</fmiModelDescription>", ""])


def build_description_xml() -> str:
    """``sources/buildDescription.xml`` (the FMI 3.0 schema that FMI 2.0.4 adopts)."""
    files = "\n".join(f'      <SourceFile name="{f}"/>' for f in C_SOURCES)
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier="{MODEL_IDENTIFIER}" description="plain C99, no dependencies but libm">',
        '    <SourceFileSet language="C99">',
        files,
        '      <IncludeDirectory name="."/>',
        "    </SourceFileSet>",
        '    <Library name="m" description="C maths library (sin, cos, tanh)"/>',
        "  </BuildConfiguration>",
        "</fmiBuildDescription>",
        "",
    ])


_BANNER = "/* Generated by plant_model/variables.py from its VARIABLES table. Do not edit. */\n"


def c_header() -> str:
    """``variables.h``: model identifier, GUID, the ``ValueReference`` enum and the table's declaration."""
    enum = ",\n".join(f"    vr_{v.name} = {i}" for i, v in enumerate(VARIABLES))
    kinds = ", ".join(f"KIND_{k.upper()}" for k in KINDS)
    n_states = sum(v.kind == "state" for v in VARIABLES)
    return _BANNER + f"""#ifndef DP_VARIABLES_H
#define DP_VARIABLES_H

#define MODEL_IDENTIFIER {MODEL_IDENTIFIER}
#define MODEL_IDENTIFIER_STRING "{MODEL_IDENTIFIER}"
#define MODEL_GUID "{guid()}"
#define N_VARIABLES {len(VARIABLES)}
#define N_STATES {n_states}

typedef enum {{
{enum}
}} ValueReference;

typedef enum {{ {kinds} }} VariableKind;

/* One row per variable: name, unit, kind, start value, lower bound (has_lower, lower, strict). */
typedef struct {{
    const char *name;
    const char *unit;
    VariableKind kind;
    double start;
    int has_lower;
    double lower;
    int strict;
}} VariableInfo;

/* The table itself is in variables.c, which fmi2_glue.c includes (with DP_MODEL_IN_GLUE defined): it is
 * static, so two FMUs' sources link into one executable. */

#endif
"""


def c_table() -> str:
    """``variables.c``: the table that ``variables.h`` declares."""
    rows = []
    for v in VARIABLES:
        start = _fmt(v.start) if v.start is not None else "0.0"
        lower = _fmt(v.lower) if v.lower is not None else "0.0"
        rows.append(f'    {{"{v.name}", "{v.unit}", KIND_{v.kind.upper()}, {start}, '
                    f'{int(v.lower is not None)}, {lower}, {int(v.strict)}}}')
    return (_BANNER + "/* fmi2_glue.c includes this file (with DP_MODEL_IN_GLUE defined) so that the table is static;\n"
            " * compiled on its own, as buildDescription.xml lists it, it defines nothing. */\n"
            "#ifndef DP_MODEL_IN_GLUE\ntypedef int dp_variables_c_is_compiled_as_part_of_fmi2_glue_c;\n#else\n"
            '#include "variables.h"\n\nstatic const VariableInfo VARIABLE_INFO[N_VARIABLES] = {\n' +
            ",\n".join(rows) + "\n};\n#endif\n")


def _check_table() -> None:
    names = [v.name for v in VARIABLES]
    if len(set(names)) != len(names):
        raise RuntimeError("plant variable table: duplicate variable names")
    missing = {f.name for f in fields(PlantParams)} - set(names)
    if missing:
        raise RuntimeError(f"plant variable table: PlantParams fields without an FMU variable: {sorted(missing)}")
    undefined = {v.unit for v in VARIABLES} - set(UNITS)
    if undefined:
        raise RuntimeError(f"plant variable table: undefined units {sorted(undefined)}")


_check_table()
