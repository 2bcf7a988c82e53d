"""``attractor-dob run SCENARIO --out DIR``: co-simulate a scenario's modes, write the report.

SCENARIO is a built-in name (paper, friction, ts-sweep) or a TOML file; ``--set
section.key=value`` overrides any setting (e.g. ``--set controller.q=4``). Engines:

harness    (default) the two FMUs in dist/ on the fmpy master of ``harness/engine/master.py``;
           when --engine is not given and dist/ holds no FMUs, the reference engine, with a note
reference  the plain-Python reference loop (no FMU; the ground truth of the harness)
fmpy-ssp   an SSP of the FMUs in dist/ through fmpy's SSP runner (Jacobi order)
libcosim   an SSP of the FMUs in dist/ through libcosimpy (Jacobi order)

Outputs under DIR: metrics.json, one CSV per run (time first), PNG figures, report.md and
report.html (one self-contained file). A folder that an earlier run wrote is re-used: the files
that run wrote are removed first (metrics.json lists them), other files stay.

Exit codes: 2 for a bad scenario, option, --out or FMU, before any run; 0 when the runs ran,
also when one diverged (the report says so, with the FMU's message); with --strict, 1 when
a run failed or diverged.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from harness import pipeline
from harness.cli.common import UsageError, check_out_dir, say
from harness.engine.select import DEFAULT_ENGINE, ENGINE_NAMES, engine_defaults, native_dist, resolve_engine
from harness.engine.connections import NATIVE_CONTROLLER_FMU
from harness.engine import ENGINES, EngineError
from harness.scenario.overrides import literal_notes, shadowed_sets
from harness.scenario.scenarios import ScenarioError, load_scenario

__all__ = ["register"]


def _choose_controller(args, notes: list[str]) -> None:
    """``--controller native``: the engines get a dist folder whose controller is AttractorDOB-native.fmu
    (:func:`harness.engine.select.native_dist`); the reference engine has no FMU to swap."""
    if args.controller == "python":
        return
    if args.engine == "reference":
        raise UsageError("--controller native needs an FMU engine (harness, fmpy-ssp or libcosim); the reference "
                         "engine runs no FMU")
    try:
        args.dist = str(native_dist(Path(args.dist)))
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None
    notes.append(f"controller: {NATIVE_CONTROLLER_FMU} (native C, no Python)")


def _prepare(args, notes: list[str]) -> tuple[str, object]:
    """The engine and the scenario to run, every check before any work done (ScenarioError,
    UsageError or EngineError otherwise)."""
    check_out_dir(Path(args.out))
    _choose_controller(args, notes)  # --controller native: a dist folder with the native controller
    engine = resolve_engine(args.engine, Path(args.dist), notes)
    sets = list(args.set or [])
    if args.master:
        sets.append(f"scenario.master={args.master}")
    sets = engine_defaults(engine, bool(args.master), sets, notes)
    if args.modes:
        sets.append("scenario.modes=[" + ", ".join(f'"{m}"' for m in args.modes) + "]")
    scenario = load_scenario(args.scenario, sets)
    errs, more = shadowed_sets(scenario, args.set)
    if errs:
        raise UsageError(errs[0])
    notes += more + literal_notes(scenario)
    ENGINES[engine].check(scenario)  # its master; noise / d_ext only where the engine can
    return engine, scenario


def _print_results(doc: dict) -> bool:
    """One line per run (theta1 RMS error, DIVERGED with why); whether a run failed."""
    for key, m in doc["modes"].items():
        e = m["theta1_rms_error"]
        shown = f"{e * 1e3:8.3f} mrad" if isinstance(e, float) and e == e else "       - mrad"
        line = f"  {key:28s} theta1 RMS error {shown}"
        if m["diverged"]:
            why = doc["errors"].get(key) or "a non-finite value or a record that stopped early"
            line += f"  DIVERGED: {' '.join(str(why).split())[:200]}"
        print(line)
    return bool(doc["errors"]) or any(m["diverged"] for m in doc["modes"].values())


def _run(args) -> int:
    notes: list[str] = []
    try:
        engine, scenario = _prepare(args, notes)
    except (ScenarioError, UsageError, EngineError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for n in notes:
        say(n)
    out = Path(args.out)
    doc = pipeline.run_scenario(scenario, out, engine=engine, dist=Path(args.dist), notes=notes)
    print(f"wrote {out / 'report.md'} and {out / 'report.html'}")
    failed = _print_results(doc)
    if failed and not args.strict:
        print("  (a run failed or diverged: see the report; --strict makes that exit 1)")
    return 1 if failed and args.strict else 0


def register(sub) -> None:
    from harness.resources import DIST
    p = sub.add_parser("run", help="co-simulate a scenario and write metrics, figures, report",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="paper | friction | ts-sweep | path/to/scenario.toml")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a setting, e.g. --set controller.q=4 (repeatable)")
    p.add_argument("--modes", nargs="+", help="run only these modes")
    p.add_argument("--master", choices=("gauss-seidel", "jacobi", "plant-first"), help="master ordering")
    p.add_argument("--engine", choices=ENGINE_NAMES, default=None,
                   help=f"default: {DEFAULT_ENGINE}, or reference (with a note) when --dist holds "
                        f"no FMUs; an engine given explicitly never falls back")
    p.add_argument("--dist", default=str(DIST), help="folder with the FMUs (default: %(default)s)")
    p.add_argument("--controller", choices=("python", "native"), default="python",
                   help="the controller FMU: AttractorDOB.fmu (python, default) or AttractorDOB-native.fmu "
                        "(native: C, no Python; the same results bit for bit)")
    p.add_argument("--strict", action="store_true", help="exit 1 when a run failed or diverged")
    p.set_defaults(func=_run)
