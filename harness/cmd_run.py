"""``attractor-dob run SCENARIO --out DIR``: co-simulate a scenario's modes, write the report.

SCENARIO is a built-in name (paper, friction, ts-sweep) or a TOML file; ``--set
section.key=value`` overrides any setting (e.g. ``--set controller.q=4``). Engines:

harness    (default) the two FMUs in dist/ on the fmpy master of ``harness/master.py``;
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
import os
import sys
import time
import zipfile
from pathlib import Path

from tqdm import tqdm

from .scenarios import ScenarioError, load_scenario

__all__ = ["register", "run_scenario", "ENGINES", "DEFAULT_ENGINE", "check_out_dir",
           "check_fmus", "shadowed_sets"]

ENGINES = ("harness", "reference", "fmpy-ssp", "libcosim")
DEFAULT_ENGINE = "harness"
#: the FMUs the engines other than ``reference`` need in --dist
FMU_NAMES = ("AttractorDOB.fmu", "DoublePendulum.fmu")


class UsageError(ValueError):
    """A bad option, --out or FMU: one line, exit 2, before any work."""


def _runner(engine: str, scenario, dist=None):
    """``run(controller_values, plant_values) -> LoopResult`` of runs of ``scenario`` on
    ``engine``: the older form of ``make_engine(engine, dist).run(spec)``, kept for callers
    written for it (``plant_values`` without x0 / solver_step get the scenario's)."""
    from .engines import make_engine
    from .runspec import spec_of
    eng = make_engine(engine, dist)

    def run(ctrl, plant):
        return eng.run(spec_of(scenario, ctrl, plant))
    return run


def _reference_runner(scenario):
    """The reference engine as ``run(ctrl, plant)`` (see :func:`_runner`)."""
    return _runner("reference", scenario)


def _harness_runner(scenario, dist: Path):
    """The harness engine on the FMUs of ``dist`` as ``run(ctrl, plant)`` (see :func:`_runner`)."""
    return _runner("harness", scenario, dist)


def _run_metrics(res, spec) -> dict:
    """metrics.json's entry of one run (:func:`harness.metrics.compute_metrics`), from the
    spec that ran (an ``auto`` run's chosen embedding, recorded under ``auto_embedding``)."""
    from .metrics import compute_metrics
    p = res.spec.params()
    m = compute_metrics(res.data, metrics_from=spec.metrics_from, t_end=spec.t_end,
                        ref_freq=p.ref_freq1, tau_max=p.tau_max1, error=res.error)
    if res.auto_embedding is not None:
        m["auto_embedding"] = res.auto_embedding
    return m


def run_scenario(scenario, out: Path, *, engine: str = "harness", dist: Path | None = None,
                 progress: bool = True, notes: list[str] | None = None) -> dict:
    """Run every (variant, mode) of ``scenario`` (its :class:`harness.runspec.RunSpec`\\ s) on
    ``make_engine(engine, dist)`` and write the outputs; return metrics.json.

    A run whose predictor is ``auto`` is first resolved by :mod:`harness.auto_embedding` on a
    warm-up run through the same engine; ``doc["modes"][key]["auto_embedding"]`` records the
    choice, and the run's wall time includes the warm-up and the selection. ``notes``: lines
    the command printed (a fallback engine, ...), repeated in the report."""
    from .engines import make_engine
    from .metrics import window_metrics
    from .report import write_outputs

    eng = make_engine(engine, dist)
    eng.check_master(scenario.master, scenario.comm_divisor)  # refused before any work
    records, metrics, errors, timings, ran = {}, {}, {}, {}, {}
    bar = tqdm(list(scenario.runs()), desc=f"{scenario.name}", unit="run", disable=not progress)
    for spec in bar:
        key = spec.key
        bar.set_postfix_str(key)
        t0 = time.perf_counter()
        res = eng.run(spec)
        timings[key] = time.perf_counter() - t0
        records[key], ran[key] = res.data, res.spec
        if res.error:
            errors[key] = res.error
        metrics[key] = _run_metrics(res, spec)
    bar.close()
    controls = {k: dict(s.controller) for k, s in ran.items()}
    # the learning window, when the predictor starts to help
    for key, extra in window_metrics(records, controls, metrics_from=scenario.metrics_from).items():
        metrics[key].update(extra)
    return write_outputs(out, scenario, records, metrics, errors, engine=engine, timings=timings,
                         controls=controls, specs=ran, notes=notes)


#: communication steps per sample the SSP engines run when the scenario does not say (the SSP's own step, Ts/10)
SSP_COMM_DIVISOR = 10


def _engine_defaults(engine: str, args, sets: list[str], notes: list[str]) -> list[str]:
    """The SSP engines are Jacobi masters: unless told otherwise they run master = jacobi at the SSP's step
    (Ts/10), and say so; an explicit --master or scenario.comm_divisor is honoured or refused by the engine."""
    if engine not in ("fmpy-ssp", "libcosim"):
        return sets
    said = []
    if not args.master and not any(s.split("=", 1)[0].strip() == "scenario.master" for s in sets):
        sets.append("scenario.master=jacobi")
        said.append("master = jacobi")
    if not any(s.split("=", 1)[0].strip() == "scenario.comm_divisor" for s in sets):
        sets.append(f"scenario.comm_divisor={SSP_COMM_DIVISOR}")
        said.append(f"comm_divisor = {SSP_COMM_DIVISOR} (the SSP's step, Ts/10)")
    if said:
        notes.append(f"engine {engine} is a Jacobi master; running with {' and '.join(said)}")
    return sets


# ---------------------------------------------------------------------------------------------
# Checks before any work
# ---------------------------------------------------------------------------------------------
def check_out_dir(out: Path, option: str = "--out") -> None:
    """UsageError unless ``out`` is a folder that exists or can be made, and can be written:
    an existing file, a path through a file or a folder without write permission is refused
    (before any work, rather than when the results are written)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out}: is a file, not a folder; give a folder (it is made "
                         f"if it does not exist)")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise UsageError(f"{option} {out}: {probe} is a file, so the folder cannot be made")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {out}: {probe} is not writable")


def _fmus_present(dist: Path) -> bool:
    return all((Path(dist) / n).is_file() for n in FMU_NAMES)


def check_fmus(dist: Path, engine: str) -> None:
    """UsageError unless both FMUs are in ``dist`` and are readable FMU archives (a zip file
    with a modelDescription.xml whose members pass their CRC check)."""
    dist = Path(dist)
    missing = [n for n in FMU_NAMES if not (dist / n).is_file()]
    if missing:
        raise UsageError(f"engine {engine}: {', '.join(missing)} not in {dist}: run `attractor-dob "
                         f"build` first (or give --dist DIR, or --engine reference)")
    for n in FMU_NAMES:
        path = dist / n
        try:
            with zipfile.ZipFile(path) as z:
                if "modelDescription.xml" not in z.namelist():
                    raise zipfile.BadZipFile("no modelDescription.xml in it")
                bad = z.testzip()
                if bad is not None:
                    raise zipfile.BadZipFile(f"member {bad} is damaged")
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise UsageError(f"{path} is not a valid FMU ({type(exc).__name__}: {exc}): rebuild "
                             f"with `attractor-dob build`; `attractor-dob validate` checks "
                             f"dist/") from None


def _resolve_engine(args, notes: list[str]) -> str:
    """The engine to run: the one given; else harness, or the reference engine with a note when
    --dist holds no FMU at all (only the default falls back; an explicit engine is refused)."""
    dist = Path(args.dist)
    if args.engine is not None:
        if args.engine != "reference":
            check_fmus(dist, args.engine)
        return args.engine
    if not any((dist / n).exists() for n in FMU_NAMES):
        notes.append(f"no FMUs in {dist}; run `attractor-dob build` first. Using the reference "
                     f"engine (the plain-Python loop; --engine harness would refuse)")
        return "reference"
    check_fmus(dist, DEFAULT_ENGINE)
    return DEFAULT_ENGINE


def _user_sets(sets) -> list[tuple[str, str, str]]:
    out = []
    for s in sets or ():
        if "=" not in s:
            continue
        path, value = s.split("=", 1)
        parts = path.strip().split(".")
        if len(parts) == 2 and parts[0] in ("controller", "plant"):
            out.append((s.strip(), parts[0], parts[1]))
    return out


def shadowed_sets(scenario, sets) -> tuple[list[str], list[str]]:
    """``--set controller.KEY`` / ``plant.KEY`` values that a variant or a ``[modes.<name>]``
    table of the scenario overrides: (errors for a value that no run would use, notes for one
    that some runs do not use).

    A ``[[variants]]`` entry wins over ``--set`` (the variants are the scenario's point), and
    ``--set`` cannot reach into a variant, so a value every variant overrides would change
    nothing while the report's settings showed it: that is refused, naming what to do instead.
    """
    errors, notes = [], []
    variants = list(scenario.variants) or [None]
    for text, section, key in _user_sets(sets):
        shadow, unused = _shadows(scenario, variants, section, key)
        if not shadow:
            continue
        said = ", ".join(f"{w}: {val!r}" for w, val in shadow.items())
        if unused < len(variants) * len(scenario.modes):
            notes.append(f"--set {text} does not apply where the scenario sets {section}.{key} "
                         f"itself ({said}); the other runs use it")
        elif any(w.startswith("variant ") for w in shadow):
            errors.append(
                f"--set {text} would change no run: every variant of {scenario.name} sets "
                f"{section}.{key} ({said}), and a variant's value wins. Run the variant you mean "
                f"on a scenario without variants (e.g. `attractor-dob run paper --set "
                f"controller.Ts=... --set {text}`) or copy the scenario file and edit its "
                f"[[variants]]")
        else:
            errors.append(f"--set {text} would change no run: every mode's [modes.<name>] table "
                          f"sets {key} ({said}); use --set modes.<name>.{key}=... instead")
    return errors, notes


def literal_notes(scenario) -> list[str]:
    """A note for each setting that ``predictor = attractor_literal`` replaces in a run although
    the scenario or ``--set`` gave it away from its default (the FMUs log the same as a
    warning): an override is said, never silent."""
    from dobcore.fmu_variables import params_from_values
    from dobcore.params import literal_overrides

    out = []
    for spec in scenario.runs():
        if spec.controller.get("predictor") != "attractor_literal":
            continue
        given = params_from_values(spec.controller).attractor
        for name, value, used in literal_overrides(given):
            out.append(f"run {spec.key}: predictor attractor_literal uses {name} = {used!r}, not the "
                       f"given {value!r} (mode attractor uses it)")
    return out


def _choose_controller(args, notes: list[str]) -> None:
    """``--controller native``: the engines get a dist folder whose controller is AttractorDOB-native.fmu
    (:func:`harness.build_native.native_dist`); the reference engine has no FMU to swap."""
    if args.controller == "python":
        return
    if args.engine == "reference":
        raise UsageError("--controller native needs an FMU engine (harness, fmpy-ssp or libcosim); the reference "
                         "engine runs no FMU")
    from .build_native import FMU_NAME, native_dist
    try:
        args.dist = str(native_dist(Path(args.dist)))
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None
    notes.append(f"controller: {FMU_NAME} (native C, no Python)")


def _shadows(scenario, variants: list, section: str, key: str) -> tuple[dict, int]:
    """Where the scenario sets ``section.key`` itself (-> its value), and how many of its
    (variant, mode) runs do not use a ``--set`` of it."""
    shadow, unused = {}, 0
    for v in variants:
        vt = {} if v is None else (v.controller if section == "controller" else v.plant)
        if key in vt:
            shadow[f"variant {v.label}"] = vt[key]
        for m in scenario.modes:
            mt = scenario.mode_overrides.get(m, {}) if section == "controller" else {}
            if key in mt:
                shadow[f"mode {m}"] = mt[key]
            unused += key in vt or key in mt
    return shadow, unused


def _say(line: str) -> None:
    print(f"note: {line}", file=sys.stderr)


def _prepare(args, notes: list[str]) -> tuple[str, object]:
    """The engine and the scenario to run, every check before any work done (ScenarioError,
    UsageError or EngineError otherwise)."""
    check_out_dir(Path(args.out))
    _choose_controller(args, notes)  # --controller native: a dist folder with the native controller
    engine = _resolve_engine(args, notes)
    sets = list(args.set or [])
    if args.master:
        sets.append(f"scenario.master={args.master}")
    sets = _engine_defaults(engine, args, sets, notes)
    if args.modes:
        sets.append("scenario.modes=[" + ", ".join(f'"{m}"' for m in args.modes) + "]")
    scenario = load_scenario(args.scenario, sets)
    errs, more = shadowed_sets(scenario, args.set)
    if errs:
        raise UsageError(errs[0])
    notes += more + literal_notes(scenario)
    from .engines import ENGINES as _ENGINES
    _ENGINES[engine].check(scenario)  # its master; noise / d_ext only where the engine can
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
    from .engines import EngineError
    notes: list[str] = []
    try:
        engine, scenario = _prepare(args, notes)
    except (ScenarioError, UsageError, EngineError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for n in notes:
        _say(n)
    out = Path(args.out)
    doc = run_scenario(scenario, out, engine=engine, dist=Path(args.dist), notes=notes)
    print(f"wrote {out / 'report.md'} and {out / 'report.html'}")
    failed = _print_results(doc)
    if failed and not args.strict:
        print("  (a run failed or diverged: see the report; --strict makes that exit 1)")
    return 1 if failed and args.strict else 0


def register(sub) -> None:
    from .cmd_build import DIST
    p = sub.add_parser("run", help="co-simulate a scenario and write metrics, figures, report",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="paper | friction | ts-sweep | path/to/scenario.toml")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a setting, e.g. --set controller.q=4 (repeatable)")
    p.add_argument("--modes", nargs="+", help="run only these modes")
    p.add_argument("--master", choices=("gauss-seidel", "jacobi", "plant-first"), help="master ordering")
    p.add_argument("--engine", choices=ENGINES, default=None,
                   help=f"default: {DEFAULT_ENGINE}, or reference (with a note) when --dist holds "
                        f"no FMUs; an engine given explicitly never falls back")
    p.add_argument("--dist", default=str(DIST), help="folder with the FMUs (default: %(default)s)")
    p.add_argument("--controller", choices=("python", "native"), default="python",
                   help="the controller FMU: AttractorDOB.fmu (python, default) or AttractorDOB-native.fmu "
                        "(native: C, no Python; the same results bit for bit)")
    p.add_argument("--strict", action="store_true", help="exit 1 when a run failed or diverged")
    p.set_defaults(func=_run)
