"""Benchmark: cost of one attractor-predictor sample (append d(k), predict d(k+1)).

It times the specification, :class:`dobcore.predictors.AttractorPredictor` (plain numpy, what
``backend = python`` runs: the readable reference, slow); the compiled kernel runs a whole
controller sample in about 2 us (docs/develop/performance.md).

Run:  python -m harness.bench.bench_predictor_cost [--samples 3000] [--repeats 5]

For library sizes 1,000 / 10,000 / 50,000 (q = 3, N = 16, tau = 80 ms at Ts = 10 ms) the
library is first filled with a quasi-periodic disturbance like the closed loop's, then each
``update`` call is timed with ``perf_counter_ns``. Prints median, mean and 99th percentile per
sample (the mean includes the periodic exact re-seeds), for the default ``tracking`` search and
for the ``exact`` (brute-force) search, plus the 50k/1k ratio of medians.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from dobcore.params import AttractorParams
from dobcore.predictors import AttractorPredictor

TS = 0.01


def disturbance(n: int, seed: int = 0) -> np.ndarray:
    """A closed-loop-like disturbance: 0.7 Hz fundamental, harmonics, slow drift, noise."""
    t = np.arange(n) * TS
    rng = np.random.default_rng(seed)
    w = 2 * np.pi * 0.7
    return (2.0 * np.sin(w * t) + 0.6 * np.sin(2 * w * t + 0.4) + 0.2 * np.sin(3 * w * t + 1.1)
            + 0.05 * np.sin(0.05 * t) + 1e-4 * rng.standard_normal(n))


def time_updates(size: int, search: str, samples: int) -> np.ndarray:
    """Per-sample wall time (s) of ``samples`` updates after the library holds ``size`` points."""
    params = AttractorParams(q=3, tau=0.08, N=16, library_size=size, search=search,
                             min_library=min(200, size))
    pred = AttractorPredictor(params, TS)
    series = disturbance(size + pred.history_length + samples + 10)
    warm = size + pred.history_length + 10
    for v in series[:warm].tolist():
        pred.update(v)
    assert len(pred.library) == size and pred.ready
    out = np.empty(samples)
    clock = time.perf_counter_ns
    upd = pred.update
    for k, v in enumerate(series[warm:warm + samples].tolist()):
        t0 = clock()
        upd(v)
        out[k] = clock() - t0
    return out * 1e-9


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3, help="runs per cell; medians over all")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 50000])
    args = ap.parse_args(argv)
    print(f"attractor predictor, q=3 N=16 tau=80 ms Ts=10 ms, {args.samples} samples x "
          f"{args.repeats} runs per cell (us per sample)")
    print(f"{'search':<9} {'library':>8} {'median':>8} {'mean':>8} {'p99':>8}")
    medians = {}
    for search in ("tracking", "exact"):
        for size in args.sizes:
            if search == "exact" and size > 10000:
                samples = max(200, args.samples // 10)
            else:
                samples = args.samples
            t = np.concatenate([time_updates(size, search, samples) for _ in range(args.repeats)])
            med = float(np.median(t)) * 1e6
            medians[(search, size)] = med
            print(f"{search:<9} {size:>8} {med:8.1f} {t.mean() * 1e6:8.1f} "
                  f"{np.percentile(t, 99) * 1e6:8.1f}")
    lo, hi = min(args.sizes), max(args.sizes)
    print(f"tracking: median at {hi} / median at {lo} = "
          f"{medians[('tracking', hi)] / medians[('tracking', lo)]:.2f}")


if __name__ == "__main__":
    main()
