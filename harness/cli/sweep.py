"""``attractor-dob sweep SPEC.toml --out DIR``: a grid / Monte Carlo study on Dask.

The spec format: docs/use/sweeps.md (and :mod:`harness.sweep`). Results: DIR/results.parquet and
results.csv (one row per point and mode, written as they arrive), figures and report.md; the
window the metrics score (``sweep.window`` = [metrics_from, t_end]) is in every row
(window_from, window_to), in the figures' titles and in the command's last line.

``--max-points N`` runs at most N runs (points x modes): a larger spec runs its first
N // modes points, says so, and a later ``--resume`` with a larger N adds the rest. Without
it a spec of more than 5000 runs is refused (the guard against a mistyped grid).

On an existing cluster (``--scheduler``) the workers need the same attractor-dob as the client
and nothing else: the FMUs, the base scenario and the files it names are shipped to them by
content (docs/use/sweeps-on-dask.md).

Exit codes: 2 for a bad spec or option (before any point runs or any FMU loads), or a worker
whose versions differ from the client's (named, before any point is submitted); 0 when the
sweep ran, also when points diverged, failed or timed out (those are rows of the results; a
warning line on stderr counts them and shows the most frequent error); with --strict, 1 when
any row is not ok.
"""
from __future__ import annotations

import argparse
import sys

from harness.scenario.scenarios import ScenarioError

__all__ = ["register"]


def _whole(option: str, value, low: int = 1) -> str | None:
    if value is not None and value < low:
        return f"{option} {value}: a whole number >= {low}"
    return None


def _check_size(spec, limit: bool, max_points: int) -> None:
    """Say when --max-points limits the sweep; refuse a spec over the default limit."""
    from harness.sweep import SweepError, count_runs
    n_points, n_runs = count_runs(spec)
    if n_runs <= max_points:
        return
    if not limit:
        raise SweepError(f"the spec gives {n_points} points x {len(spec.modes)} modes = "
                         f"{n_runs} runs, more than the {max_points} a sweep runs unless "
                         f"told: give --max-points {n_runs} to run them all, or a smaller "
                         f"--max-points to run the first ones")
    keep = max_points // len(spec.modes)
    if keep >= 1:
        print(f"note: the spec gives {n_points} points x {len(spec.modes)} modes = "
              f"{n_runs} runs; --max-points {max_points} limits this sweep to the first "
              f"{keep} points ({keep * len(spec.modes)} runs). Run it again with "
              f"--resume and a larger --max-points for the rest.", file=sys.stderr)


def _run(args) -> int:
    from harness.sweep import DEFAULT_MAX_POINTS, SweepError, load_spec, run_sweep
    from harness.cli.common import UsageError, check_out_dir
    for problem in (_whole("--workers", args.workers), _whole("--max-points", args.max_points),
                    _whole("--batch", args.batch)):
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
    limit = args.max_points is not None
    max_points = args.max_points if limit else DEFAULT_MAX_POINTS
    try:
        check_out_dir(args.out)
        _check_size(load_spec(args.spec), limit, max_points)
        s = run_sweep(args.spec, args.out, scheduler=args.scheduler, workers=args.workers,
                      resume=args.resume, max_points=max_points, limit=limit,
                      dist=args.dist, batch=args.batch)
    except (SweepError, ScenarioError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    _print_summary(s)
    if args.strict and s.get("not_ok_all", {}).get("count"):
        return 1
    return 0


def _print_summary(s: dict) -> None:
    """The rows line (with the scored window) on stdout; notes and the not-ok line on stderr."""
    print(f"{s['rows']} rows in {s['out']}/results.parquet ({s['new']} new, {s['skipped']} "
          f"skipped, {s['failed_new']} not ok); {s['rate']:.2f} rows/s; {_window_words(s)}")
    for note in s.get("notes", ()):
        print(f"note: {note}", file=sys.stderr)
    for which, label in (("not_ok_new", "new rows"), ("not_ok_all", "rows")):
        line = _not_ok_line(s.get(which), label)
        if line:   # the new rows when some failed; else the kept ones, on --resume
            print(line, file=sys.stderr)
            break


def _window_words(s: dict) -> str:
    """The window the metrics score (metrics_from..t_end of the runs), in words."""
    windows = s.get("window") or []
    if len(windows) == 1:
        (a, b), = windows
        return f"metrics over {a:g}..{b:g} s of each run"
    return f"metrics over metrics_from..t_end of each run ({len(windows)} windows)"


def _not_ok_line(n: dict | None, label: str) -> str | None:
    """One warning line: how many rows are not ok, by status, and the most frequent error."""
    if not n or not n["count"]:
        return None
    by = ", ".join(f"{k} {v}" for k, v in sorted(n["by_status"].items()))
    ex = n["example"]
    err = " ".join(str(ex["error"]).split())
    err = err if len(err) <= 200 else err[:200] + "..."
    return (f"warning: {n['count']} of {n['of']} {label} not ok ({by}); e.g. point "
            f"{ex['point']} mode {ex['mode']} (of {ex['same_kind']} such row"
            f"{'s' if ex['same_kind'] != 1 else ''}): "
            f"{err or '(no error message)'}")


def register(sub) -> None:
    from harness.sweep import DEFAULT_MAX_POINTS
    p = sub.add_parser("sweep", help="grid / Monte Carlo study of a scenario on Dask",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="sweep spec TOML (e.g. harness/sweeps/stability_band.toml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, help="LocalCluster process workers, >= 1 (default: CPUs)")
    p.add_argument("--resume", action="store_true",
                   help="skip the points already in DIR/results.*")
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help="run at most N runs (points x modes): the first N // modes points of a "
                        f"larger spec, with a note (default: refuse a spec of more than "
                        f"{DEFAULT_MAX_POINTS} runs)")
    p.add_argument("--dist", help="folder with the FMUs for the harness engine (default: the "
                                   "spec's sweep.dist, else dist/)")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when a row of the results is not ok (diverged, failed or "
                        "timeout); without it such rows are results and the exit code is 0")
    p.add_argument("--batch", type=int, default=None,
                   help="points per Dask task (default: tasks of a quarter of a worker's share of "
                        "the points left, 16 at most, shrinking to 1 toward the end)")
    p.set_defaults(func=_run)
