"""``auto`` against ``estimate`` on the rows of the method benchmark (harness.bench.bench_method).

    python -m harness.bench.bench_auto [--engine reference|harness] [--dist DIR] [--rows NAME ...]
                                       [--helps-below X] [--judge trial|one-step] [--json FILE]

For each row (a scenario with ``--set`` overrides and a metrics window, the rows of
:data:`harness.bench.bench_method.ROWS`), runs the DOB estimate alone and the ``auto`` mode
(:func:`harness.engine.auto.run_auto`: a warm-up with the estimate, the embedding chosen on its
d_est1, then the run), and prints theta1 RMS error over the row's learning and steady windows
(mrad, one run each), auto / estimate
(<= 1: auto is not worse), what auto ran (attractor or estimate) with its q, tau, delay rule, and
the validation's one-step NRMSE as it runs over persistence's (the figure
:data:`harness.engine.auto.HELPS_BELOW` is compared with). ``--helps-below inf`` turns the
rule off (auto always runs the attractor predictor): the measurement the rule was chosen from.
``--judge`` picks how auto judges the predictor (default ``trial``: a closed-loop warm-up run of
the chosen settings, :func:`harness.engine.auto.trial_helps`; ``one-step``: the earlier
gated one-step rule). Besides the method rows, :data:`EXTRA_ROWS` (the ``square-wave``,
``two-tone``, ``two-axis`` and ``encoder`` scenarios), and for every row the fixed attractor of the scenario
(its own q, tau, N) and the share of its gain auto keeps, (est - auto) / (est - attractor)
where the attractor is better than the estimate.

A benchmark script, not a test: it prints the table (and ``--json FILE`` writes it).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from harness.bench.bench_method import ROWS, Row, _runner, _window_rms

#: rows beyond the method benchmark's: cases nobody tuned the method on
EXTRA_ROWS = (
    Row("square wave +-2 N m, 2 s (scenario)", "square-wave", (), 30.0, None),
    Row("two-tone reference (scenario)", "two-tone", (), 30.0, None),
    Row("encoder 14 bit (scenario)", "encoder", ("encoder.seed=1",), 30.0, None),
    Row("two-axis, g = 25 rad/s (scenario)", "two-axis", (), 30.0, None),
    Row("encoder 12 bit (scenario)", "encoder", ("encoder.bits=12", "encoder.seed=1"), 30.0,
        None),
)


def run_row(row, engine: str, dist: Path | None, helps_below: float,
            judge: str = "trial") -> dict:
    """estimate, the fixed attractor and auto on one row: errors (rad) over its windows and
    auto's choice."""
    import dataclasses
    from harness.engine import auto as auto_embedding
    from harness.scenario.scenarios import load_scenario

    sc = load_scenario(row.scenario, list(row.sets) + ['scenario.modes=["estimate"]'])
    sc = dataclasses.replace(sc, variants=())
    (_, _, ctrl, plant), = list(sc.runs())
    run = _runner(engine, sc, dist)
    warm = _runner(engine, auto_embedding.warmup_scenario(sc), dist)
    t0 = time.perf_counter()
    est = run(dict(ctrl, predictor="estimate"), plant)
    att = run(dict(ctrl, predictor="attractor"), plant)
    res, _, info = auto_embedding.run_auto(run, warm, sc, dict(ctrl, predictor="auto"), plant,
                                           helps_below, judge)
    out = {"name": row.name, "choice": info, "wall_s": time.perf_counter() - t0}
    for window, lo, hi in (("learning", row.learn_lo, row.lo), ("steady", row.lo, row.hi)):
        e_est, e_att, e_auto = (_window_rms(r.data, lo, hi) for r in (est, att, res))
        out[window] = {"window": [lo, hi], "estimate": e_est, "attractor": e_att,
                       "auto": e_auto, "ratio_auto_estimate": e_auto / e_est,
                       "gain_kept": (e_est - e_auto) / (e_est - e_att) if e_att < e_est
                       else math.nan}
    return out


def table(results) -> str:
    """The results as a Markdown table (mrad)."""
    lines = ["| row | window (s) | estimate | attractor | auto | auto/est | gain kept | auto ran "
             "| q | tau (s) | NRMSE / persistence | trial / est |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        c = r["choice"]
        ratio = (c["nrmse"] / c["persistence_nrmse"]) if c.get("nrmse") is not None and \
            c.get("persistence_nrmse") else math.nan
        trial = (c.get("trial") or {}).get("ratio")
        for window in ("learning", "steady"):
            w = r[window]
            lo, hi = w["window"]
            kept = "-" if math.isnan(w["gain_kept"]) else f"{w['gain_kept']:.0%}"
            lines.append(
                f"| {r['name']} | {lo:g}–{'end' if hi is None else f'{hi:g}'} | "
                f"{w['estimate'] * 1e3:#.3g} | {w['attractor'] * 1e3:#.3g} | "
                f"{w['auto'] * 1e3:#.3g} | {w['ratio_auto_estimate']:.2f} | {kept} | "
                f"{c.get('predictor', 'failed')} | {c.get('q', '-')} | "
                f"{c.get('tau', math.nan):g} | {ratio:.2f} | "
                f"{'-' if trial is None else f'{trial:.2f}'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from harness.engine.auto import HELPS_BELOW
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--engine", choices=("reference", "harness"), default="reference")
    ap.add_argument("--dist", default="dist", help="folder with the FMUs (harness engine)")
    ap.add_argument("--rows", nargs="*", help="only the rows whose name contains one of these")
    ap.add_argument("--helps-below", type=float, default=HELPS_BELOW,
                    help=f"auto's rule (default {HELPS_BELOW:g}; inf: always the attractor)")
    ap.add_argument("--trial-below", type=float, default=None,
                    help="the trial judge's threshold (default auto_embedding.TRIAL_BELOW)")
    ap.add_argument("--judge", choices=("trial", "one-step"), default="trial",
                    help="how auto judges the predictor (default trial)")
    ap.add_argument("--json", help="also write the results as JSON to this file")
    args = ap.parse_args(argv)
    if args.trial_below is not None:
        from harness.engine import auto as auto_embedding
        auto_embedding.TRIAL_BELOW = args.trial_below
    rows = [r for r in ROWS + EXTRA_ROWS if not args.rows or any(s in r.name for s in args.rows)]
    t0 = time.perf_counter()
    results = []
    for row in rows:
        results.append(run_row(row, args.engine, Path(args.dist), args.helps_below, args.judge))
        print(f"  ran {row.name}: {results[-1]['wall_s']:.1f} s", file=sys.stderr, flush=True)
    print(f"theta1 RMS error (mrad), engine {args.engine}, judge {args.judge}, "
          f"helps_below {args.helps_below:g}, "
          f"{time.perf_counter() - t0:.0f} s:")
    print(table(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
