"""A result of any tool against a model's reference folder (what ``attractor-dob check`` runs)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from harness.crosscheck import REFERENCE_DIR
from harness.crosscheck.models import model_named
from harness.crosscheck.table import TableError, pick_column, read_table
from harness.crosscheck.tube import Deviation, Tolerance, compare_signal

__all__ = ["CheckReport", "check_result"]


@dataclass(frozen=True)
class CheckReport:
    """Which column of the result was compared with each reference signal, and the signals
    that left their band (empty when the result passes)."""

    model: str
    columns: dict
    deviations: tuple[Deviation, ...]

    @property
    def passed(self) -> bool:
        return not self.deviations

    def lines(self) -> list[str]:
        out = [f"{self.model}: {len(self.columns)} signals compared"]
        bad = {d.signal: d for d in self.deviations}
        for name, col in self.columns.items():
            shown = name if col == name else f"{name} (column {col})"
            out.append(f"  FAIL {bad[name].describe().replace(name, shown, 1)}" if name in bad
                       else f"  ok   {shown}")
        out.append("result leaves the reference band" if bad else "result within the reference band")
        return out


def _spec(folder: Path, model: str) -> dict:
    path = folder / f"{model}_ref.json"
    if not path.is_file():
        raise TableError(f"{folder}: no {path.name}: not a reference folder (regenerate with "
                         "attractor-dob reference)")
    return json.loads(path.read_text())


def _window_mask(t, window):
    """The reference points to compare: all, or those in ``window = (from, to)`` (s); the band
    still uses every reference point, so a point at the window's edge keeps its time tolerance."""
    if window is None:
        return None
    lo, hi = window
    if not lo <= hi:
        raise ValueError(f"window from {lo!r} s to {hi!r} s: 'from' must not be after 'to'")
    keep = (t >= lo) & (t <= hi)
    if not keep.any():
        raise ValueError(f"window {lo!r}..{hi!r} s holds no reference point (the reference spans "
                         f"{t[0]!r}..{t[-1]!r} s)")
    return keep


def check_result(result_path, model: str, reference_dir=REFERENCE_DIR, *, rel_tol: float | None = None,
                 abs_tol: float | None = None, mapping: dict | None = None,
                 window: tuple[float, float] | None = None, signals=None) -> CheckReport:
    """Compare the CSV ``result_path`` with the reference of ``model`` (see
    :mod:`harness.crosscheck.tube`); ``rel_tol`` / ``abs_tol`` replace the reference's own;
    ``window = (from, to)`` (s) compares only the reference's points in it (for a tool that
    writes no row at the start time, say); ``signals`` compares only these of the model's."""
    model_named(model)
    folder = Path(reference_dir) / model
    spec = _spec(folder, model)
    ref = read_table(folder / f"{model}_ref.csv")
    where = _window_mask(ref.time, window)
    res = read_table(result_path)
    rel = spec["rel_tol"] if rel_tol is None else rel_tol
    ab = spec["abs_tol"] if abs_tol is None else abs_tol
    tols = {n: Tolerance(rel, ab) for n in spec["continuous"]}
    tols.update({n: Tolerance(rel, ab, spec["sample_time"]) for n in spec["sampled"]})
    if signals:
        unknown = [n for n in signals if n not in tols]
        if unknown:
            raise ValueError(f"signal {', '.join(unknown)}: not in the {model} reference (its signals: "
                             f"{', '.join(tols)})")
        tols = {n: tols[n] for n in signals}
    columns, devs = {}, []
    for name, tol in tols.items():
        columns[name] = col = pick_column(res, name, mapping)
        dev = compare_signal(name, ref.time, ref.columns[name], res.time, res.columns[col], tol,
                             where=where)
        if dev is not None:
            devs.append(dev)
    return CheckReport(model=model, columns=columns, deviations=tuple(devs))
