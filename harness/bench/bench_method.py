"""The method held to account: theta1 RMS error of the DOB alone (``estimate``) and of the
attractor predictor, and their ratio, over settings and windows the paper's comparison does
not show, regenerated from the product (the scenarios of ``harness/scenario_files`` through the
runners of ``attractor-dob run``).

    python -m harness.bench.bench_method [--engine harness|reference] [--dist DIR] [--rows NAME ...]
                                         [--draws N] [--json FILE] [--set KEY=VALUE ...]

``harness`` (default) co-simulates the FMUs of ``--dist`` (default ``dist/``; built into a
temporary folder when that has none), ``reference`` runs the plain-Python loop. Each row is a
scenario with ``--set`` overrides, a learning window (5 s, after the reference ramp-in, to the
start of the steady window) and a steady window [lo, end] s, both from the same run. Columns:
theta1 RMS error (mrad) of estimate and attractor over the learning window and their ratio,
then of none, estimate, linear, attractor over the steady window, estimate / attractor (> 1:
the predictor wins), when the attractor's running error (one reference period) falls below the estimate's for
good (``predictor_helps_from``, s; "-" never), and the ratio a reviewer measured before with a
copy of the reference loop, where there is one, and for which window. Below the table, the
goals of issue 14: attractor <= 1.05 x estimate in every row and window, the paper's steady
gain >= 3.5 and the held-out reference's >= 4.5. ``--set KEY=VALUE`` applies to every row
(``--set controller.blend_time=0.0`` feeds the prediction back without the evidence blend,
as before it existed).

A second table gives the spread of the new scenarios over ``--draws`` N (default 8) draws
each: chaos with theta1(0) = k x 1e-12 rad (its figures are one draw of a chaotic motion: the
runs part after seconds, as attractor_literal's do in docs/use/results.md), noise with noise.seed and
external with disturbance.seed = 1..N (other realisations of the same noise and the same
attractor); ``--draws 0`` leaves it out.

A benchmark script, not a test: it prints the tables (and ``--json FILE`` writes them).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MODES = ("none", "estimate", "linear", "attractor")


@dataclass(frozen=True)
class Row:
    """One row: ``scenario`` with ``sets`` (``--set`` overrides), its steady window [lo, hi] s
    (hi None: the end of the run) and its learning window [learn_lo, lo] s (the reference
    ramp-in is over by 5 s), and the reviewer's (estimate, attractor) mrad, if measured, with
    the window it is for (``"learning"`` or ``"steady"``)."""

    name: str
    scenario: str
    sets: tuple = ()
    lo: float = 30.0
    hi: float | None = None
    reviewer: tuple | None = None
    reviewer_window: str = "steady"
    learn_lo: float = 5.0


PAPER_20MS = ("controller.Ts=0.02",)
#: the rows of issue 14's table (its g = 200 and Ts = 20 ms, g = 50 rows were measured over
#: 5..30 s of 30 s runs: the same runs to 30 s, here run on to 60 s for a steady window too),
#: the held-out reference and the three scenarios; every row in both windows
ROWS = (
    Row("paper", "paper", (), 30.0, None, (1.01, 0.279)),
    Row("g = 200 rad/s", "paper", ("controller.dob_cutoff=200.0",), 30.0, None, (0.700, 3.74),
        "learning"),
    Row("Ts = 20 ms, g = 50 rad/s", "paper", PAPER_20MS + ("controller.dob_cutoff=50.0",),
        30.0, None, (1.96, 3.94), "learning"),
    Row("Ts = 20 ms, g = 100 rad/s", "paper", PAPER_20MS + ("controller.dob_cutoff=100.0",),
        30.0, None, (6.12, 7.19)),
    Row("plant.b2 = 0.01 (not chaotic here)", "paper", ("plant.b2=0.01",), 30.0, None,
        (1.09, 0.869)),
    Row("velocity noise 0.005 rad/s", "paper", ("noise.omega_sigma=0.005",), 30.0, None,
        (1.03, 0.818)),
    Row("velocity noise 0.01 rad/s", "paper", ("noise.omega_sigma=0.01",), 30.0, None,
        (1.06, 1.22)),
    Row("held out: 0.35 rad at 0.8 Hz", "paper", ("controller.ref_amp1=0.35",
                                                  "controller.ref_freq1=0.8"), 30.0, None),
    Row("chaos (scenario)", "chaos", (), 60.0, None),
    Row("noise (scenario)", "noise", (), 30.0, None),
    Row("external (scenario)", "external", (), 60.0, None),
)

#: the goals of issue 14: attractor <= TIE x estimate in every row and window; the paper's and
#: the held-out row's steady gain (estimate / attractor) at least these
TIE = 1.05
GAIN_GOALS = {"paper": 3.5, "held out: 0.35 rad at 0.8 Hz": 4.5}

#: (scenario, what varies, its N values from the draw index k = 0..N-1, window start)
SPREADS = (
    ("chaos", "plant.theta1_0", lambda k: k * 1e-12, 60.0),
    ("noise", "noise.seed", lambda k: k + 1, 30.0),
    ("external", "disturbance.seed", lambda k: k + 1, 60.0),
)


def _runner(engine: str, scenario, dist: Path):
    """``run(ctrl, plant)`` of runs of ``scenario`` on ``engine`` (reference or harness on ``dist``)."""
    from harness.engine import make_engine
    from harness.scenario.runspec import spec_of
    eng = make_engine(engine, dist)
    return lambda ctrl, plant: eng.run(spec_of(scenario, ctrl, plant))


def _window_rms(data, lo, hi) -> float:
    t = np.asarray(data["time"], float)
    m = (t >= lo - 1e-9) & (t <= (t[-1] if hi is None else hi) + 1e-9)
    e = np.asarray(data["ref1"], float)[m] - np.asarray(data["theta1"], float)[m]
    return float(np.sqrt(np.mean(e * e))) if e.size else math.nan


def run_rows(rows, engine: str = "harness", dist: Path | None = None, progress=None,
             extra_sets: tuple = ()) -> list[dict]:
    """Run every row (shared runs once), with ``extra_sets`` (``--set`` overrides) after each
    row's own; return one dict per row: name, steady and learning window, theta1 RMS error
    (rad) per mode in each, ratios, predictor_helps_from (s), reviewer's (est, attr) mrad."""
    from harness.engine import ENGINES
    from harness.report.metrics import window_metrics
    from harness.scenario.scenarios import load_scenario

    cache: dict = {}
    out = []
    for row in rows:
        key = (row.scenario, row.sets + tuple(extra_sets))
        if key not in cache:
            sc = load_scenario(row.scenario, list(key[1]) + [
                "scenario.modes=[" + ", ".join(f'"{m}"' for m in MODES) + "]"])
            ENGINES[engine].check_master(sc.master, sc.comm_divisor)
            ENGINES[engine].check_inputs(sc)
            run = _runner(engine, sc, dist)
            t0 = time.perf_counter()
            recs, ctrls = {}, {}
            for _, mode, ctrl, plant in sc.runs():
                res = run(ctrl, plant)
                if res.error:
                    print(f"warning: {row.name} / {mode}: {res.error}", file=sys.stderr)
                recs[mode], ctrls[mode] = res.data, ctrl
            helps = window_metrics(recs, ctrls, metrics_from=sc.metrics_from)
            cache[key] = (recs, helps, time.perf_counter() - t0)
            if progress:
                progress(f"{row.scenario} {' '.join(row.sets)}: {cache[key][2]:.1f} s")
        recs, helps, _ = cache[key]
        errs = {m: _window_rms(recs[m], row.lo, row.hi) for m in MODES}
        learn = {m: _window_rms(recs[m], row.learn_lo, row.lo) for m in MODES}
        t_end = float(recs["estimate"]["time"][-1]) + (recs["estimate"]["time"][1] -
                                                       recs["estimate"]["time"][0])
        out.append({"name": row.name, "scenario": row.scenario, "sets": list(row.sets),
                    "window": [row.lo, round(t_end, 9) if row.hi is None else row.hi],
                    "theta1_rms_error": errs,
                    "ratio_estimate_attractor": errs["estimate"] / errs["attractor"],
                    "learning_window": [row.learn_lo, row.lo],
                    "theta1_rms_error_learning": learn,
                    "ratio_estimate_attractor_learning": learn["estimate"] / learn["attractor"],
                    "reviewer_window": row.reviewer_window,
                    "predictor_helps_from": helps["attractor"]["predictor_helps_from"],
                    "reviewer_mrad": list(row.reviewer) if row.reviewer else None})
    return out


def spreads(n: int, engine: str, dist: Path, progress=None, extra_sets: tuple = ()) -> list[dict]:
    """For each of :data:`SPREADS`: estimate and attractor over ``n`` draws (mrad) and the
    ratio's range and median."""
    out = []
    for name, key, value, lo in SPREADS:
        rows = [Row(f"{name} {key}={value(k)!r}", name, (f"{key}={value(k)!r}",), lo, None)
                for k in range(n)]
        res = run_rows(rows, engine, dist, progress, extra_sets)
        est = np.array([r["theta1_rms_error"]["estimate"] for r in res]) * 1e3
        att = np.array([r["theta1_rms_error"]["attractor"] for r in res]) * 1e3
        out.append({"scenario": name, "varies": key, "values": [value(k) for k in range(n)],
                    "estimate_mrad": est.tolist(), "attractor_mrad": att.tolist(),
                    "ratio": (est / att).tolist()})
    return out


def spread_table(results) -> str:
    """The spreads as a Markdown table."""
    lines = ["| scenario | draws | estimate (mrad) | attractor (mrad) | est/attr | median |",
             "|---|---|---|---|---|---|"]
    for r in results:
        e, a, q = (np.array(r[k]) for k in ("estimate_mrad", "attractor_mrad", "ratio"))
        lines.append(f"| {r['scenario']} | {len(q)} x {r['varies']} | {e.min():#.3g}..{e.max():#.3g} | "
                     f"{a.min():#.3g}..{a.max():#.3g} | {q.min():.2f}..{q.max():.2f} | "
                     f"{np.median(q):.2f} |")
    return "\n".join(lines)


def table(results) -> str:
    """The results as a Markdown table (mrad): each row's learning and steady window."""
    lines = ["| row | learning (s) | estimate | attractor | est/attr | steady (s) | none | estimate | "
             "linear | attractor | est/attr | attractor helps from (s) | reviewer est/attr |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        e, el = r["theta1_rms_error"], r["theta1_rms_error_learning"]
        rv = r["reviewer_mrad"]
        helps = r["predictor_helps_from"]
        lw, w = r["learning_window"], r["window"]
        lines.append(
            f"| {r['name']} | {lw[0]:g}–{lw[1]:g} | {el['estimate'] * 1e3:#.3g} | "
            f"{el['attractor'] * 1e3:#.3g} | {r['ratio_estimate_attractor_learning']:.2f} | "
            f"{w[0]:g}–{w[1]:g} | " + " | ".join(f"{e[m] * 1e3:#.3g}" for m in MODES)
            + f" | {r['ratio_estimate_attractor']:.2f} | "
            + (f"{helps:.1f}" if isinstance(helps, float) and math.isfinite(helps) else "-")
            + " | " + (f"{rv[0]:#.3g} / {rv[1]:#.3g} = {rv[0] / rv[1]:.2f} ({r['reviewer_window']})"
                       if rv else "-") + " |")
    return "\n".join(lines)


def goals(results) -> str:
    """One line per goal of issue 14 and whether these results meet it."""
    worst = []
    for r in results:
        for win, key in (("learning", "ratio_estimate_attractor_learning"),
                         ("steady", "ratio_estimate_attractor")):
            worst.append((1.0 / r[key], r["name"], win))
    bad = [w for w in worst if w[0] > TIE]
    out = [f"attractor <= {TIE} x estimate: {len(worst) - len(bad)} of {len(worst)} windows"
           + ("" if not bad else "; not in " + ", ".join(f"{n} {w} ({x:.2f}x)" for x, n, w in bad))]
    for r in results:
        goal = GAIN_GOALS.get(r["name"])
        if goal is not None:
            g = r["ratio_estimate_attractor"]
            out.append(f"{r['name']} steady gain {g:.2f} (goal >= {goal}): {'met' if g >= goal else 'NOT met'}")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--engine", choices=("harness", "reference"), default="harness")
    ap.add_argument("--dist", help="folder with the FMUs (default dist/, else a temporary build)")
    ap.add_argument("--rows", nargs="*", help="only the rows whose name contains one of these")
    ap.add_argument("--draws", type=int, default=8,
                    help="draws per new scenario for the spread table (0: none; default 8)")
    ap.add_argument("--json", help="also write the results as JSON to this file")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override for every row (e.g. controller.blend_time=0.0: the "
                         "prediction fed back as it is), after the row's own; repeatable")
    args = ap.parse_args(argv)
    rows = [r for r in ROWS if not args.rows or any(s in r.name for s in args.rows)]
    tmp = None
    dist = Path(args.dist or "dist")
    if args.engine == "harness" and not all((dist / f).is_file() for f in
                                            ("AttractorDOB.fmu", "DoublePendulum.fmu")):
        from harness.build import build_all
        tmp = tempfile.TemporaryDirectory(prefix="adob-bench-method-")
        dist = Path(tmp.name)
        build_all(dist, quiet=True)
    t0 = time.perf_counter()
    results = run_rows(rows, args.engine, dist,
                       progress=lambda s: print(f"  ran {s}", file=sys.stderr), extra_sets=tuple(args.sets))
    print(f"theta1 RMS error (mrad), engine {args.engine}, {time.perf_counter() - t0:.0f} s"
          + (f", with {' '.join(args.sets)}" if args.sets else "") + ":")
    print(table(results))
    print(goals(results))
    spread = []
    if args.draws > 0:
        t0 = time.perf_counter()
        spread = spreads(args.draws, args.engine, dist, extra_sets=tuple(args.sets))
        print(f"\nspread over draws, engine {args.engine}, {time.perf_counter() - t0:.0f} s:")
        print(spread_table(spread))
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": results, "spreads": spread}, indent=1,
                                              default=float) + "\n")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
