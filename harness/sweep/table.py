"""The results table of a sweep: results.csv (a line per row as it arrives) and results.parquet
(rewritten every few seconds and at the end, atomically), and what ``--resume`` reads back.

``--resume`` keeps the rows of results.parquet and the complete rows of results.csv (the CSV is
read row by row; a row cut by a killed writer, e.g. inside a quoted field or the metrics, is
dropped and its point runs again), then rewrites results.csv from those rows through a
temporary file before appending: see :func:`read_results_csv` and :class:`ResultsTable`.
"""
from __future__ import annotations

import csv
import io
import json
import os
import re
import time
from pathlib import Path

import numpy as np

from harness.report.metrics import METRIC_KEYS
from .spec import STATUSES

__all__ = ["ResultsTable", "read_results_csv", "load_existing", "valid_csv_row"]

#: a row of results.csv starts a line with its 16-hex-digit key and a comma
_ROW_START = re.compile(r"(?<=\n)(?=[0-9a-f]{16},)")
_KEY = re.compile(r"[0-9a-f]{16}")
_BOOL_METRICS = ("saturated", "diverged")
#: text columns of the results (read as text even when a value looks like a number)
_TEXT_COLUMNS = ("key", "mode", "status", "error", "worker", "controller_guid", "plant_guid",
                 "assignments", "auto_embedding", "predictor_baseline")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _valid_head(rec: dict) -> bool:
    """A 16-hex key, a known status, a whole point number, a JSON list of assignments, a
    mode and a numeric wall time."""
    if not _KEY.fullmatch(rec.get("key", "")) or rec.get("status") not in STATUSES:
        return False
    try:
        if not float(rec.get("point", "")).is_integer():
            return False
        if not isinstance(json.loads(rec.get("assignments", "")), list):
            return False
    except ValueError:   # json.JSONDecodeError is a ValueError
        return False
    return bool(rec.get("mode")) and _is_number(rec.get("wall_time", ""))


def _valid_metric(key: str, v: str | None, ok: bool) -> bool:
    """A metric field as the writer writes it: an ``ok`` row has every metric, each a number
    (``True``/``False`` for the boolean ones); another row may leave them empty or ``nan``."""
    if v is None:
        return not ok
    if key in _BOOL_METRICS:
        return v in (("True", "False") if ok else ("True", "False", "", "nan"))
    return _is_number(v) or (v == "" and not ok)


def valid_csv_row(rec: dict) -> bool:
    """Whether a results.csv record (header -> text) is a complete row as the writer wrote it
    (:func:`_valid_head`, :func:`_valid_metric`; an ``ok`` row has ``diverged`` False)."""
    if not _valid_head(rec):
        return False
    ok = rec["status"] == "ok"
    if not all(_valid_metric(k, rec.get(k), ok) for k in METRIC_KEYS):
        return False
    return not ok or rec["diverged"] == "False"


def _header(head: str) -> list[str] | None:
    try:
        header = next(csv.reader([head], strict=True))
    except (csv.Error, StopIteration):
        return None
    if "key" not in header or "status" not in header or len(set(header)) != len(header):
        return None
    return header


def _record(piece: str, header: list[str]) -> dict | None:
    """The record of one piece of the CSV's body, or None unless it is exactly one complete
    row (ends with a line end, the header's number of fields, :func:`valid_csv_row`)."""
    if not piece.endswith("\n"):
        return None     # unterminated: the writer was killed in this row
    try:
        piece.encode("utf-8")    # bytes that were not UTF-8 (surrogate escapes) fail
        recs = list(csv.reader(io.StringIO(piece, newline=""), strict=True))
    except (UnicodeEncodeError, csv.Error):
        return None     # e.g. a quoted field cut and never closed
    if len(recs) != 1 or len(recs[0]) != len(header):
        return None
    rec = dict(zip(header, recs[0]))
    return rec if valid_csv_row(rec) else None


def read_results_csv(path: Path, notes: list | None = None) -> list[dict]:
    """The complete rows of a results.csv, as text (header -> value), in file order.

    The text is split where a line starts with a 16-hex key and a comma (the first column);
    each piece must be exactly one complete record (:func:`_record`). Anything else -- a row
    cut inside a quoted field or inside the metrics, the unterminated tail of a killed
    writer, undecodable bytes -- is dropped, and the rows after it are still read. A damaged
    header gives no rows; a file that cannot be read gives none and a line in ``notes``."""
    try:
        text = Path(path).read_bytes().decode("utf-8", errors="surrogateescape")
    except OSError as exc:
        if notes is not None:
            notes.append(f"{path} cannot be read ({type(exc).__name__}: {exc}); none of its "
                         f"rows are kept")
        return []
    head, sep, body = text.partition("\n")
    header = _header(head + sep) if sep else None
    if header is None:
        return []
    recs = (_record(piece, header) for piece in _ROW_START.split(body))
    return [r for r in recs if r is not None]


def _read_parquet(path: Path, notes: list | None):
    """The frame of results.parquet, or None (with a note) when it cannot be read."""
    import pandas as pd
    from pyarrow import ArrowException
    try:
        return pd.read_parquet(path)
    except (OSError, ValueError, ArrowException) as exc:
        if notes is not None:
            notes.append(f"{path} cannot be read ({type(exc).__name__}: {exc}); its rows are "
                         f"taken from results.csv where complete")
        return None


def _csv_frame(recs: list[dict]):
    """The records typed as pandas reads a clean file (numbers, booleans, nan)."""
    import pandas as pd
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(recs[0]))
    w.writeheader()
    w.writerows(recs)
    buf.seek(0)
    return pd.read_csv(buf, keep_default_na=False, na_values=["nan", "NaN", ""],
                       dtype={c: str for c in _TEXT_COLUMNS})


def load_existing(out: Path, notes: list | None = None) -> list[dict]:
    """The rows a resumed sweep keeps: those of results.parquet (written atomically, but
    possibly older than the CSV) and the complete rows of results.csv
    (:func:`read_results_csv`), the first of each key. A Parquet file that cannot be read
    adds a line to ``notes``."""
    import pandas as pd
    out = Path(out)
    frames = []
    pq, path = out / "results.parquet", out / "results.csv"
    if pq.is_file():
        frame = _read_parquet(pq, notes)
        if frame is not None:
            frames.append(frame)
    recs = read_results_csv(path, notes) if path.is_file() else []
    if recs:
        frames.append(_csv_frame(recs))
    if not frames:
        return []
    df = pd.concat(frames, ignore_index=True)
    if "key" not in df or "status" not in df:
        return []
    df = df[df["key"].astype(str).str.fullmatch(_KEY.pattern)]
    df = df[df["status"].isin(STATUSES)]
    if any(k not in df for k in METRIC_KEYS):  # an ok row needs every metric
        df = df[df["status"] != "ok"]
    df = df.drop_duplicates("key", keep="first")
    return [{k: _plain(v) for k, v in r.items()} for r in df.to_dict("records")]


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


class ResultsTable:
    """Rows as they arrive: the CSV is first rewritten with the kept rows (atomically), then
    gets a line per row at once; the Parquet file is rewritten at most every ``every``
    seconds and at the end (atomically)."""

    def __init__(self, out: Path, columns: list[str], rows: list[dict], every: float = 2.0):
        self.out, self.columns, self.rows, self.every = Path(out), columns, list(rows), every
        self._last = 0.0
        self.csv = self.out / "results.csv"
        self._rewrite_csv()
        self._fh = open(self.csv, "a", newline="")
        self._w = csv.DictWriter(self._fh, fieldnames=columns, extrasaction="ignore")
        self.write_parquet()

    def _rewrite_csv(self) -> None:
        """The kept rows go to a new file that replaces the old one only when complete: a
        damaged tail (a row cut by a killed writer) is gone before anything is appended, and
        a rewrite that fails half way leaves the old file as it was."""
        tmp = self.out / "results.csv.tmp"
        try:
            with open(tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
                w.writeheader()
                for r in self.rows:
                    w.writerow(r)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.csv)
        except BaseException:   # whatever stopped the rewrite: no temporary file stays; re-raised
            tmp.unlink(missing_ok=True)
            raise

    def add(self, row: dict) -> None:
        self.rows.append(row)
        self._w.writerow(row)
        self._fh.flush()
        if time.monotonic() - self._last > self.every:
            self.write_parquet()

    def frame(self):
        import pandas as pd
        df = pd.DataFrame(self.rows)
        for c in self.columns:
            if c not in df:
                df[c] = None
        return df[self.columns + [c for c in df.columns if c not in self.columns]]

    def write_parquet(self) -> None:
        tmp = self.out / "results.parquet.tmp"
        df = self.frame()
        for c in df.columns:   # mixed-type object columns (settings) as text
            if df[c].dtype == object and c not in _TEXT_COLUMNS:
                kinds = {type(v) for v in df[c] if v is not None}
                if len(kinds) > 1:
                    df[c] = df[c].map(lambda v: None if v is None else str(v))
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.out / "results.parquet")
        self._last = time.monotonic()

    def close(self) -> None:
        self._fh.close()
        self.write_parquet()
