"""The files of a run folder: the per-sample CSV (:func:`write_csv`) and what an earlier run wrote
there (:func:`previous_outputs`)."""
from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from harness.report.summary import FIGURE_STEMS, _label, _suffix


_SAFE_NAME = re.compile(r"[^/\\]+")


def previous_outputs(out: Path) -> list[Path]:
    """The files the previous run wrote into ``out``: those its metrics.json lists under
    ``files``; for a metrics.json of an older version (no ``files``), the CSVs of the runs it
    names and every figure name a run writes, with the reports. Only plain file names inside
    ``out`` are returned."""
    out = Path(out)
    try:
        doc = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(doc, dict):
        return []
    names = doc.get("files")
    if not isinstance(names, list):
        names = _older_outputs(doc)
    safe = [n for n in names if isinstance(n, str) and _SAFE_NAME.fullmatch(n)
            and n not in (".", "..")]
    return [out / n for n in safe if (out / n).is_file() or (out / n).is_symlink()]


def _older_outputs(doc: dict) -> list[str]:
    """What a run of an older version (its metrics.json has no ``files``) wrote: the CSVs of
    the runs it names, every figure name a run writes, the reports."""
    keys = list(doc.get("modes") or {}) if isinstance(doc.get("modes"), dict) else []
    labels = {_label(k) for k in keys} | {""}
    names = [f"{k.replace('/', '_')}.csv" for k in keys]
    names += [f"{stem}{_suffix(lb)}.png" for lb in labels for stem in FIGURE_STEMS]
    return names + ["report.md", "report.html", "metrics.json"]


def write_csv(data: dict, path: Path) -> Path:
    """The per-sample record as CSV, time first (as fmpy writes results)."""
    names = ["time"] + [k for k in data if k != "time"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        cols = [np.asarray(data[k]) for k in names]
        for row in zip(*cols):
            w.writerow([repr(float(v)) for v in row])
    return Path(path)
