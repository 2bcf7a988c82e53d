"""Benchmark of the Dask sweep: points per second with 1 and 2 process workers, scaling
efficiency, and the per-point overhead beyond the co-simulation itself.

    python -m harness.bench.bench_sweep [--dist DIR] [--points 24] [--repeats 3] [--t-end 20]
                                        [--timeout S]

Each point is the paper scenario's attractor mode at ``--t-end`` s simulated (a different DOB
cutoff per point, so no two are the same task), co-simulated from the FMUs (harness engine).
Both LocalClusters (1 and 2 workers) are started and warmed up first (each worker runs a point,
so its imports and FMU extraction are not counted).

- rate = points / wall time of ``run_sweep`` (submission to last row written);
- scaling efficiency = rate(2 workers) / (2 rate(1 worker));
- overhead per point = wall time x workers / (the same points co-simulated one after the other
  in a process of their own without Dask, session reused) - 1, per repeat (alone, 1 worker, 2 workers
  back to back), median over the repeats. With 2 workers on 2 cores it includes the two
  co-simulations slowing each other down;
- the same in CPU time: the CPU time of the worker processes and of this process (client and
  scheduler) over the sweep, against the CPU time of the points alone: what the sweep machinery
  itself costs, less sensitive to the load of a shared machine than the wall time;
- per point and per sweep apart: each repeat also sweeps ``--points / --scale`` points, so that
  the marginal cost of a point, (wall(P) - wall(P/scale)) / (P - P/scale), separates from the
  fixed cost of a sweep (tables opened and written, tasks submitted and collected); the
  per-point overhead is that marginal cost x workers / (alone time per point) - 1;
- ``--timeout S`` gives every point a wall-clock limit (``sweep.timeout``): each worker then runs
  its points in a child process (:mod:`harness.sweep.timeout`), and the overheads include
  handing each point and its row through a pipe (the CPU column then misses the children's
  CPU time: read the wall and the same-run columns);
- in the same run: wall time x workers / (the sum of the rows' ``cosim_time``, the time each
  point spent inside the co-simulation on its worker) - 1. It compares the sweep with its own
  co-simulations, so the machine's drift between separate runs (identical co-simulations took
  27..42 ms of CPU from one minute to the next here) does not enter it.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness.engine.master import CosimSession
from harness.scenario.scenarios import load_scenario
from harness.sweep import make_client, run_sweep


def _spec_text(points: int, t_end: float, first: float = 60.0, timeout: float | None = None) -> str:
    cutoffs = ", ".join(f"{first + 2.0 * i:.1f}" for i in range(points))
    limit = f"timeout = {timeout}\n" if timeout else ""
    return (f'[sweep]\nbase = "paper"\nmodes = ["attractor"]\nengine = "harness"\n'
            f"window = [{t_end / 2}, {t_end}]\n{limit}"
            f'[grid]\n"controller.dob_cutoff" = [{cutoffs}]\n')


def _alone(session, points: int, t_end: float) -> tuple[float, float]:
    """(wall, CPU) time of the points co-simulated one after the other in this process (no
    Dask), in s; CPU = this process's user + system time over the loop."""
    total = 0.0
    cpu0 = time.process_time()
    for i in range(points):
        sc = load_scenario("paper", [f"controller.dob_cutoff={60.0 + 2.0 * i}",
                                     f"scenario.t_end={t_end}", f"scenario.metrics_from={t_end / 2}",
                                     'scenario.modes=["attractor"]'])
        (_, _, c, p), = list(sc.runs())
        t0 = time.perf_counter()
        session.run(c, p, t_end=sc.t_end, x0=sc.x0, solver_step=sc.solver_step)
        total += time.perf_counter() - t0
    return total, time.process_time() - cpu0


def _process_cpu() -> float:
    return time.process_time()


def _sweep_cpu(client) -> float:
    """CPU time (s) used so far by the worker processes and by this one (client, scheduler)."""
    return sum(client.run(_process_cpu).values()) + time.process_time()


def _alone_elsewhere(dist: Path, points: int, t_end: float) -> tuple[float, float]:
    """:func:`_alone` in a fresh process: this one runs Dask's client and scheduler threads,
    and any Python thread beside a co-simulation slows it (every ctypes call into an FMU hands
    the GIL over)."""
    out = subprocess.run([sys.executable, "-m", "harness.bench.bench_sweep", "--alone",
                          "--dist", str(dist), "--points", str(points), "--t-end", str(t_end)],
                         check=True, capture_output=True, text=True).stdout
    wall, cpu = out.split()[-2:]
    return float(wall), float(cpu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dist", help="folder with the built FMUs (default: build into a temp folder)")
    ap.add_argument("--points", type=int, default=96)
    ap.add_argument("--scale", type=int, default=4,
                    help="also sweep points / scale points, for the marginal cost of a point")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--timeout", type=float, default=None,
                    help="a per-point limit in s (sweep.timeout): points run in a child process")
    ap.add_argument("--alone", action="store_true",
                    help="only time the points in this process and print the seconds (used by the "
                         "benchmark itself, in a process of its own)")
    args = ap.parse_args(argv)
    if args.alone:
        with CosimSession(args.dist) as session:
            _alone(session, 1, 1.0)  # imports and the first instantiation: not counted
            print(*_alone(session, args.points, args.t_end))
        return 0

    tmp = tempfile.TemporaryDirectory(prefix="adob-bench-sweep-")
    root = Path(tmp.name)
    dist = Path(args.dist) if args.dist else root / "dist"
    if not args.dist:
        from harness.build import build_all
        build_all(dist, quiet=True)
    spec = root / "spec.toml"
    spec.write_text(_spec_text(args.points, args.t_end, timeout=args.timeout))
    small_n = max(1, args.points // args.scale)
    small = root / "small.toml"
    small.write_text(_spec_text(small_n, args.t_end, timeout=args.timeout))
    clients, warm = {}, {}
    try:
        for workers in (1, 2):
            clients[workers] = make_client(workers=workers)
            t0 = time.perf_counter()
            w = root / f"warm{workers}.toml"
            w.write_text(_spec_text(2 * workers, 1.0, first=20.0, timeout=args.timeout))
            run_sweep(w, root / f"warm{workers}", client=clients[workers], progress=False,
                      plots=False, dist=dist)
            warm[workers] = time.perf_counter() - t0
        # one repeat = the points alone, then swept with 1 and with 2 workers, back to back,
        # so that the machine's load drifts alike over the three; ratios are per repeat
        rows = {1: [], 2: []}
        marginal = {1: [], 2: []}
        in_run = {1: [], 2: []}
        alone = []
        for r in range(args.repeats):
            alone.append(_alone_elsewhere(dist, args.points, args.t_end))
            per_point = alone[-1][0] / args.points
            for workers, client in clients.items():
                s_small = run_sweep(small, root / f"s{workers}r{r}", client=client, progress=False,
                                    plots=False, dist=dist)
                cpu0 = _sweep_cpu(client)
                s = run_sweep(spec, root / f"w{workers}r{r}", client=client, progress=False,
                              plots=False, dist=dist)
                cpu = _sweep_cpu(client) - cpu0
                assert s["new"] == args.points and s["failed_new"] == 0, s
                rows[workers].append((s["elapsed"], s["elapsed"] * workers / alone[-1][0] - 1.0,
                                      cpu / alone[-1][1] - 1.0))
                m = (s["elapsed"] - s_small["elapsed"]) / (args.points - small_n)
                fixed = s_small["elapsed"] - small_n * m
                marginal[workers].append((m * workers / per_point - 1.0, fixed, s["batch"]))
                import pandas as pd
                cosim = pd.read_csv(root / f"w{workers}r{r}" / "results.csv")["cosim_time"].sum()
                in_run[workers].append(s["elapsed"] * workers / cosim - 1.0)
    finally:
        for client in clients.values():
            cluster = client.cluster
            client.close()
            cluster.close()

    med = statistics.median
    limit = f"; sweep.timeout = {args.timeout:g} s (points in a child process)" if args.timeout else ""
    print(f"paper scenario, mode attractor, {args.t_end:g} s simulated per point, {args.points} "
          f"points, {args.repeats} repeats (machine: 2 cores); medians over the repeats{limit}")
    walls = [a[0] for a in alone]
    print(f"points alone (a process of their own, no Dask): {med(walls):.2f} s "
          f"({med(walls) / args.points * 1e3:.0f} ms a point; repeats "
          + ", ".join(f"{a:.2f}" for a in walls) + " s)")
    print(f"{'workers':>7} {'wall [s]':>9} {'points/s':>9} {'warm-up [s]':>12} {'overhead (wall)':>16}"
          f" {'overhead (CPU)':>15}  per repeat (wall / CPU)")
    rate = {}
    for workers in (1, 2):
        wall = med(w for w, _, _ in rows[workers])
        rate[workers] = args.points / wall
        print(f"{workers:7d} {wall:9.2f} {rate[workers]:9.2f} {warm[workers]:12.2f} "
              f"{med(o for _, o, _ in rows[workers]):16.1%} {med(c for _, _, c in rows[workers]):15.1%}  "
              + ", ".join(f"{o:.0%}/{c:.0%}" for _, o, c in rows[workers]))
    print("overhead (CPU): CPU time of the worker processes and of the client/scheduler process "
          "over the sweep, against the CPU time of the points alone")
    print(f"\nper point and per sweep apart (sweeps of {small_n} and {args.points} points):")
    print(f"{'workers':>7} {'points/task':>12} {'overhead per point':>19} {'fixed per sweep [s]':>20}"
          f"  per repeat")
    for workers in (1, 2):
        ms = marginal[workers]
        print(f"{workers:7d} {ms[-1][2]:12d} {med(o for o, _, _ in ms):19.1%} "
              f"{med(f for _, f, _ in ms):20.3f}  " + ", ".join(f"{o:.0%}/{f:.2f} s" for o, f, _ in ms))
    print("\noverhead in the same run (wall x workers / sum of the points' cosim_time - 1):")
    for workers in (1, 2):
        print(f"{workers:7d} workers {med(in_run[workers]):8.1%}  per repeat "
              + ", ".join(f"{o:.1%}" for o in in_run[workers]))
    print(f"scaling efficiency 1 -> 2 workers: {rate[2] / (2 * rate[1]):.0%}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
