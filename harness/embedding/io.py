"""What ``attractor-dob embed`` reads and writes: a series from a CSV file, the least length the
analysis accepts, recommendation.json and recommendation.toml (a scenario file) and the figures
(:mod:`harness.embedding.plots`)."""
from __future__ import annotations

import csv
import inspect
import json
import math
from pathlib import Path

import numpy as np

from dobcore.errors import ParameterError
from harness.embedding.plots import (plot_attractor, plot_delay, plot_dimension, plot_validation,
                                     save_figure)

__all__ = ["TIME_COLUMNS", "load_series", "min_samples", "scenario_toml", "write_outputs"]

TIME_COLUMNS = ("time", "t")


def load_series(path: Path, column: str, ts: float | None = None) -> tuple[np.ndarray, float]:
    """The column ``column`` of the CSV file ``path`` and the sample time in s.

    Raises :class:`ParameterError` naming the problem: a missing file or column (listing the
    columns there are), an empty or non-numeric cell, NaN, no sample time, a time column that
    is not uniformly sampled.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError("FILE.csv", str(path), "an existing CSV file")
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        rows = [(reader.line_num, r) for r in reader
                if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ParameterError("FILE.csv", str(path), "a CSV file with a header row and data")
    header = [h.strip() for h in rows[0][1]]
    if column not in header:
        raise ParameterError("--column", column,
                             "one of the columns of " + path.name + ": " + ", ".join(header))
    data = rows[1:]
    x = _numeric_column(data, header.index(column), column, path.name)
    if ts is None:
        ts = _ts_from_time_column(data, header, path.name)
    if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
        raise ParameterError("--ts", ts, "a sample time in seconds > 0")
    return x, float(ts)


def _numeric_column(data: list[tuple[int, list[str]]], j: int, name: str,
                    fname: str) -> np.ndarray:
    """Column ``j`` of (line number, cells) rows as floats; errors give the file line."""
    out = np.empty(len(data))
    for i, (line, row) in enumerate(data):
        cell = row[j].strip() if j < len(row) else ""
        if cell == "":
            raise ParameterError(f"column {name}", f"an empty cell on line {line}",
                                 "a number in every row", fname)
        try:
            out[i] = float(cell)
        except ValueError:
            raise ParameterError(f"column {name}", f"{cell!r} on line {line}",
                                 "numbers only", fname) from None
        if not math.isfinite(out[i]):
            raise ParameterError(f"column {name}", f"{cell} on line {line}",
                                 "finite numbers only (no NaN or inf)", fname)
    return out


def _ts_from_time_column(data, header, fname) -> float:
    lower = [h.lower() for h in header]
    for name in TIME_COLUMNS:
        if name in lower:
            col = header[lower.index(name)]
            t = _numeric_column(data, lower.index(name), col, fname)
            dt = np.diff(t)
            if dt.size == 0 or np.any(dt <= 0):
                raise ParameterError(f"column {col}", "times that do not increase",
                                     "strictly increasing times", "or give --ts")
            ts = float(np.median(dt))
            if np.max(np.abs(dt - ts)) > 1e-6 * ts + 1e-12:
                raise ParameterError(f"column {col}",
                                     f"steps from {dt.min():.6g} to {dt.max():.6g} s",
                                     "a uniformly sampled time column", "or give --ts")
            return float(round(ts, 12))
    raise ParameterError("--ts", None, "a sample time in seconds",
                         f"{fname} has no time column ({' or '.join(TIME_COLUMNS)})")


def _default(fn, name):
    return inspect.signature(fn).parameters[name].default


def min_samples(max_dim: int = 8, theiler: int = 10, validate: bool = True,
                max_lag: int | None = None) -> int:
    """The fewest samples :func:`harness.embedding.recommend` can accept, at its defaults and
    the smallest delay (one sample): the mutual information needs ``max_lag + 32`` samples
    (``max_lag`` defaults to n / 10, at least 2), Cao's method ``(max_dim + 3) lag + 32``,
    and the validation, for q up to 2 (the least it tries) and a Theiler window of
    ``theiler`` samples, a warm-up of ``theiler + 3 + max(N)`` samples and 20 scored
    predictions. A longer delay or a higher dimension found in the data needs more."""
    from harness.embedding import recommend, validate_predictor
    need = max(35 if max_lag is None else max_lag + 32, (max(1, max_dim) + 3) + 32)
    if validate:
        warm = _default(recommend, "warmup")
        blocks = _default(validate_predictor, "n_blocks")
        most_N = max(_default(recommend, "Ns"))
        first = (2 - 1) * 1 + theiler + 2
        n = need
        while int(round(warm * n)) < first + most_N or n - int(round(warm * n)) < 4 * blocks:
            n += 1
        need = n
    return need


def scenario_toml(rec, source: str = "", command: str | None = None) -> str:
    """recommendation.toml: a scenario file :func:`harness.scenario.scenarios.load_scenario` accepts.
    The paper's closed loop (every setting not given is the controller's and the plant's
    default, the paper's) at the data's sample time ``rec.Ts``, modes ``estimate`` and
    ``attractor``; the ``[controller]`` table holds Ts, the recommended ``predictor``
    (``"estimate"`` when the predictor does not beat persistence as it runs,
    :attr:`harness.embedding_selection.Recommendation.helps`; the mode ``attractor`` still runs
    the chosen embedding, for comparison) and every predictor setting chosen (AttractorParams'
    fields, which are controller parameters of the same names)."""
    import dataclasses
    from harness.embedding.recommend import toml_value
    lines = ["# attractor-dob embed: the embedding chosen by harness.embedding"
             + (f" from {source}" if source else "") + f" (Ts = {rec.Ts:g} s).",
             *[f"# {n}" for n in rec.notes],
             "#",
             "# A scenario file: the paper's closed loop (every setting not given here is the",
             "# controller's and the plant's default, the paper's) at the data's sample time,",
             "# comparing the DOB estimate alone with the attractor predictor at this embedding.",
             "# Run it with",
             f"#   {command or 'attractor-dob run recommendation.toml --out run'}",
             "# or copy the [controller] keys into a scenario of your own (or give them as",
             "# --set controller.KEY=VALUE).",
             *_verdict_lines(rec),
             "[scenario]",
             'name = "embed-recommendation"',
             'modes = ["estimate", "attractor"]',
             "",
             "[controller]",
             f"Ts = {toml_value(float(rec.Ts))}",
             f"predictor = {toml_value(rec.predictor)}"]
    for f in dataclasses.fields(rec.params):
        lines.append(f"{f.name} = {toml_value(getattr(rec.params, f.name))}")
    return "\n".join(lines) + "\n"


def _verdict_lines(rec) -> list[str]:
    """The file's comment on whether the predictor helps (as it runs against persistence)."""
    if rec.helps:
        return []
    return ["#",
            "# RECOMMENDATION: the DOB estimate (predictor = \"estimate\"). As it runs, the",
            f"# predictor's one-step NRMSE {rec.nrmse:.3g} is not below persistence's "
            f"{rec.persistence:.3g}:",
            "# prediction does not help on this series. The settings below are the embedding",
            "# that was tried; the mode attractor runs it for comparison."]


def write_outputs(rec, x: np.ndarray, out: Path, source: str = "") -> list[Path]:
    """Write the four figures, recommendation.json and recommendation.toml into ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    title = f" ({source})" if source else ""

    paths.append(save_figure(plot_delay(rec, title, plt), out / "mutual_information.png", plt))
    paths.append(save_figure(plot_dimension(rec, title, plt), out / "dimension.png", plt))
    paths.append(save_figure(plot_validation(rec, title, plt), out / "validation.png", plt))
    paths.append(save_figure(plot_attractor(rec, x, title, plt), out / "attractor.png", plt))

    p = out / "recommendation.json"
    doc = rec.to_dict()
    doc["source"] = source
    p.write_text(json.dumps(doc, indent=2) + "\n")
    paths.append(p)
    p = out / "recommendation.toml"
    p.write_text(scenario_toml(rec, source, f"attractor-dob run {p} --out {out / 'run'}"))
    paths.append(p)
    return paths
