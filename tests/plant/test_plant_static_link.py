"""The plant's sources linked statically into a host, the standard way: the FMU's ``sources/`` compiled
with ``-DFMI2_FUNCTION_PREFIX=DoublePendulum_`` together with a C host into one executable."""
from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from plant_model import variables
from test_fmu import FMI2_FUNCTIONS  # tests/ is on sys.path (no package)

pytestmark = pytest.mark.fmu

PREFIX = "DoublePendulum_"
START = {"theta1_0": 0.5, "omega2_0": -1.0}
STEPS, H = 100, 0.01

HOST = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; (void)c;
    printf("LOG %d %s\n", (int)s, m);
}

int main(int argc, char **argv) {
    if (argc != 7) return 1;
    const char *guid = argv[1];
    fmi2ValueReference vr_theta1_0 = (fmi2ValueReference)atoi(argv[2]);
    fmi2ValueReference vr_omega2_0 = (fmi2ValueReference)atoi(argv[3]);
    fmi2ValueReference vr_theta1 = (fmi2ValueReference)atoi(argv[4]);
    int steps = atoi(argv[5]);
    double h = atof(argv[6]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    printf("version %s\n", DoublePendulum_fmi2GetVersion());
    fmi2Component c = DoublePendulum_fmi2Instantiate("static", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!c) return 2;
    fmi2ValueReference starts[2] = {vr_theta1_0, vr_omega2_0};
    fmi2Real values[2] = {START_THETA1, START_OMEGA2};
    if (DoublePendulum_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 3;
    if (DoublePendulum_fmi2EnterInitializationMode(c) != fmi2OK) return 4;
    if (DoublePendulum_fmi2SetReal(c, starts, 2, values) != fmi2OK) return 5;
    if (DoublePendulum_fmi2ExitInitializationMode(c) != fmi2OK) return 6;
    for (int k = 0; k < steps; k++)
        if (DoublePendulum_fmi2DoStep(c, k * h, h, fmi2True) != fmi2OK) return 7;
    fmi2Real theta1 = 0.0;
    if (DoublePendulum_fmi2GetReal(c, &vr_theta1, 1, &theta1) != fmi2OK) return 8;
    printf("theta1 %.17g\n", theta1);
    DoublePendulum_fmi2Terminate(c);
    DoublePendulum_fmi2FreeInstance(c);
    return 0;
}
"""


def _cc() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    return cc


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory) -> Path:
    """``DoublePendulum.fmu`` as the build step writes it into dist/ (``attractor-dob build``)."""
    from plant_model.build import build_fmu
    return build_fmu(tmp_path_factory.mktemp("dist"))


@pytest.fixture(scope="module")
def sources(plant_fmu, tmp_path_factory) -> Path:
    """The FMU's ``sources/``, unzipped as a user would."""
    root = tmp_path_factory.mktemp("unzipped")
    with zipfile.ZipFile(plant_fmu) as z:
        for name in z.namelist():
            if name.startswith("sources/"):
                z.extract(name, root)
    return root / "sources"


def _source_files(sources: Path) -> list[str]:
    """The files ``buildDescription.xml`` lists, in its order."""
    text = (sources / "buildDescription.xml").read_text()
    files = re.findall(r'<SourceFile name="([^"]+)"', text)
    assert files == list(variables.C_SOURCES)
    return [str(sources / f) for f in files]


def _objects(cc, sources: Path, out: Path, defines: list[str]) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    objs = []
    for src in _source_files(sources):
        obj = out / (Path(src).stem + ".o")
        proc = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", *defines,
                               f"-I{sources}", "-c", src, "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        objs.append(str(obj))
    return objs


def _external_symbols(files: list[str]) -> set[str]:
    out = subprocess.run(["nm", "-g", "--defined-only", *files], capture_output=True, text=True,
                         check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if len(line.split()) == 3}


def _fmpy_theta1(fmu: Path) -> float:
    from support.plant_instance import PlantInstance
    with PlantInstance("CoSimulation", fmu) as p:
        p.initialize(**START)
        for k in range(STEPS):
            p.do_step(k * H, H)
        return p.get("theta1")[0]


def test_sources_link_statically_with_the_function_prefix(plant_fmu, sources, tmp_path):
    """One executable of the host and the FMU's sources; its theta1 equals fmpy's on the FMU's binary."""
    cc = _cc()
    defines = [f"-DFMI2_FUNCTION_PREFIX={PREFIX}"]
    objs = _objects(cc, sources, tmp_path / "obj", defines)
    host = tmp_path / "host.c"
    host.write_text(HOST)
    exe = tmp_path / "host"
    proc = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", *defines,
                           f"-DSTART_THETA1={START['theta1_0']!r}", f"-DSTART_OMEGA2={START['omega2_0']!r}",
                           f"-I{sources}", str(host), *objs, "-o", str(exe), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    from fmpy import read_model_description
    guid = read_model_description(str(plant_fmu)).guid
    vr = variables.VALUE_REFERENCES
    run = subprocess.run([str(exe), guid, str(vr["theta1_0"]), str(vr["omega2_0"]), str(vr["theta1"]),
                          str(STEPS), repr(H)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "version 2.0" in run.stdout
    theta1 = float(re.search(r"theta1 (\S+)", run.stdout).group(1))
    want = _fmpy_theta1(plant_fmu)
    assert abs(theta1 - want) <= 1e-12, (theta1, want)
    assert abs(theta1 - START["theta1_0"]) > 0.01  # it moved
    # the executable carries the prefixed FMI functions, no unprefixed one
    syms = _external_symbols([str(exe)])
    assert f"{PREFIX}fmi2DoStep" in syms and not any(s.startswith("fmi2") for s in syms)


def test_the_sources_define_only_fmi2_functions_with_external_linkage(sources, tmp_path):
    """Every helper, and the generated variable table, is static: only the fmi2 functions have external linkage."""
    cc = _cc()
    plain = _external_symbols(_objects(cc, sources, tmp_path / "plain", []))
    prefixed = _external_symbols(_objects(cc, sources, tmp_path / "prefixed", [f"-DFMI2_FUNCTION_PREFIX={PREFIX}"]))
    assert plain - FMI2_FUNCTIONS == set(), sorted(plain - FMI2_FUNCTIONS)
    assert plain >= FMI2_FUNCTIONS
    assert prefixed - {PREFIX + f for f in FMI2_FUNCTIONS} == set(), sorted(prefixed)


def test_the_sources_still_build_the_shared_library_exporting_only_fmi2(sources, tmp_path):
    cc = _cc()
    so = tmp_path / "DoublePendulum.so"
    proc = subprocess.run([cc, "-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra",
                           "-Wpedantic", "-Werror", f"-I{sources}", *_source_files(sources), "-o", str(so), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    assert {line.split()[-1] for line in out.splitlines() if " T " in line} == FMI2_FUNCTIONS
    assert not [line for line in out.splitlines() if " D " in line or " B " in line or " R " in line]
