"""Benchmark (not a test): per-doStep wall time of the native controller FMU through fmpy, against the floor of a
trivial C FMU and against the pythonfmu controller, in one run.

    python -m harness.bench.bench_native_fmu [--steps 3000] [--library 10000] [--compare OTHER_DIST]

Builds, into a temp dir: ``AttractorDOB-native.fmu`` (harness.build.native), ``AttractorDOB.fmu`` (the project's
build step: pythonfmu + loader + compiled kernel), and a trivial C FMU (one Real input, one Real output, doStep
copies it; compiled here from the string below with the plant's flags) as the floor: what an fmi2DoStep through
fmpy's ctypes layer costs when the FMU does nothing. The controllers run the attractor predictor (library_size
``--library``, q 3, N 16) and the estimate predictor (no predictor work), fed a periodic synthetic measurement
until the library is full; then every instance is stepped interleaved (one doStep each per round, the order
alternating) and the median of the timed fmi2DoStep calls is printed. Inputs are set before each doStep and not
timed. Goal (issue 16): the native attractor controller within 1.5x of the trivial C FMU. ``--compare DIR`` adds
the two controllers of another dist folder (``DIR/AttractorDOB.fmu``, ``DIR/AttractorDOB-native.fmu``, e.g. a build
of the commit before a change), interleaved in the same rounds, and prints each ratio to its counterpart.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from harness.bench.bench_controller_fmu import _meas, _open

TRIVIAL_C = r'''
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
typedef struct { double u, y; } T;
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String r, const fmi2CallbackFunctions *f,
                              fmi2Boolean v, fmi2Boolean l) { (void)n, (void)t, (void)g, (void)r, (void)f, (void)v,
                              (void)l; return calloc(1, sizeof(T)); }
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    for (size_t i = 0; i < n; ++i) if (vr[i] == 0) ((T *)c)->u = v[i]; else return fmi2Error;
    return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    for (size_t i = 0; i < n; ++i) v[i] = vr[i] == 0 ? ((T *)c)->u : ((T *)c)->y;
    return fmi2OK; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean b) {
    (void)t, (void)h, (void)b; ((T *)c)->y = ((T *)c)->u; return fmi2OK; }
#define STUB(name, ...) fmi2Status fmi2##name(__VA_ARGS__) { return fmi2OK; }
STUB(SetDebugLogging, fmi2Component c, fmi2Boolean l, size_t n, const fmi2String s[])
STUB(SetupExperiment, fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, fmi2Boolean e, fmi2Real f)
STUB(EnterInitializationMode, fmi2Component c)
STUB(ExitInitializationMode, fmi2Component c)
STUB(Terminate, fmi2Component c)
STUB(Reset, fmi2Component c)
STUB(GetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
STUB(GetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
STUB(GetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
STUB(SetInteger, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
STUB(SetBoolean, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
STUB(SetString, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
STUB(GetFMUstate, fmi2Component c, fmi2FMUstate *s)
STUB(SetFMUstate, fmi2Component c, fmi2FMUstate s)
STUB(FreeFMUstate, fmi2Component c, fmi2FMUstate *s)
STUB(SerializedFMUstateSize, fmi2Component c, fmi2FMUstate s, size_t *n)
STUB(SerializeFMUstate, fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
STUB(DeSerializeFMUstate, fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
STUB(GetDirectionalDerivative, fmi2Component c, const fmi2ValueReference a[], size_t n, const fmi2ValueReference b[],
     size_t m, const fmi2Real d[], fmi2Real e[])
STUB(SetRealInputDerivatives, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
     const fmi2Real v[])
STUB(GetRealOutputDerivatives, fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
     fmi2Real v[])
STUB(CancelStep, fmi2Component c)
STUB(GetStatus, fmi2Component c, const fmi2StatusKind s, fmi2Status *v)
STUB(GetRealStatus, fmi2Component c, const fmi2StatusKind s, fmi2Real *v)
STUB(GetIntegerStatus, fmi2Component c, const fmi2StatusKind s, fmi2Integer *v)
STUB(GetBooleanStatus, fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v)
STUB(GetStringStatus, fmi2Component c, const fmi2StatusKind s, fmi2String *v)
'''

TRIVIAL_MD = '''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="AdobBenchTrivialC" guid="{adob-bench-trivial-c}">
  <CoSimulation modelIdentifier="AdobBenchTrivialC" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="2" dependencies=""/></Outputs><InitialUnknowns><Unknown index="2"/></InitialUnknowns></ModelStructure>
</fmiModelDescription>
'''

Q, N = 3, 16


def build_trivial(dest: Path) -> Path:
    """The floor: a C FMU that copies its input to its output, compiled with the plant's flags."""
    from plant_model.build import C_DIR, CFLAGS, FMI_HEADERS, compile_binary, fmi2_include_dir, zip_and_validate
    import shutil

    root = dest / "trivial"
    src = root / "sources"
    src.mkdir(parents=True)
    (src / "trivial.c").write_text(TRIVIAL_C)
    shutil.copyfile(C_DIR / "fmi2Functions.h", src / "fmi2Functions.h")
    for name in FMI_HEADERS:
        shutil.copyfile(fmi2_include_dir() / name, src / name)
    (root / "modelDescription.xml").write_text(TRIVIAL_MD)
    flags = tuple(f for f in CFLAGS if f not in ("-Wextra", "-Werror"))  # the stubs' unused parameters
    compile_binary(src, root / "binaries" / "linux64" / "AdobBenchTrivialC.so", files=("trivial.c",), flags=flags,
                   what="the trivial C FMU")
    return zip_and_validate(root, dest / "AdobBenchTrivialC.fmu")


def _instances(tmp: Path, library: int, compare: Path | None = None) -> dict:
    from harness.build.native import build_native_fmu
    from harness.build import build_controller

    t0 = time.perf_counter()
    native = build_native_fmu(tmp / "native")
    python = build_controller(tmp / "python")
    trivial = build_trivial(tmp / "floor")
    print(f"built 3 FMUs in {time.perf_counter() - t0:.1f} s", flush=True)
    inst = {}
    runs = [("native, attractor", native, "attractor"), ("native, estimate", native, "estimate"),
            ("pythonfmu, attractor", python, "attractor"), ("pythonfmu, estimate", python, "estimate"),
            ("trivial C FMU (floor)", trivial, None)]
    if compare is not None:  # the same controllers of another build (e.g. before a change), in this run
        runs += [(f"{label} ({compare.name})", compare / Path(path).name, predictor)
                 for label, path, predictor in runs[:4]]
    for label, path, predictor in runs:
        s, vr = _open(path, tmp / f"u{len(inst)}", f"i{len(inst)}")
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        if predictor:
            s.setString([vr["predictor"]], [predictor])
            s.setInteger([vr["library_size"], vr["q"], vr["N"]], [library, Q, N])
        s.exitInitializationMode()
        inst[label] = (s, vr, predictor is not None)
    return inst


def _warm(inst: dict, library: int, Ts: float, lag: int) -> int:
    warm = library + (Q - 1) * lag + 500  # library full (capacity reached), then some
    for i in range(warm):
        u = _meas(i * Ts)
        for s, vr, is_ctrl in inst.values():
            if is_ctrl:
                s.setReal([vr[k] for k in ("theta1", "theta2", "omega1", "omega2")], u)
                s.doStep(i * Ts, Ts)
    for label, (s, vr, is_ctrl) in inst.items():
        if is_ctrl and "attractor" in label:
            assert s.getBoolean([vr["predictor_ready"]])[0], label
    return warm


def _time(inst: dict, steps: int, warm: int, Ts: float) -> dict:
    clock = time.perf_counter_ns
    times = {k: [] for k in inst}
    items = list(inst.items())
    for j in range(steps):
        t = (warm + j) * Ts
        u = _meas(t)
        for label, (s, vr, is_ctrl) in (items if j % 2 == 0 else items[::-1]):
            if is_ctrl:
                s.setReal([vr[k] for k in ("theta1", "theta2", "omega1", "omega2")], u)
            else:
                s.setReal([vr["u"]], [u[0]])
            c0 = clock()
            s.doStep(t, Ts)
            times[label].append(clock() - c0)
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="timed doSteps per instance (default 3000)")
    ap.add_argument("--library", type=int, default=10000, help="library_size of the attractor runs (10000)")
    ap.add_argument("--compare", type=Path, default=None,
                    help="a dist folder of another build whose two controllers run beside these, in the same run")
    a = ap.parse_args(argv)
    from dobcore.params import ControllerParams

    Ts = ControllerParams().Ts
    lag = round(ControllerParams().attractor.tau / Ts)
    with tempfile.TemporaryDirectory(prefix="adob_bench_native_") as tmp:
        inst = _instances(Path(tmp), a.library, a.compare.resolve() if a.compare else None)
        warm = _warm(inst, a.library, Ts, lag)
        times = _time(inst, a.steps, warm, Ts)
        med = {k: statistics.median(v) / 1e3 for k, v in times.items()}
        floor = med["trivial C FMU (floor)"]
        print(f"\nmedian fmi2DoStep wall time through fmpy FMU2Slave, {a.steps} timed steps each "
              f"(library_size={a.library}, q={Q}, N={N}, library full)\n")
        width = max(26, *map(len, times))
        print(f"{'instance':{width}s} {'median us':>10s} {'p90 us':>10s} {'x floor':>8s}")
        for k, v in times.items():
            p90 = statistics.quantiles(v, n=10)[-1] / 1e3
            print(f"{k:{width}s} {med[k]:10.2f} {p90:10.2f} {med[k] / floor:8.2f}")
        ratio = med["native, attractor"] / floor
        print(f"\nnative attractor / trivial C floor: {ratio:.2f}x (goal <= 1.5x); pythonfmu attractor / native "
              f"attractor: {med['pythonfmu, attractor'] / med['native, attractor']:.2f}x")
        if a.compare is not None:
            for k in [k for k in med if k.endswith(f" ({a.compare.name})")]:
                print(f"{k[:-len(a.compare.name) - 3]}: {med[k[:-len(a.compare.name) - 3]] / med[k]:.3f}x of {k}")
        for s, _, _ in inst.values():
            s.terminate()
            s.freeInstance()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
