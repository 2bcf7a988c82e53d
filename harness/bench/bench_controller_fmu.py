"""Benchmark (not a test): per-doStep wall time of the controller FMU through fmpy vs the pythonfmu floor.

    python -m harness.bench.bench_controller_fmu [--steps 3000] [--keep DIR]

Builds, into a temp dir:
  - the controller FMU with the project's build step (harness.build.build_controller: loader with the
    error_status check),
  - the same controller FMU without the check (build_controller_fmu(..., error_status_vr=None), with the
    loader's exchange buffer as built),
  - the controller FMU as built with the parameter backend = python (the per-sample path in Python instead of
    the compiled kernel), for the ratio of the two in one run,
  - a trivial pythonfmu slave (one Real input, one Real output, do_step copies it) with a script name unique
    to this benchmark, with pythonfmu's own builder (the floor) and through the loader.
The controller runs the attractor predictor with library_size 10000, q 3, N 16 and is fed a periodic synthetic
measurement until the library is full; then the instances are stepped interleaved (one doStep each per round,
so drift hits all alike) and the median of the timed fmi2DoStep calls is reported. Inputs are set before each
doStep and are not timed.
"""
from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

TRIVIAL_SRC = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class AdobBenchTrivial(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = self.u
        return True
'''

LIB, Q, N = 10000, 3, 16


def _open(fmu_path: Path, unzip: Path, name: str):
    from fmpy.fmi2 import FMU2Slave

    with zipfile.ZipFile(fmu_path) as z:
        z.extractall(unzip)
        root = ET.fromstring(z.read("modelDescription.xml"))
    vr = {sv.get("name"): int(sv.get("valueReference")) for sv in root.iter("ScalarVariable")}
    s = FMU2Slave(guid=root.get("guid"), unzipDirectory=str(unzip),
                  modelIdentifier=root.find("CoSimulation").get("modelIdentifier"), instanceName=name)
    s.instantiate()
    return s, vr


def _meas(t: float) -> list[float]:
    w = 2 * math.pi
    return [0.3 * math.sin(w * 0.5 * t) + 0.05 * math.sin(w * 1.7 * t), 0.2 * math.sin(w * 0.8 * t + 0.4),
            0.3 * w * 0.5 * math.cos(w * 0.5 * t) + 0.05 * w * 1.7 * math.cos(w * 1.7 * t),
            0.2 * w * 0.8 * math.cos(w * 0.8 * t + 0.4)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="timed doSteps per instance (default 3000)")
    ap.add_argument("--keep", type=Path, default=None, help="build into this dir instead of a temp dir")
    a = ap.parse_args(argv)

    from harness.build.controller import build_controller_fmu
    from harness.build import build_controller
    from harness.resources import CONTROLLER_SCRIPT, CORE_DIR as CORE_PACKAGE
    from harness.build.description import patch_model_description
    from dobcore.fmu.variables import value_reference
    from dobcore.params import ControllerParams

    Ts = ControllerParams().Ts
    tmpctx = tempfile.TemporaryDirectory(prefix="adob_bench_") if a.keep is None else None
    tmp = Path(tmpctx.name) if tmpctx else a.keep
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        checked = build_controller(tmp / "checked")
        unchecked = build_controller_fmu(CONTROLLER_SCRIPT, [CORE_PACKAGE], tmp / "unchecked",
                                         model_description_patch=patch_model_description, error_status_vr=None,
                                         exchange_module="dobcore.fmu.exchange")
        script = tmp / "adob_bench_trivial_slave.py"
        script.write_text(TRIVIAL_SRC)
        (tmp / "trivial").mkdir(exist_ok=True)
        subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(tmp / "trivial")],
                       check=True, capture_output=True, cwd=tmp)
        (trivial,) = (tmp / "trivial").glob("*.fmu")
        trivial_loader = build_controller_fmu(script, [], tmp / "trivial_loader")
        print(f"built 4 FMUs in {time.perf_counter() - t0:.1f} s", flush=True)

        inst = {}
        inst["controller (check)"] = _open(checked, tmp / "u_checked", "c1")
        inst["controller (no check)"] = _open(unchecked, tmp / "u_unchecked", "c2")
        inst["controller (backend python)"] = _open(checked, tmp / "u_checked_py", "c3")
        inst["trivial pythonfmu (floor)"] = _open(trivial, tmp / "u_trivial", "t1")
        inst["trivial via loader"] = _open(trivial_loader, tmp / "u_trivial_loader", "t2")
        params = {"library_size": LIB, "q": Q, "N": N}
        for label, (s, vr) in inst.items():
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            if label.startswith("controller"):
                s.setString([vr["predictor"]], ["attractor"])
                s.setInteger([vr[k] for k in params], list(params.values()))
                if "python" in label:
                    s.setString([vr["backend"]], ["python"])
            s.exitInitializationMode()

        ctrl = [inst["controller (check)"], inst["controller (no check)"], inst["controller (backend python)"]]
        vin = [ctrl[0][1][k] for k in ("theta1", "theta2", "omega1", "omega2")]
        lag = round(ControllerParams().attractor.tau / Ts)
        warm = LIB + (Q - 1) * lag + 500  # library full (capacity reached), then some
        t0 = time.perf_counter()
        for i in range(warm):
            u = _meas(i * Ts)
            for s, _ in ctrl:
                s.setReal(vin, u)
                s.doStep(currentCommunicationPoint=i * Ts, communicationStepSize=Ts)
        ready = [bool(s.getBoolean([vr["predictor_ready"]])[0]) for s, vr in ctrl]
        assert all(ready), ready
        print(f"warm-up: {warm} samples ({warm * Ts:g} s simulated) in {time.perf_counter() - t0:.1f} s, "
              f"predictor_ready = {ready}", flush=True)

        times = {k: [] for k in inst}
        set_times = {k: [] for k in inst if k.startswith("controller")}
        getint = []
        es = [value_reference("error_status")]
        clock = time.perf_counter_ns
        items = list(inst.items())
        for j in range(a.steps):
            i = warm + j
            t = i * Ts
            u = _meas(t)
            # the instance stepped first in a round runs a few us slower (measured: ~5 us, whichever
            # it is), so the order alternates between rounds
            for label, (s, vr) in (items if j % 2 == 0 else items[::-1]):
                if label.startswith("controller"):
                    c0 = clock()
                    s.setReal(vin, u)
                    set_times[label].append(clock() - c0)
                else:
                    s.setReal([vr["u"]], [u[0]])
                c0 = clock()
                s.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
                times[label].append(clock() - c0)
            c0 = clock()
            ctrl[1][0].getInteger(es)
            getint.append(clock() - c0)
        out = ctrl[0][0].getReal([ctrl[0][1]["tau1"]])
        assert all(math.isfinite(v) for v in out)

        med = {k: statistics.median(v) / 1e3 for k, v in times.items()}
        floor = med["trivial pythonfmu (floor)"]
        print(f"\nmedian fmi2DoStep wall time through fmpy FMU2Slave, {a.steps} timed steps each "
              f"(attractor, library_size={LIB}, q={Q}, N={N}, library full)\n")
        print(f"{'instance':34s} {'median us':>10s} {'p90 us':>10s} {'x floor':>8s}")
        for k, v in times.items():
            p90 = statistics.quantiles(v, n=10)[-1] / 1e3
            print(f"{k:34s} {med[k]:10.1f} {p90:10.1f} {med[k] / floor:8.2f}")
        check_cost = med["controller (check)"] - med["controller (no check)"]
        print(f"\nratio controller (as built) / floor: {med['controller (check)'] / floor:.2f}x (target <= 4x)")
        print(f"error_status check: {check_cost:+.1f} us per doStep (difference of medians; a successful "
              f"doStep is not checked since the slave reports failures as fmi2Discard); "
              f"an fmi2GetInteger of error_status from Python via fmpy: {statistics.median(getint) / 1e3:.1f} us "
              f"(includes ctypes; the loader calls it from C)")
        print("fmi2SetReal of the 4 measured inputs (not checked: inputs cannot fail at set time): "
              + ", ".join(f"{k} {statistics.median(v) / 1e3:.1f} us" for k, v in set_times.items()))
        for s, _ in inst.values():
            s.terminate()
            s.freeInstance()
    finally:
        if tmpctx:
            tmpctx.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
