"""The plant FMU as an artefact: validation, binary dependencies, variable table, portable sources."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from plant_model import variables
from plant_model.reference import PlantParams
from support.plant_instance import PlantInstance, built_fmu

pytestmark = pytest.mark.fmu

#: Every function of the FMI 2.0 API (common, Model Exchange, Co-Simulation).
FMI2_FUNCTIONS = {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2EnterEventMode", "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode", "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates",
    "fmi2GetDerivatives", "fmi2GetEventIndicators", "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
}


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return built_fmu()


@pytest.fixture(scope="module")
def unzipped(fmu_path, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("unzipped")
    with zipfile.ZipFile(fmu_path) as zf:
        zf.extractall(root)
    return root


def test_fmu_validates_and_holds_sources_binary_and_build_description(fmu_path):
    from fmpy.model_description import read_build_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_path)) == []
    names = set(zipfile.ZipFile(fmu_path).namelist())
    assert {"modelDescription.xml", "binaries/linux64/DoublePendulum.so", "sources/buildDescription.xml"} <= names
    assert {f"sources/{f}" for f in variables.C_SOURCES} <= names
    (config,) = read_build_description(str(fmu_path), validate=True)  # against the FMI 3.0 schema
    assert config.modelIdentifier == "DoublePendulum"
    assert config.sourceFileSets[0].sourceFiles == list(variables.C_SOURCES)


def test_model_description_declares_both_interfaces_and_state_capabilities(fmu_path):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    for interface in (md.modelExchange, md.coSimulation):
        assert interface.modelIdentifier == "DoublePendulum"
        assert interface.canGetAndSetFMUstate and interface.canSerializeFMUstate
    assert [d.variable.name for d in md.derivatives] == ["omega1", "omega2", "alpha1", "alpha2"]
    assert [d.variable.derivative.name for d in md.derivatives] == ["theta1", "theta2", "omega1", "omega2"]
    by_name = {v.name: v for v in md.modelVariables}
    assert {n for n, v in by_name.items() if v.causality == "input"} == {"tau1", "tau2", "d_ext1", "d_ext2"}
    assert {n for n, v in by_name.items() if v.causality == "output"} == {
        "theta1", "theta2", "omega1", "omega2", "alpha1", "alpha2", "energy"}
    for name in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "Jm1", "Jm2", "b1", "b2", "fc1", "fc2", "g",
                 "coulomb_width", "theta1_0", "theta2_0", "omega1_0", "omega2_0", "solver_step", "omega_max"):
        assert by_name[name].causality == "parameter" and by_name[name].variability == "fixed", name
    assert by_name["m1"].unit == "kg" and by_name["alpha1"].unit == "rad/s2" and by_name["tau1"].unit == "N.m"
    outputs = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert outputs["alpha1"] == sorted(["theta1", "theta2", "omega1", "omega2", "tau1", "tau2", "d_ext1", "d_ext2"])
    assert outputs["energy"] == sorted(["theta1", "theta2", "omega1", "omega2"])
    initial = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert initial["theta1"] == {"theta1_0"}
    assert {"m1", "tau1", "b2", "theta2_0"} <= initial["alpha1"] and "b1" not in initial["energy"]


def test_table_header_and_model_description_agree(fmu_path, unzipped):
    """One source of truth: the enum compiled into the binary and the XML come from the same table."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    xml = {v.name: v for v in md.modelVariables}
    header = (unzipped / "sources" / "variables.h").read_text()
    enum = {m.group(1): int(m.group(2)) for m in re.finditer(r"vr_(\w+) = (\d+)", header)}
    assert enum == {name: v.valueReference for name, v in xml.items()}
    assert enum == variables.VALUE_REFERENCES
    assert f'#define MODEL_GUID "{md.guid}"' in header
    table = (unzipped / "sources" / "variables.c").read_text()
    rows = re.findall(r'\{"(\w+)", "([^"]*)", KIND_(\w+), ([^,]+),', table)
    assert [r[0] for r in rows] == list(enum)
    for name, unit, _kind, start in rows:
        assert xml[name].unit == unit
        if xml[name].start is not None:
            assert float(start) == float(xml[name].start), name
    defaults = PlantParams()
    for name in ("m1", "l2", "Jm1", "b2", "g", "coulomb_width"):
        assert float(xml[name].start) == getattr(defaults, name)


def test_every_variable_reads_back_its_start_value_from_the_binary(fmu_path):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    with PlantInstance("CoSimulation", fmu_path) as fmu:
        fmu.initialize()
        values = dict(zip((v.name for v in md.modelVariables), fmu.get(*(v.name for v in md.modelVariables))))
    for v in md.modelVariables:
        if v.start is not None:
            assert values[v.name] == float(v.start), v.name
    assert values["theta1"] == 0.0 and values["energy"] == 0.0 and values["alpha1"] == 0.0


def test_binary_has_no_python_dependency_and_exports_only_fmi2(unzipped):
    so = unzipped / "binaries" / "linux64" / "DoublePendulum.so"
    dynamic = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic))
    assert needed and needed <= {"libm.so.6", "libc.so.6"}, needed
    assert "python" not in dynamic.lower()
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True, text=True,
                               check=True).stdout
    assert undefined.strip() and not re.search(r"\b_?Py", undefined), undefined
    defined = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                             check=True).stdout
    exported = {line.split()[-1] for line in defined.splitlines() if " T " in line}
    assert exported == FMI2_FUNCTIONS


def test_binary_loads_in_a_plain_c_host(unzipped, tmp_path):
    """dlopen with RTLD_NOW from a C program that is not Python, then one Co-Simulation step."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    from fmpy import read_model_description

    guid = read_model_description(str(unzipped)).guid
    host = tmp_path / "host.c"
    host.write_text(r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; (void)s; (void)c; printf("LOG %s\n", m);
}
int main(int argc, char **argv) {
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("dlopen failed: %s\n", dlerror()); return 2; }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
    fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    fmi2FreeInstanceTYPE *freei = (fmi2FreeInstanceTYPE *)dlsym(h, "fmi2FreeInstance");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = inst("host", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
    if (!c) return 3;
    fmi2ValueReference vr0 = (fmi2ValueReference)atoi(argv[3]), vr1 = (fmi2ValueReference)atoi(argv[4]);
    fmi2Real x0 = 0.2, out = 0.0, bad = -1.0;
    if (setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) || enter(c) || set(c, &vr0, 1, &x0) || leave(c)) return 4;
    if (step(c, 0.0, 0.01, fmi2True) || get(c, &vr1, 1, &out)) return 5;
    printf("theta1 %.17g\n", out);
    printf("negative step status %d\n", (int)step(c, 0.01, bad, fmi2True));
    freei(c);
    return 0;
}
""")
    exe = tmp_path / "host"
    subprocess.run(["gcc", "-std=c99", "-I", str(unzipped / "sources"), str(host), "-o", str(exe), "-ldl"],
                   check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "LD_LIBRARY_PATH", "PYTHONHOME")}
    vr = variables.VALUE_REFERENCES
    proc = subprocess.run([str(exe), str(unzipped / "binaries" / "linux64" / "DoublePendulum.so"), guid,
                           str(vr["theta1_0"]), str(vr["theta1"])], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    theta1 = float(re.search(r"theta1 (\S+)", proc.stdout).group(1))
    assert 0.19 < theta1 < 0.2  # it swung back a little under gravity
    assert "negative step status 3" in proc.stdout
    assert "communicationStepSize = -1 is not allowed" in proc.stdout


def test_fmpy_compile_rebuilds_the_binary_from_the_fmu_sources(fmu_path, tmp_path):
    """`fmpy compile` (CMake, all warnings as errors) on the FMU stripped of its binary yields a working FMU."""
    from fmpy import simulate_fmu

    stripped = tmp_path / "DoublePendulum.fmu"
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(stripped, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item.filename))
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    fmpy_cli = [sys.executable, "-m", "fmpy.cli"]
    proc = subprocess.run([*fmpy_cli, "compile", "--all-warnings", "--warning-as-error", str(stripped)],
                          capture_output=True, text=True, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "binaries/linux64/DoublePendulum.so" in zipfile.ZipFile(stripped).namelist()
    start = {"theta1_0": 0.5, "omega2_0": -1.0}
    a = simulate_fmu(str(stripped), start_values=start, stop_time=1.0, output_interval=0.01)
    b = simulate_fmu(str(fmu_path), start_values=start, stop_time=1.0, output_interval=0.01)
    assert abs(a["theta1"] - b["theta1"]).max() < 1e-12
    assert abs(a["theta1"]).max() > 0.4


def test_a_variable_missing_from_the_c_switches_fails_the_build(tmp_path):
    """The enum is generated from the table; model.c's switches are compiled with -Wswitch-enum -Werror."""
    from plant_model.build import FmuBuildError, compile_binary, write_sources

    sources = tmp_path / "sources"
    write_sources(sources)
    header = (sources / "variables.h").read_text()
    last = list(variables.VALUE_REFERENCES)[-1]
    n = len(variables.VARIABLES)
    header = header.replace(f"vr_{last} = {n - 1}\n", f"vr_{last} = {n - 1},\n    vr_extra = {n}\n")
    header = header.replace(f"#define N_VARIABLES {n}", f"#define N_VARIABLES {n + 1}")
    (sources / "variables.h").write_text(header)
    with pytest.raises(FmuBuildError, match="vr_extra"):
        compile_binary(sources, tmp_path / "x.so")
    write_sources(sources)  # the real table compiles
    compile_binary(sources, tmp_path / "x.so")
    assert (tmp_path / "x.so").is_file()


def test_debug_logging_reports_the_sub_steps_under_log_steps(fmu_path):
    with PlantInstance("CoSimulation", fmu_path) as fmu:
        fmu.initialize()
        fmu.do_step(0.0, 0.0101)
        assert fmu.messages == []  # silent by default
        fmu.fmu.setDebugLogging(True, ["logSteps"])
        fmu.do_step(0.0101, 0.0101)
    (status, category, message), = fmu.messages
    assert status == 0 and category == "logSteps"
    assert "40 RK4 steps of 0.00025 s + 0.0001 s" in message  # 0.0101 = 40 x 0.00025 + 0.0001


def _steps_logged(fmu_path, categories, steps=10):
    """(category, message) of every message of an instance with fmi2SetDebugLogging(true, categories) before
    initialisation, 10 steps and one refused step (a step that does not start at the current time)."""
    from fmpy.fmi1 import FMICallException

    with PlantInstance("CoSimulation", fmu_path) as fmu:
        fmu.fmu.setDebugLogging(True, categories)
        fmu.initialize()
        for k in range(steps):
            fmu.do_step(k * 0.01, 0.01)
        with pytest.raises(FMICallException):
            fmu.do_step(5.0, 0.01)
    return [(c, m) for _, c, m in fmu.messages]


def test_the_log_categories_are_declared_in_the_model_description(fmu_path):
    from fmpy import read_model_description

    declared = read_model_description(str(fmu_path)).logCategories
    names = [c.name if hasattr(c, "name") else c for c in declared]
    assert names[:3] == ["logEvents", "logSteps", "logAll"]
    assert {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logInfo"} <= set(names)


@pytest.mark.parametrize("categories", [[], ["logAll"], ["logEvents"], ["logInfo"]])
def test_logging_on_writes_events_and_errors_but_no_step(fmu_path, categories):
    got = _steps_logged(fmu_path, categories)
    assert [c for c, _ in got] == ["logEvents", "logStatusError"]
    assert got[0][1] == "initialised at t = 0 s" and "must start at the current time" in got[1][1]


def test_log_steps_by_name_writes_one_line_per_step_and_nothing_else_asked_for(fmu_path):
    got = _steps_logged(fmu_path, ["logSteps"])
    assert [c for c, _ in got] == ["logSteps"] * 10 + ["logStatusError"]  # no logEvents: not named
    assert got[3][1].startswith(f"fmi2DoStep: t = {3 * 0.01:.17g} s, h = 0.01 s")
    both = _steps_logged(fmu_path, ["logSteps", "logEvents"])
    assert [c for c, _ in both] == ["logEvents"] + ["logSteps"] * 10 + ["logStatusError"]


def test_errors_reach_the_logger_with_only_warnings_enabled_or_logging_off(fmu_path):
    assert [c for c, _ in _steps_logged(fmu_path, ["logStatusWarning"])] == ["logStatusError"]
    from fmpy.fmi1 import FMICallException

    with PlantInstance("CoSimulation", fmu_path) as fmu:
        fmu.fmu.setDebugLogging(False, ["logSteps"])
        fmu.initialize()
        fmu.do_step(0.0, 0.01)
        with pytest.raises(FMICallException):
            fmu.fmu.setDebugLogging(True, ["logEverything"])
    (status, category, message), = fmu.messages
    assert status == 3 and "unknown log category \"logEverything\"" in message and "logSteps" in message


def test_fmpy_simulate_fmu_runs_both_interfaces_to_the_same_answer(fmu_path):
    """What a user of fmpy does first: simulate_fmu with start values, CVode for Model Exchange."""
    from fmpy import simulate_fmu

    start = {"theta1_0": 1.0, "omega2_0": 2.0, "b1": 0.0}
    cs = simulate_fmu(str(fmu_path), fmi_type="CoSimulation", start_values=start, stop_time=3.0,
                      output_interval=0.01)
    me = simulate_fmu(str(fmu_path), fmi_type="ModelExchange", start_values=start, stop_time=3.0,
                      output_interval=0.01, relative_tolerance=1e-10)
    assert cs["time"][-1] == pytest.approx(3.0) and me["time"][-1] == pytest.approx(3.0)
    assert abs(cs["theta1"][-1] - me["theta1"][-1]) < 1e-6 and abs(cs["theta2"][-1] - me["theta2"][-1]) < 1e-6
    assert cs["energy"][0] > cs["energy"][-1] > 0.5 * cs["energy"][0]  # b2 dissipates, slowly
