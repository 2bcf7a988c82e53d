"""``attractor-dob check`` and ``attractor-dob reference``: a result of any tool against the
reference results (:mod:`harness.crosscheck`), and their regeneration."""
from __future__ import annotations

from pathlib import Path

__all__ = ["register"]


def _mapping(items) -> dict:
    out = {}
    for item in items or ():
        name, sep, col = item.partition("=")
        if not sep or not name or not col:
            raise ValueError(f"--map {item!r}: expected SIGNAL=COLUMN")
        out[name] = col
    return out


def _window(args):
    if args.from_time is None and args.to_time is None:
        return None
    lo = float("-inf") if args.from_time is None else args.from_time
    return lo, float("inf") if args.to_time is None else args.to_time


def _run_check(args) -> int:
    from harness.crosscheck.check import check_result
    from harness.crosscheck.table import TableError
    try:
        report = check_result(args.result, args.model, args.reference or _default_dir(),
                              rel_tol=args.rel_tol, abs_tol=args.abs_tol, mapping=_mapping(args.map),
                              window=_window(args), signals=args.signal)
    except (TableError, ValueError) as exc:
        print(f"attractor-dob check: {exc}")
        return 2
    print("\n".join(report.lines()))
    return 0 if report.passed else 1


def _default_dir() -> Path:
    from harness.crosscheck import REFERENCE_DIR
    return REFERENCE_DIR


def _run_reference(args) -> int:
    from importlib.metadata import version

    from harness.crosscheck.generate import export_tree, write_references
    from harness.resources import DIST
    dist = Path(args.dist) if args.dist else DIST
    missing = [n for n in ("ClosedLoop.ssp", "DoublePendulum.fmu", "AttractorDOB.fmu") if not (dist / n).is_file()]
    if missing:
        print(f"attractor-dob reference: {dist} lacks {', '.join(missing)}: run attractor-dob build first")
        return 2
    for folder in write_references(dist, names=args.model or None):
        print(f"wrote {folder}")
    if args.out:
        for folder in export_tree(Path(args.out), dist, version("attractor-dob")):
            print(f"exported {folder}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("check", help="compare a result CSV of any tool with a reference result",
                       description="Compare RESULT.csv (a time column, then signals; columns named "
                       "SIGNAL or INSTANCE.SIGNAL) with the reference of a model; exit 1 when a "
                       "signal leaves the tolerance band, 2 when the input is unusable.")
    p.add_argument("result", help="the result CSV")
    p.add_argument("--model", required=True, help="ClosedLoop, DoublePendulum or AttractorDOB")
    p.add_argument("--reference", help="the folder holding the model folders (default: the ones shipped)")
    p.add_argument("--rel-tol", type=float, help="band half-width as a fraction of each signal's range")
    p.add_argument("--abs-tol", type=float, help="band half-width added in signal units")
    p.add_argument("--from", dest="from_time", type=float, metavar="T",
                   help="compare from this time on (s), e.g. for a tool that writes no row at the start")
    p.add_argument("--to", dest="to_time", type=float, metavar="T", help="compare up to this time (s)")
    p.add_argument("--signal", action="append", help="compare only this signal (repeatable)")
    p.add_argument("--map", action="append", metavar="SIGNAL=COLUMN", help="which result column holds a signal")
    p.set_defaults(func=_run_check)
    r = sub.add_parser("reference", help="regenerate the reference results from the built FMUs",
                       description="Rewrite the shipped reference folders from dist/ (and with --out, "
                       "export them with their FMUs in the FMI cross-check tree).")
    r.add_argument("--dist", help="the folder with the built FMUs (default: dist/)")
    r.add_argument("--model", action="append", help="only this model (repeatable)")
    r.add_argument("--out", help="also export the cross-check tree under this folder")
    r.set_defaults(func=_run_reference)
