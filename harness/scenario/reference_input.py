"""References from the scenario: a sum of sines or a CSV file per axis, written to the
controller's ``theta1_ref`` / ``theta2_ref`` inputs (``ref_source = "input"``).

A scenario's ``[reference]`` table gives each axis its reference::

    [reference.axis1]
    amps = [0.25, 0.1]                  # rad
    freqs = [0.5, 1.3228756555322954]   # Hz
    phases = [0.0, 0.0]                 # rad (optional, default 0)

    [reference.axis2]
    file = "ref2.csv"                   # CSV t [s], r [rad]; linearly interpolated

An axis that is not given gets 0. A sum of sines is ``r(t) * sum_i A_i sin(2 pi f_i t +
phi_i)`` with the controller's own ramp-in ``r`` over ``ref_ramp`` s (``3 s^2 - 2 s^3``,
:class:`dobcore.control_law.SineReference`), so the learning window of the metrics starts where
the reference is whole; a file is used as it is and must cover the run. Every engine that can
feed inputs (``harness``, ``reference``) writes the reference's value at each communication
point to theta*_ref; the controller forms the reference's rate by backward difference
(``ref_source = "input"``, which a run with a ``[reference]`` gets unless it says otherwise; an
explicit ``ref_source = "internal"`` is refused). The controller's ``ref1`` / ``ref2`` outputs
echo the reference, so the metrics (theta1 error = ref1 - theta1) are against it.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ScenarioReferenceError", "AxisReference", "ScenarioReference", "check_reference_table",
           "reference_of", "REFERENCE_INPUTS"]

#: the controller inputs a scenario reference is written to
REFERENCE_INPUTS = ("theta1_ref", "theta2_ref")
_SINE_KEYS = ("amps", "freqs", "phases")


class ScenarioReferenceError(ValueError):
    """A ``[reference]`` setting or file is wrong; the message names the key or line."""


@dataclass(frozen=True, eq=False)
class AxisReference:
    """One axis: a sum of sines (``amps`` rad, ``freqs`` Hz, ``phases`` rad, ramped in over
    ``ramp`` s) or samples ``t`` [s], ``r`` [rad] read linearly interpolated."""

    amps: tuple = ()
    freqs: tuple = ()
    phases: tuple = ()
    ramp: float = 0.0
    t: np.ndarray | None = None
    r: np.ndarray | None = None
    source: str = ""

    def at(self, times) -> np.ndarray:
        """The reference [rad] at ``times`` [s]."""
        times = np.asarray(times, dtype=float)
        if self.t is not None:
            if times.size and (times.min() < self.t[0] or times.max() > self.t[-1]):
                raise ScenarioReferenceError(f"reference {self.source}: covers [{self.t[0]:g}, "
                                      f"{self.t[-1]:g}] s, asked for [{times.min():g}, "
                                      f"{times.max():g}] s")
            return np.interp(times, self.t, self.r)
        out = np.zeros(times.size)
        for a, f, p in zip(self.amps, self.freqs, self.phases):
            out += a * np.sin(2.0 * math.pi * f * times + p)
        if self.ramp > 0:
            s = np.clip(times / self.ramp, 0.0, 1.0)
            out *= 3 * s * s - 2 * s ** 3
        return out


@dataclass(frozen=True, eq=False)
class ScenarioReference:
    """Both axes' references."""

    axes: tuple

    def at(self, times) -> np.ndarray:
        """Shape (len(times), 2): theta1_ref, theta2_ref [rad] at ``times`` [s]."""
        return np.column_stack([ax.at(times) for ax in self.axes])


def _numbers(where: str, v) -> tuple:
    if not isinstance(v, list) or not v or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in v):
        raise ScenarioReferenceError(f"{where} = {v!r}: a non-empty list of finite numbers")
    return tuple(float(x) for x in v)


def _check_axis(where: str, table) -> dict:
    if not isinstance(table, dict):
        raise ScenarioReferenceError(f"{where} = {table!r}: expected a table")
    unknown = set(table) - set(_SINE_KEYS) - {"file"}
    if unknown:
        raise ScenarioReferenceError(f"{where}.{sorted(unknown)[0]}: unknown key (known: amps, "
                                     f"freqs, phases, file)")
    if "file" in table:
        if set(table) != {"file"} or not isinstance(table["file"], str):
            raise ScenarioReferenceError(f"{where}: a file reference is file = \"path.csv\" "
                                         f"alone (no amps, freqs, phases)")
        return dict(table)
    return _check_sines(where, table)


def _check_sines(where: str, table: dict) -> dict:
    """A sum of sines' amps, freqs (>= 0) and optional phases, one value per sine."""
    if "amps" not in table or "freqs" not in table:
        raise ScenarioReferenceError(f"{where}: give amps (rad) and freqs (Hz), or file")
    out = {k: _numbers(f"{where}.{k}", table[k]) for k in _SINE_KEYS if k in table}
    n = len(out["amps"])
    for k in ("freqs", "phases"):
        if k in out and len(out[k]) != n:
            raise ScenarioReferenceError(f"{where}.{k} has {len(out[k])} values, amps {n}: one "
                                         f"per sine")
    if any(f < 0 for f in out["freqs"]):
        raise ScenarioReferenceError(f"{where}.freqs = {list(out['freqs'])!r}: frequencies are "
                                     f">= 0 Hz")
    return {k: list(v) for k, v in out.items()}


def check_reference_table(table: dict, where: str = "reference") -> dict:
    """The ``[reference]`` table checked (axis1 / axis2 tables of amps, freqs, phases or a
    file), as plain data; a file is read by :func:`reference_of`."""
    unknown = set(table) - {"axis1", "axis2"}
    if unknown:
        raise ScenarioReferenceError(f"{where}.{sorted(unknown)[0]}: unknown key (known: axis1, axis2)")
    return {k: _check_axis(f"{where}.{k}", v) for k, v in table.items()}


def _read_file(path: str, where: str) -> AxisReference:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioReferenceError(f"{where}.file = {path!r}: {exc.strerror or exc}") from None
    rows = [r for r in (_file_row(fields, lineno, path, where) for lineno, fields in
                        enumerate(csv.reader(text.splitlines()), start=1)) if r is not None]
    if rows and rows[0] == "header":
        rows = rows[1:]
    if "header" in rows:
        raise ScenarioReferenceError(f"{where}.file {path}: a header (t, r) only as the first row")
    a = np.array(rows, dtype=float).reshape(-1, 2)
    if len(a) < 2 or np.any(np.diff(a[:, 0]) <= 0):
        raise ScenarioReferenceError(f"{where}.file {path}: at least two samples with t "
                                     f"strictly increasing are needed")
    return AxisReference(t=a[:, 0], r=a[:, 1], source=f"file {path}")


def _file_row(fields, lineno: int, path: str, where: str):
    """One CSV row: None (blank or comment), "header" (t, r) or (t, r) as numbers."""
    fields = [f.strip() for f in fields]
    if not fields or not "".join(fields) or fields[0].startswith("#"):
        return None
    if [f.lower() for f in fields] == ["t", "r"]:
        return "header"
    try:
        t, r = (float(f) for f in fields)
    except ValueError:
        raise ScenarioReferenceError(f"{where}.file {path}, line {lineno}: {fields!r}: expected "
                                     f"two numbers t, r") from None
    if not (math.isfinite(t) and math.isfinite(r)):
        raise ScenarioReferenceError(f"{where}.file {path}, line {lineno}: not finite")
    return (t, r)


def reference_of(scenario, ramp: float = 0.0) -> ScenarioReference | None:
    """The scenario's (or a RunSpec's) reference with sines ramped in over ``ramp`` s, or None
    without a ``[reference]`` table; a file is read and checked to cover [0, t_end]."""
    table = getattr(scenario, "reference", None) or {}
    if not table:
        return None
    axes = []
    for name in ("axis1", "axis2"):
        ax = table.get(name)
        if ax is None:
            axes.append(AxisReference())
        elif "file" in ax:
            ref = _read_file(ax["file"], f"reference.{name}")
            if ref.t[0] > 0 or ref.t[-1] < scenario.t_end:
                raise ScenarioReferenceError(f"reference.{name}.file {ax['file']}: covers "
                                      f"[{ref.t[0]:g}, {ref.t[-1]:g}] s, the run needs "
                                      f"[0, {scenario.t_end:g}] s")
            axes.append(ref)
        else:
            n = len(ax["amps"])
            axes.append(AxisReference(tuple(ax["amps"]), tuple(ax["freqs"]),
                                      tuple(ax.get("phases", [0.0] * n)), float(ramp),
                                      source="sines"))
    return ScenarioReference(tuple(axes))
