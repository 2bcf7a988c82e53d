"""Both native FMUs linked statically into one program, the standard way (as a HIL rig or an embedded target would
take them): each FMU's ``sources/`` compiled with its own ``-DFMI2_FUNCTION_PREFIX`` (``DoublePendulum_``,
``AttractorDOB_native_``) together with a C main that runs the closed loop. Its trace equals, bit for bit, the
loop of the FMUs' shared libraries through tests/interop/c_host/loop_host.c."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from harness.engine.connections import PLANT

pytestmark = pytest.mark.fmu

C_HOST = Path(__file__).resolve().parents[1] / "interop" / "c_host"
N, H = 3000, 0.01

MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmi2FunctionTypes.h"

#define DECLARE(prefix)                                                                                         \
    fmi2InstantiateTYPE prefix##fmi2Instantiate; fmi2SetupExperimentTYPE prefix##fmi2SetupExperiment;          \
    fmi2EnterInitializationModeTYPE prefix##fmi2EnterInitializationMode;                                       \
    fmi2ExitInitializationModeTYPE prefix##fmi2ExitInitializationMode; fmi2SetRealTYPE prefix##fmi2SetReal;  \
    fmi2GetRealTYPE prefix##fmi2GetReal; fmi2DoStepTYPE prefix##fmi2DoStep; fmi2SetStringTYPE prefix##fmi2SetString;
DECLARE(DoublePendulum_)
DECLARE(AttractorDOB_native_)

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e, (void)c;
    printf("LOG %s %d %s\n", n, (int)s, m);
}

#define OK(call) do { if ((call) != fmi2OK) { printf("failed: %s\n", #call); return 3; } } while (0)

int main(int argc, char **argv) {
    if (argc != 6) return 4;
    int n = atoi(argv[3]);
    double h = atof(argv[4]);
    const fmi2String predictor = argv[5];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component p = DoublePendulum_fmi2Instantiate("plant", fmi2CoSimulation, argv[1], "", &cb, 0, 0);
    fmi2Component c = AttractorDOB_native_fmi2Instantiate("controller", fmi2CoSimulation, argv[2], "", &cb, 0, 0);
    if (!p || !c) return 2;
    const fmi2ValueReference p_meas[4] = {P_MEAS}, c_meas[4] = {C_MEAS}, c_tau[2] = {C_TAU}, p_tau[2] = {P_TAU};
    const fmi2ValueReference c_pred = C_PREDICTOR, p_get[2] = {P_GET}, c_get[3] = {C_GET};
    OK(DoublePendulum_fmi2SetupExperiment(p, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    OK(AttractorDOB_native_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    OK(DoublePendulum_fmi2EnterInitializationMode(p));
    OK(AttractorDOB_native_fmi2EnterInitializationMode(c));
    OK(AttractorDOB_native_fmi2SetString(c, &c_pred, 1, &predictor));
    OK(DoublePendulum_fmi2ExitInitializationMode(p));
    OK(AttractorDOB_native_fmi2ExitInitializationMode(c));
    double x[4], out[5];
    for (int k = 0; k < n; ++k) {
        double t = k * h;
        OK(DoublePendulum_fmi2GetReal(p, p_meas, 4, x));
        OK(AttractorDOB_native_fmi2SetReal(c, c_meas, 4, x));
        OK(AttractorDOB_native_fmi2DoStep(c, t, h, fmi2True));
        OK(AttractorDOB_native_fmi2GetReal(c, c_tau, 2, x));
        OK(DoublePendulum_fmi2SetReal(p, p_tau, 2, x));
        OK(DoublePendulum_fmi2DoStep(p, t, h, fmi2True));
        OK(DoublePendulum_fmi2GetReal(p, p_get, 2, out));
        OK(AttractorDOB_native_fmi2GetReal(c, c_get, 3, out + 2));
        printf("step %d %.17g %.17g %.17g %.17g %.17g %.17g\n", k + 1, (k + 1) * h, out[0], out[1], out[2], out[3],
               out[4]);
    }
    printf("done\n");
    return 0;
}
"""


def _describe(path: Path, tmp: Path, name: str):
    md = read_model_description(str(path))
    root = Path(extract(str(path), str(tmp / name)))
    return root, md, {v.name: v.valueReference for v in md.modelVariables}


def _list(vr: dict, names) -> str:
    return ",".join(str(vr[n]) for n in names)


@pytest.mark.parametrize("predictor", ["attractor", "linear"])
def test_both_native_fmus_linked_into_one_program(dist, tmp_path, predictor):
    p_root, p_md, pv = _describe(dist / PLANT.fmu, tmp_path, "plant")
    c_root, c_md, cv = _describe(dist / "AttractorDOB-native.fmu", tmp_path, "controller")
    meas, tau = ("theta1", "theta2", "omega1", "omega2"), ("tau1", "tau2")
    defs = {"P_MEAS": _list(pv, meas), "C_MEAS": _list(cv, meas), "C_TAU": _list(cv, tau), "P_TAU": _list(pv, tau),
            "C_PREDICTOR": str(cv["predictor"]), "P_GET": _list(pv, ("theta1", "theta2")),
            "C_GET": _list(cv, ("tau1", "d_est1", "d_fb1"))}
    objs = []
    for root, prefix, entry in ((p_root, "DoublePendulum_", "fmi2_glue.c"), (c_root, "AttractorDOB_native_", "adob_fmu.c")):
        obj = tmp_path / f"{prefix}.o"
        subprocess.run(["gcc", "-std=c99", "-O2", "-D_DEFAULT_SOURCE", f"-DFMI2_FUNCTION_PREFIX={prefix}", "-Wall",
                        "-Werror", f"-I{root / 'sources'}", "-c", str(root / "sources" / entry), "-o", str(obj)],
                       check=True)
        objs.append(str(obj))
    (tmp_path / "main.c").write_text(MAIN)
    exe = tmp_path / "loop_static"
    subprocess.run(["gcc", "-std=c99", "-O2", *[f"-D{k}={v}" for k, v in defs.items()], f"-I{p_root / 'sources'}",
                    str(tmp_path / "main.c"), *objs, "-o", str(exe), "-lm"], check=True)
    nm = subprocess.run(["nm", "-g", "--defined-only", *objs], capture_output=True, text=True).stdout
    fmi_names = [line.split()[-1] for line in nm.splitlines() if "fmi2" in line]
    assert fmi_names and all(n.startswith(("DoublePendulum_fmi2", "AttractorDOB_native_fmi2")) for n in fmi_names)
    static = subprocess.run([str(exe), p_md.guid, c_md.guid, str(N), repr(H), predictor], capture_output=True,
                            text=True, timeout=300)
    assert static.returncode == 0 and static.stdout.rstrip().endswith("done"), static.stdout[-2000:]

    host = tmp_path / "loop_host"
    from plant_model.build import fmi2_include_dir
    subprocess.run(["gcc", "-O1", f"-I{fmi2_include_dir()}", f"-I{C_HOST}", str(C_HOST / "loop_host.c"), "-o", str(host),
                    "-ldl"], check=True)
    shared = subprocess.run([str(host), str(p_root), p_md.coSimulation.modelIdentifier, p_md.guid, str(c_root),
                             c_md.coSimulation.modelIdentifier, c_md.guid, str(N), repr(H), "--p2c",
                             f"{defs['P_MEAS']}={defs['C_MEAS']}", "--c2p", f"{defs['C_TAU']}={defs['P_TAU']}",
                             "--get-p", defs["P_GET"], "--get-c", defs["C_GET"], "--str-c",
                             f"{cv['predictor']}={predictor}"], capture_output=True, text=True, timeout=300)
    assert shared.returncode == 0, shared.stdout[-2000:]
    steps = [[line for line in r.stdout.splitlines() if line.startswith("step ")] for r in (static, shared)]
    assert len(steps[0]) == N and steps[0] == steps[1]
