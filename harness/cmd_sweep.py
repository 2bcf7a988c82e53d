"""``attractor-dob sweep SPEC.toml --out DIR``: a grid / Monte Carlo study on Dask.

See :mod:`harness.sweep` for the spec format. Results: DIR/results.parquet and results.csv
(one row per point and mode, written as they arrive), figures and report.md.
"""
from __future__ import annotations

import argparse
import sys

from .scenarios import ScenarioError

__all__ = ["register"]


def _run(args) -> int:
    from .sweep import SweepError, run_sweep
    try:
        s = run_sweep(args.spec, args.out, scheduler=args.scheduler, workers=args.workers,
                      resume=args.resume, max_points=args.max_points,
                      dist=args.dist, batch=args.batch)
    except (SweepError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{s['rows']} rows in {s['out']}/results.parquet ({s['new']} new, {s['skipped']} "
          f"skipped, {s['failed_new']} not ok); {s['rate']:.2f} rows/s")
    return 0


def register(sub) -> None:
    from .sweep import DEFAULT_MAX_POINTS
    p = sub.add_parser("sweep", help="grid / Monte Carlo study of a scenario on Dask",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="sweep spec TOML (e.g. harness/sweeps/stability_band.toml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, help="LocalCluster process workers (default: CPUs)")
    p.add_argument("--resume", action="store_true",
                   help="skip the points already in DIR/results.*")
    p.add_argument("--max-points", type=int, default=DEFAULT_MAX_POINTS,
                   help="refuse specs with more runs than this (default: %(default)s)")
    p.add_argument("--dist", help="folder with the FMUs for the harness engine (default: the "
                                   "spec's sweep.dist, else dist/)")
    p.add_argument("--batch", type=int, default=None,
                   help="points per Dask task (default: tasks of a quarter of a worker's share of "
                        "the points left, 16 at most, shrinking to 1 toward the end)")
    p.set_defaults(func=_run)
