"""Benchmark (not a test): size and wall time of the controller's FMU state, get + serialize + deserialize + set.

    python -m harness.bench.bench_state [--dist DIST] [--repeats 200] [--library 500 3000]

For each controller FMU of ``--dist`` (``AttractorDOB-native.fmu``, ``AttractorDOB.fmu``) and each library size,
one instance runs the attractor predictor (q 3, N 16) on a periodic synthetic measurement until its library is
full, then ``--repeats`` times: fmi2GetFMUstate, fmi2SerializeFMUstate, fmi2DeSerializeFMUstate, fmi2SetFMUstate
(and the two fmi2FreeFMUstate), each call timed through fmpy's FMU2Slave. Also the kernel alone in Python
(``dobcore.kernel.compiled``: ``Kernel.state()`` + ``Kernel.set_state``, no FMU). Prints the blob size (bytes), the size
of the kernel's state image inside it, and the median of each phase in microseconds.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from harness.bench.bench_native_fmu import N, Q, _meas, _open

FMUS = (("native", "AttractorDOB-native.fmu"), ("pythonfmu", "AttractorDOB.fmu"))
PHASES = ("get", "serialize", "deserialize", "set")
MEAS = ("theta1", "theta2", "omega1", "omega2")


def _warm_instance(path: Path, unzip: Path, library: int, Ts: float, lag: int):
    """An instance whose attractor library holds ``library`` rows (capacity reached)."""
    s, vr = _open(path, unzip, "bench")
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setString([vr["predictor"]], ["attractor"])
    s.setInteger([vr["library_size"], vr["q"], vr["N"]], [library, Q, N])
    s.exitInitializationMode()
    warm = library + (Q - 1) * lag + 200
    for i in range(warm):
        s.setReal([vr[k] for k in MEAS], _meas(i * Ts))
        s.doStep(i * Ts, Ts)
    assert s.getBoolean([vr["predictor_ready"]])[0]
    return s


def _time_fmu(s, repeats: int) -> tuple[dict, int]:
    """Median microseconds of each phase over ``repeats`` round trips; and the blob size in bytes."""
    clock = time.perf_counter_ns
    times = {p: [] for p in PHASES}
    size = 0
    for _ in range(repeats):
        c0 = clock()
        st = s.getFMUstate()
        c1 = clock()
        blob = s.serializeFMUstate(st)
        c2 = clock()
        back = s.deSerializeFMUstate(blob)
        c3 = clock()
        s.setFMUstate(back)
        c4 = clock()
        s.freeFMUstate(st)
        s.freeFMUstate(back)
        size = len(blob)
        for p, a, b in zip(PHASES, (c0, c1, c2, c3), (c1, c2, c3, c4)):
            times[p].append(b - a)
    return {p: statistics.median(v) / 1e3 for p, v in times.items()}, size


def _time_kernel(library: int, Ts: float, lag: int, repeats: int) -> tuple[dict, int]:
    """The kernel alone: state() (get + serialize) and set_state (deserialize + set)."""
    from dobcore.kernel.compiled import CompiledController
    from dobcore.params import AttractorParams, ControllerParams

    c = CompiledController(ControllerParams(attractor=AttractorParams(q=Q, N=N, library_size=library)))
    for i in range(library + (Q - 1) * lag + 200):
        c.sample(*_meas(i * Ts))
    clock = time.perf_counter_ns
    w, r = [], []
    for _ in range(repeats):
        c0 = clock()
        img = c._kernel.state()
        c1 = clock()
        c._kernel.set_state(img)
        w.append(c1 - c0)
        r.append(clock() - c1)
    return {"serialize": statistics.median(w) / 1e3, "deserialize": statistics.median(r) / 1e3}, len(img)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dist", type=Path, default=None, help="folder of the FMUs (default: the checkout's dist/)")
    ap.add_argument("--repeats", type=int, default=200, help="timed round trips per instance (default 200)")
    ap.add_argument("--library", type=int, nargs="+", default=[500, 3000], help="library sizes (500 3000)")
    a = ap.parse_args(argv)
    from dobcore.params import ControllerParams
    from harness.resources import DIST

    dist = a.dist or DIST
    Ts = ControllerParams().Ts
    lag = round(ControllerParams().attractor.tau / Ts)
    print(f"FMU state round trip through fmpy, median of {a.repeats} (us); attractor q={Q}, N={N}, library full\n")
    print(f"{'instance':22s} {'library':>7s} {'bytes':>9s} " + " ".join(f"{p:>11s}" for p in PHASES)
          + f" {'total':>9s}")
    with tempfile.TemporaryDirectory(prefix="adob_bench_state_") as tmp:
        for label, name in FMUS:
            for lib in a.library:
                s = _warm_instance(dist / name, Path(tmp) / f"{label}{lib}", lib, Ts, lag)
                med, size = _time_fmu(s, a.repeats)
                s.terminate()
                s.freeInstance()
                print(f"{label:22s} {lib:7d} {size:9d} " + " ".join(f"{med[p]:11.1f}" for p in PHASES)
                      + f" {sum(med.values()):9.1f}", flush=True)
    for lib in a.library:
        med, size = _time_kernel(lib, Ts, lag, a.repeats)
        print(f"{'kernel image (Python)':22s} {lib:7d} {size:9d} {'':>11s} {med['serialize']:11.1f} "
              f"{med['deserialize']:11.1f} {'':>11s} {sum(med.values()):9.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
