"""Build ``dist/AttractorDOB-native.fmu``: the controller as a Python-free FMI 2.0 Co-Simulation FMU in C.

The same kernel source as the pythonfmu FMU's compiled backend (``fmu_src/dobcore/adob_kernel.c``, its generated
``adob_config.h``), FMI glue in ``fmu_src/native/`` (the state machine, the checks and messages of the pythonfmu
FMU's loader and slave, the parameter validation of :mod:`dobcore.params`, the DOB filter design, the sampling clock
of :mod:`dobcore.fmu.clock`, the ADOBSTAT state format of :mod:`dobcore.fmu.state_format` with its own SHA-256), and one
generated header, ``adob_vars.h``, written here from the Python tables at build time: the variable table
(:data:`dobcore.fmu.variables.VARIABLES`: names, value references, types, causalities, units, min/max, starts), the
exchange layout (:mod:`dobcore.fmu.exchange`), the allowed words (:mod:`dobcore.params`), the clock's limits and the
state format's constants (magic, version, layout fingerprint). Nothing is copied by hand: a parameter appended to
the table appears in the header; the C sources refuse to compile (a static check on the counts) until they know
what to do with it.

The modelDescription has the pythonfmu FMU's variables and value references (the same table, completed by
:func:`harness.build.description.patch_model_description`), its own model identifier
(:data:`MODEL_IDENTIFIER`) and GUID (a UUID5 of the sources). ``sources/`` holds every C file (compile
``sources/adob_fmu.c`` alone: it includes the rest), ``binaries/linux64/`` the gcc build, ``binaries/win64/`` the
MinGW-w64 build when that compiler is installed (see :func:`plant_model.build.compile_win64`).
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

from plant_model.build import CFLAGS, C_DIR as PLANT_C_DIR, FMI_HEADERS, compile_binary, compile_win64, \
    fmi2_include_dir, zip_and_validate

__all__ = ["build_native_fmu", "write_sources", "vars_header", "VAR_TYPEDEF", "allowed_words", "model_description_xml",
           "MODEL_IDENTIFIER", "FMU_NAME", "NATIVE_DIR"]

from harness.engine.connections import NATIVE_CONTROLLER_FMU
from harness.resources import CORE_DIR as KERNEL_DIR, GATE_DIR, NATIVE_DIR

MODEL_IDENTIFIER = "AttractorDOB_native"
FMU_NAME = NATIVE_CONTROLLER_FMU
#: the glue (adob_fmu.c includes the other .c files: one translation unit, only fmi2* exported)
GLUE = ("adob_fmu.c", "adob_params.c", "adob_clock.c", "adob_state.c", "adob_sha256.c", "adob_pyfmt.c")
#: the FMI 2.0 gate (fmu_src/fmi2/), which adob_fmu.c includes: the same as the pythonfmu FMU's loader compiles
GATE = ("adob_gate.h", "adob_gate.c", "adob_gate_calls.c")
KERNEL = ("adob_kernel.c", "adob_predictor.c", "adob_image.c", "adob_kernel.h")  # + adob_config.h, generated (harness.build.kernel_header)
ENTRY = ("adob_fmu.c",)
#: C99 and the plant's warnings; the kernel's code needs M_PI & co. from math.h
NATIVE_CFLAGS = (*CFLAGS, "-D_DEFAULT_SOURCE")
#: win64: MinGW's C99 printf (WIN64_CFLAGS: %zu, %lld, the messages as on Linux), whose formats gcc's printf
#: check mistakes for msvcrt's
NATIVE_WIN64_EXTRA = ("-Wno-format",)
_CAUSALITY = {"input": "i", "output": "o", "parameter": "p", "local": "l"}


#: the C type of one row of ADOB_VARS (the gate's variable table; harness.build.controller writes the same rows)
VAR_TYPEDEF = ("/* one variable of the table (type 0: no variable has this value reference); slot: its place in the "
               "exchange buffer, -1 if none */",
               "typedef struct {", "    const char *name;", "    char type;      /* R I B S */",
               "    char causality; /* i o p l */", "    double min, max;", "    const char *unit;",
               "    double start_r;", "    long long start_i;", "    const char *start_s;", "    int slot;",
               "} AdobVar;")


def _c_double(x) -> str:
    if x is None:
        return "0.0"
    return repr(float(x)) if abs(float(x)) != float("inf") else ("HUGE_VAL" if x > 0 else "-HUGE_VAL")


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _var_rows() -> list[str]:
    from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS
    from dobcore.fmu.variables import VARIABLES

    slots = {name: i for i, name in enumerate(EXCHANGE_INPUTS + EXCHANGE_OUTPUTS)}
    rows = []
    for vr, v in enumerate(VARIABLES):
        lo = "-HUGE_VAL" if v.min is None else _c_double(v.min)
        hi = "HUGE_VAL" if v.max is None else _c_double(v.max)
        start_r = _c_double(v.start) if v.type == "Real" else "0.0"
        start_i = str(int(v.start)) if v.type in ("Integer", "Boolean") else "0"
        start_s = _c_string(v.start) if v.type == "String" else '""'
        rows.append(f"    {{{_c_string(v.name)}, '{v.type[0]}', '{_CAUSALITY[v.causality]}', {lo}, {hi}, "
                    f"{_c_string(v.unit or '')}, {start_r}, {start_i}, {start_s}, {slots.get(v.name, -1)}}}, "
                    f"/* {vr} */")
    return rows


def allowed_words() -> dict[str, tuple[str, ...]]:
    """The words each String parameter allows, as the specification's own check states them: the ParameterError
    :meth:`dobcore.params.ControllerParams.validate` raises for a value that is no word ("one of a, b, ..."). One
    source for the slave's check at fmi2ExitInitializationMode and the gate's at fmi2SetString."""
    from dobcore.errors import ParameterError
    from dobcore.fmu.variables import PARAMETERS, params_from_values

    base = {v.name: v.start for v in PARAMETERS}
    words = {}
    for v in PARAMETERS:
        if v.type != "String":
            continue
        values = {**base, "predictor": "attractor", v.name: "\x01 no word"}  # attractor: its fields are checked
        try:
            params_from_values(values).validate()
        except ParameterError as e:
            if e.name == v.name and str(e.allowed).startswith("one of "):
                words[v.name] = tuple(str(e.allowed)[len("one of "):].split(", "))
                continue
        raise RuntimeError(f"the specification names no allowed words for the String parameter {v.name}")
    return words


def _words_lines() -> list[str]:
    """ADOB_WORDS: per value reference the NULL-terminated words a String parameter allows (NULL: any string)."""
    from dobcore.fmu.variables import VARIABLES

    words = allowed_words()
    lines = [_word_list(f"ADOB_WORDS_{name}", w) for name, w in words.items()]
    refs = ", ".join(f"ADOB_WORDS_{v.name}" if v.name in words else "NULL" for v in VARIABLES)
    return ["/* the words each String parameter allows (fmi2SetString refuses any other) */",
            "#define ADOB_HAS_WORDS 1",
            *lines, f"static const char *const *const ADOB_WORDS[ADOB_N_VARS] = {{{refs}}};"]


def _word_list(name: str, words) -> str:
    return f"static const char *const {name}[] = {{{', '.join(_c_string(w) for w in words)}, NULL}};"


def vars_header(guid: str) -> str:
    """``adob_vars.h``: the variable table, exchange layout, allowed words and constants, from the Python tables."""
    from dobcore.fmu import clock, state_format
    from dobcore import params
    from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_SIZE
    from dobcore.fmu.variables import PARAMETERS, STRING_MAX, VARIABLES, value_reference
    from dobcore.kernel.config import KIND_CODES

    lines = [
        "/* adob_vars.h -- GENERATED by harness/build/native.py from dobcore.fmu.variables, dobcore.fmu.exchange,",
        " * dobcore.params, dobcore.fmu.clock and dobcore.fmu.state_format. Do not edit: change the Python tables. */",
        "#ifndef ADOB_VARS_H", "#define ADOB_VARS_H", "", "#include <math.h>", "#include <stddef.h>", "",
        f'#define ADOB_MODEL_IDENTIFIER "{MODEL_IDENTIFIER}"', f'#define ADOB_GUID "{guid}"',
        f"#define ADOB_N_VARS {len(VARIABLES)}", f"#define ADOB_N_PARAMS {len(PARAMETERS)}",
        f"#define ADOB_X_SIZE {EXCHANGE_SIZE} /* exchange buffer: inputs then outputs (dobcore.fmu.exchange) */",
        f"#define ADOB_X_INPUTS {len(EXCHANGE_INPUTS)}", f"#define ADOB_STRING_MAX {STRING_MAX}",
        f"#define ADOB_MAX_SAMPLES_PER_STEP {clock.MAX_SAMPLES_PER_STEP}LL",
        f"#define ADOB_MAX_TIME {clock.MAX_TIME!r}", f"#define ADOB_MAX_WINDOW_SAMPLES {params.MAX_WINDOW_SAMPLES}LL",
        f'#define ADOB_STATE_MAGIC "{state_format.MAGIC.decode()}"',
        f"#define ADOB_STATE_VERSION {state_format.FORMAT_VERSION}",
        f"#define ADOB_STATE_HEADER {state_format.HEADER_SIZE}",
        f"#define ADOB_STATE_MAX_PAYLOAD {state_format.MAX_PAYLOAD}ULL",
        f"#define ADOB_STATE_MAX_STRING {state_format.MAX_STRING}",
        "static const unsigned char ADOB_STATE_LAYOUT[16] = {" + ", ".join(str(b) for b in state_format.LAYOUT) + "};",
        "", *VAR_TYPEDEF, "",
        "static const AdobVar ADOB_VARS[ADOB_N_VARS] = {", *_var_rows(), "};", "",
        "/* value references */",
        *[f"#define VR_{v.name} {value_reference(v.name)}" for v in VARIABLES], "",
        "/* the parameters' value references in table order (the state format's order) */",
        "static const int ADOB_PARAM_VRS[ADOB_N_PARAMS] = {"
        + ", ".join(str(value_reference(v.name)) for v in PARAMETERS) + "};", "",
        _word_list("ADOB_PREDICTOR_KINDS", params.PREDICTOR_KINDS),
        "static const int ADOB_KIND_CODES[] = {" + ", ".join(str(KIND_CODES[k]) for k in params.PREDICTOR_KINDS)
        + "};",
        _word_list("ADOB_BACKENDS", params.BACKENDS), "", *_words_lines(), "", "#endif", "",
    ]
    return "\n".join(lines)


def _skeleton_xml(guid: str) -> str:
    """A modelDescription of the table's variables in the form pythonfmu writes (completed by
    patch_model_description)."""
    from dobcore.fmu.variables import VARIABLES

    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName="AttractorDOB", guid=guid,
                      generationTool="attractor-dob build --native", variableNamingConvention="structured",
                      description="Disturbance observer with a reconstructed-attractor one-step disturbance "
                      "predictor (Bando & Hori) and acceleration-level PD, two axes; native C build (no Python)",
                      author="attractor-dob")
    ET.SubElement(root, "CoSimulation", modelIdentifier=MODEL_IDENTIFIER, canInterpolateInputs="false",
                  canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="true")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="60.0", stepSize="0.01")
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(VARIABLES):
        sv = ET.SubElement(mv, "ScalarVariable", name=v.name, valueReference=str(vr), description=v.description,
                           causality=v.causality, variability=v.variability)
        if v.initial and v.causality != "output":
            sv.set("initial", v.initial)
        typed = ET.SubElement(sv, v.type)
        if v.causality != "output":
            start = v.start
            typed.set("start", ("true" if start else "false") if v.type == "Boolean" else
                      repr(float(start)) if v.type == "Real" else str(start))
    ET.SubElement(root, "ModelStructure")
    return ET.tostring(root, encoding="unicode")


def model_description_xml(guid: str) -> str:
    from harness.build.description import patch_model_description

    return patch_model_description(_skeleton_xml(guid))


def _guid() -> str:
    """A UUID5 of every source that goes into the binary and of the variable table (a new GUID for a new FMU)."""
    from dobcore.fmu.variables import VARIABLES
    from harness.build.kernel_header import header_text

    h = hashlib.sha256(repr(VARIABLES).encode() + header_text().encode())
    for path in [NATIVE_DIR / f for f in GLUE] + [GATE_DIR / f for f in GATE] + [KERNEL_DIR / f for f in KERNEL]:
        h.update(path.read_bytes())
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "attractor-dob-native:" + h.hexdigest())) + "}"


def write_sources(sources: Path, guid: str) -> None:
    """Everything ``sources/`` of the FMU holds: the glue, the gate, the kernel, the generated headers
    (``adob_vars.h``, and ``adob_config.h`` as :mod:`harness.build.kernel_header` generates it for the tables as they
    are), the FMI headers."""
    from harness.build.kernel_header import header_text

    sources.mkdir(parents=True, exist_ok=True)
    (sources / "adob_config.h").write_text(header_text(), encoding="utf-8")
    for name in GLUE:
        shutil.copyfile(NATIVE_DIR / name, sources / name)
    for name in GATE:
        shutil.copyfile(GATE_DIR / name, sources / name)
    for name in KERNEL:
        shutil.copyfile(KERNEL_DIR / name, sources / name)
    shutil.copyfile(PLANT_C_DIR / "fmi2Functions.h", sources / "fmi2Functions.h")  # honours FMI2_FUNCTION_PREFIX
    for name in FMI_HEADERS:
        shutil.copyfile(fmi2_include_dir() / name, sources / name)
    (sources / "adob_vars.h").write_text(vars_header(guid))


def build_native_fmu(dist_dir: Path, cc: str | None = None) -> Path:
    """Build, validate (fmpy) and return ``dist_dir/AttractorDOB-native.fmu``; raises FmuBuildError."""
    dist_dir = Path(dist_dir)
    dist_dir.mkdir(parents=True, exist_ok=True)
    guid = _guid()
    with tempfile.TemporaryDirectory(prefix="native_fmu_") as tmp:
        root = Path(tmp) / "fmu"
        write_sources(root / "sources", guid)
        (root / "modelDescription.xml").write_text(model_description_xml(guid))
        what = "the native controller"
        compile_binary(root / "sources", root / "binaries" / "linux64" / f"{MODEL_IDENTIFIER}.so", cc, files=ENTRY,
                       flags=NATIVE_CFLAGS, what=what)
        compile_win64(root / "sources", root / "binaries", MODEL_IDENTIFIER, files=ENTRY, what=what,
                      extra=NATIVE_WIN64_EXTRA)
        return zip_and_validate(root, dist_dir / FMU_NAME)
