"""Benchmark of the Dask sweep: points per second with 1 and 2 process workers, scaling
efficiency, and the per-point overhead beyond the co-simulation itself.

    python -m harness.bench.bench_sweep [--dist DIR] [--points 24] [--repeats 3] [--t-end 20]

Each point is the paper scenario's attractor mode at ``--t-end`` s simulated (a different DOB
cutoff per point, so no two are the same task), co-simulated from the FMUs (harness engine).
Per worker count: a LocalCluster is started and warmed up (each worker runs one point first,
so its imports and FMU extraction are not counted), then the sweep is timed ``--repeats``
times; the median is reported.

- rate = points / wall time of ``run_sweep`` (submission to last row written);
- scaling efficiency = rate(2 workers) / (2 rate(1 worker));
- overhead per point = (wall time x workers / points - t_alone) / t_alone, where t_alone is
  the mean of the same points co-simulated in this process without Dask (session reused).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from harness.master import CosimSession
from harness.scenarios import load_scenario
from harness.sweep import make_client, run_sweep


def _spec_text(points: int, t_end: float, first: float = 60.0) -> str:
    cutoffs = ", ".join(f"{first + 2.0 * i:.1f}" for i in range(points))
    return (f'[sweep]\nbase = "paper"\nmodes = ["attractor"]\nengine = "harness"\n'
            f"t_end = {t_end}\nmetrics_from = {t_end / 2}\n"
            f'[grid]\n"controller.dob_cutoff" = [{cutoffs}]\n')


def _alone(dist: Path, points: int, t_end: float) -> list[float]:
    """Wall time of each point co-simulated in this process (no Dask), session reused."""
    times = []
    with CosimSession(dist) as s:
        for i in range(points + 1):
            sc = load_scenario("paper", [f"controller.dob_cutoff={60.0 + 2.0 * i}",
                                         f"scenario.t_end={t_end}", f"scenario.metrics_from={t_end / 2}",
                                         'scenario.modes=["attractor"]'])
            (_, _, c, p), = list(sc.runs())
            t0 = time.perf_counter()
            s.run(c, p, t_end=sc.t_end, x0=sc.x0, solver_step=sc.solver_step)
            if i:  # the first run imports and instantiates: not counted
                times.append(time.perf_counter() - t0)
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dist", help="folder with the built FMUs (default: build into a temp folder)")
    ap.add_argument("--points", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=20.0)
    args = ap.parse_args(argv)

    tmp = tempfile.TemporaryDirectory(prefix="adob-bench-sweep-")
    root = Path(tmp.name)
    dist = Path(args.dist) if args.dist else root / "dist"
    if not args.dist:
        from harness.cmd_build import build_all
        build_all(dist, quiet=True)
    spec = root / "spec.toml"
    spec.write_text(_spec_text(args.points, args.t_end))
    alone = _alone(dist, args.points, args.t_end)
    t_alone = statistics.fmean(alone)  # wall x workers / points is a mean too

    rows = []
    for workers in (1, 2):
        client = make_client(workers=workers)
        try:
            t0 = time.perf_counter()
            warm = root / f"warm{workers}.toml"
            warm.write_text(_spec_text(2 * workers, 1.0, first=20.0))
            run_sweep(warm, root / f"warm{workers}", client=client, progress=False, plots=False,
                      dist=dist)
            t_warm = time.perf_counter() - t0
            walls = []
            for r in range(args.repeats):
                s = run_sweep(spec, root / f"w{workers}r{r}", client=client, progress=False,
                              plots=False, dist=dist)
                assert s["new"] == args.points and s["failed_new"] == 0, s
                walls.append(s["elapsed"])
        finally:
            cluster = client.cluster
            client.close()
            cluster.close()
        wall = statistics.median(walls)
        rows.append((workers, wall, args.points / wall, t_warm,
                     (wall * workers / args.points - t_alone) / t_alone))

    print(f"paper scenario, mode attractor, {args.t_end:g} s simulated per point, {args.points} "
          f"points, median of {args.repeats} sweeps per worker count (machine: 2 cores)")
    print(f"co-simulation alone (this process, no Dask): mean {t_alone * 1e3:.0f} ms per point "
          f"(median {statistics.median(alone) * 1e3:.0f}, min {min(alone) * 1e3:.0f}, "
          f"max {max(alone) * 1e3:.0f})")
    print(f"{'workers':>7} {'wall [s]':>9} {'points/s':>9} {'warm-up [s]':>12} {'overhead/point':>15}")
    for workers, wall, rate, warm, over in rows:
        print(f"{workers:7d} {wall:9.2f} {rate:9.2f} {warm:12.2f} {over:15.1%}")
    eff = rows[1][2] / (2 * rows[0][2])
    print(f"scaling efficiency 1 -> 2 workers: {eff:.0%}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
