"""Benchmark (not a test): what the loader's exchange fast path saves per communication step.

    python -m harness.bench.bench_exchange_paths [--steps 3000] [--repeats 5]

Builds two controller FMUs from the same sources into a temp dir: as ``attractor-dob build`` does
(the loader answers fmi2SetReal of inputs and fmi2GetReal/GetBoolean of exchange variables from the
slave's exchange buffer, without entering Python), and the same without the exchange module (every
call goes through pythonfmu to the slave's guarded ``set_real``/``get_real``). Both run the
``estimate`` predictor, so the per-sample arithmetic is small and the exchange dominates. One
communication step is: fmi2SetReal of the 4 measured inputs, fmi2DoStep (one sample), fmi2GetReal
of the 8 Real outputs and fmi2GetBoolean of predictor_ready, through fmpy's FMU2Slave. The two
instances are stepped interleaved (alternating order); each repeat takes the median of ``--steps``
timed steps per instance; the table gives the median over the repeats and the ratio within a repeat.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from harness.bench.bench_controller_fmu import _meas, _open


def _build(tmp: Path) -> dict[str, Path]:
    from harness.build.controller import build_controller_fmu
    from harness.build import build_controller
    from harness.build.core_files import stage_core
    from harness.resources import CONTROLLER_SCRIPT
    from harness.build.description import patch_model_description

    fast = build_controller(tmp / "fast")
    core = stage_core(tmp / "core")
    slow = build_controller_fmu(CONTROLLER_SCRIPT, [core], tmp / "slow",
                                model_description_patch=patch_model_description,
                                exchange_module=None, state_module="dobcore.fmu.state_format", require=())
    return {"loader fast path (as built)": fast, "through pythonfmu (no fast path)": slow}


def _step(s, vin, vout, vready, u, t, Ts):
    s.setReal(vin, u)
    s.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
    s.getReal(vout)
    s.getBoolean(vready)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per instance and repeat")
    ap.add_argument("--repeats", type=int, default=5, help="repeats (default 5)")
    a = ap.parse_args(argv)
    from dobcore.signals import EXCHANGE_OUTPUTS
    from dobcore.params import ControllerParams

    Ts = ControllerParams().Ts
    with tempfile.TemporaryDirectory(prefix="adob_bench_ex_") as tmpname:
        tmp = Path(tmpname)
        fmus = _build(tmp)
        inst = {label: _open(path, tmp / f"u{i}", f"c{i}") for i, (label, path) in enumerate(fmus.items())}
        for s, vr in inst.values():
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.setString([vr["predictor"]], ["estimate"])
            s.exitInitializationMode()
        vr = next(iter(inst.values()))[1]
        vin = [vr[k] for k in ("theta1", "theta2", "omega1", "omega2")]
        vout = [vr[k] for k in EXCHANGE_OUTPUTS if k != "predictor_ready"]
        vready = [vr["predictor_ready"]]
        items = list(inst.items())
        per_repeat = {k: [] for k in inst}
        ratios = []
        i = 0
        for _ in range(a.repeats):
            times = {k: [] for k in inst}
            for j in range(a.steps):
                t = i * Ts
                u = _meas(t)
                for label, (s, _vr) in (items if j % 2 == 0 else items[::-1]):
                    c0 = time.perf_counter_ns()
                    _step(s, vin, vout, vready, u, t, Ts)
                    times[label].append(time.perf_counter_ns() - c0)
                i += 1
            med = {k: statistics.median(v) / 1e3 for k, v in times.items()}
            for k, v in med.items():
                per_repeat[k].append(v)
            ratios.append(med[items[1][0]] / med[items[0][0]])
        outs = [s.getReal(vout) for s, _ in inst.values()]
        assert outs[0] == outs[1], "the two FMUs disagree"
        print(f"one communication step (setReal 4 inputs, doStep, getReal 8 + getBoolean 1) through fmpy, "
              f"predictor estimate; median of {a.steps} steps per repeat, median of {a.repeats} repeats\n")
        print(f"{'instance':36s} {'median us':>10s}")
        for k, v in per_repeat.items():
            print(f"{k:36s} {statistics.median(v):10.1f}")
        print(f"\nratio no fast path / fast path (median of the per-repeat ratios): {statistics.median(ratios):.2f}x")
        for s, _ in inst.values():
            s.terminate()
            s.freeInstance()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
