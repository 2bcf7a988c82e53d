"""Cross-check CSV files: a header row, a time column first, one column per signal.

The format of the FMI cross-check rules: comma-separated, the first column the time in s (named
``time`` or ``Time``), the other columns named after the variables, numbers in plain decimal or
exponent notation. A discontinuity of an input is two rows with the same time (the value before,
then the value after). Results of other tools often name a variable with its instance in front
(``plant.theta1``): :func:`pick_column` finds those too.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Table", "TableError", "read_table", "write_table", "pick_column"]


class TableError(ValueError):
    """A CSV that is not a usable result or reference; the message names the file and the problem."""


@dataclass(frozen=True)
class Table:
    """``time`` (s, non-decreasing) and ``columns[name]``: arrays of the same length."""

    time: np.ndarray
    columns: dict

    @property
    def names(self) -> list[str]:
        return list(self.columns)


def _floats(row: list[str], path, line: int) -> list[float]:
    try:
        return [float(x) for x in row]
    except ValueError as exc:
        raise TableError(f"{path}: line {line}: {exc} (every cell must be a number)") from None


def read_table(path) -> Table:
    """Read a cross-check CSV; a file that is empty, ragged, not numeric or whose time goes
    backwards is a :class:`TableError` naming the line."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise TableError(f"{path}: cannot read: {exc.strerror or exc}") from None
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        raise TableError(f"{path}: needs a header row and at least one data row")
    header = [h.strip().strip('"') for h in rows[0]]
    values = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise TableError(f"{path}: line {i} has {len(row)} cells, the header {len(header)}")
        values.append(_floats(row, path, i))
    data = np.array(values, dtype=float)
    t = data[:, 0]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise TableError(f"{path}: the time column ({header[0]!r}) must be finite and non-decreasing")
    return Table(time=t, columns={h: data[:, j] for j, h in enumerate(header[1:], start=1)})


def write_table(path, time, columns: dict) -> Path:
    """Write ``time`` and ``columns`` (name -> array) as a cross-check CSV, full precision."""
    path = Path(path)
    names = list(columns)
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["time", *names])
        for i, t in enumerate(time):
            w.writerow([repr(float(t))] + [repr(float(columns[n][i])) for n in names])
    return path


def pick_column(table: Table, name: str, mapping: dict | None = None) -> str:
    """The column of ``table`` holding signal ``name``: ``mapping[name]`` when given, else the
    column named ``name``, else the one column named ``<anything>.name``. None, or several, is
    a :class:`TableError` naming the candidates."""
    if mapping and name in mapping:
        if mapping[name] not in table.columns:
            raise TableError(f"--map {name}={mapping[name]}: no such column (columns: "
                             f"{', '.join(table.names)})")
        return mapping[name]
    if name in table.columns:
        return name
    tails = [c for c in table.names if c.rsplit(".", 1)[-1] == name]
    if len(tails) == 1:
        return tails[0]
    if tails:
        raise TableError(f"signal {name}: several columns could hold it ({', '.join(tails)}); "
                         f"say which with --map {name}=COLUMN")
    raise TableError(f"signal {name}: no column named {name} or *.{name} (columns: "
                     f"{', '.join(table.names) or 'none'})")
