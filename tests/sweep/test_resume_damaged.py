"""``sweep --resume`` over a damaged results.csv while results.parquet is stale.

A sweep killed while it writes a row leaves a line cut anywhere, e.g. inside the quoted
``assignments`` field or inside the metrics columns; the Parquet file is only rewritten every
few seconds, so it lags the CSV. Resuming must keep every complete row (not run it again),
drop the cut row (never keep it as "ok" with missing metrics) and run only the points whose
rows are missing, and leave a clean results.csv behind.

The damage is done to the results.csv of a real small sweep (3 points x 2 modes, reference
engine, 6 s) on a real Dask LocalCluster.
"""
from __future__ import annotations

import csv
import io
import math
import shutil

import pandas as pd
import pytest

pytest.importorskip("distributed")

from harness.report.metrics import METRIC_KEYS  # noqa: E402
from harness.sweep import _Table, _load_existing, run_sweep  # noqa: E402
# tests/ is on sys.path (no package): the 3-point x 2-mode reference spec and the module's
# LocalCluster of 2 process workers
from test_sweep import SPEC6 as SPEC, client  # noqa: E402,F401

pytestmark = pytest.mark.dask
N_ROWS = 6


@pytest.fixture(scope="module")
def pristine(tmp_path_factory, client):
    """One complete sweep: (spec path, out folder, its results as a frame)."""
    d = tmp_path_factory.mktemp("pristine")
    spec = d / "spec.toml"
    spec.write_text(SPEC)
    out = d / "out"
    s = run_sweep(spec, out, client=client, progress=False, plots=False)
    assert s["rows"] == N_ROWS
    df = pd.read_parquet(out / "results.parquet")
    assert set(df["status"]) == {"ok"}
    return spec, out, df


def _copy(pristine, tmp_path):
    spec, out, df = pristine
    dst = tmp_path / "out"
    shutil.copytree(out, dst)
    return spec, dst, df


def _lines(path):
    """The CSV's physical lines, each with its terminator (no field holds a newline here)."""
    return path.read_bytes().decode().splitlines(keepends=True)


def _stale_parquet(out, df, n):
    """Results.parquet as written when only the first ``n`` rows had arrived."""
    df.iloc[:n].to_parquet(out / "results.parquet", index=False)


def _cut_in_assignments(line: str) -> str:
    """``line`` cut in the middle of its quoted assignments field."""
    i = line.index('"[')
    assert line.count('"') > 4
    return line[:i + 20]


def _cut_in_metrics(line: str, keep: int = 3) -> str:
    """``line`` cut after the ``keep``-th metric value (inside the metrics columns)."""
    row = next(csv.reader([line]))
    n_before = len(row) - len(METRIC_KEYS)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(row[:n_before + keep])
    nxt = row[n_before + keep]
    cut = buf.getvalue() + "," + nxt[:max(1, len(nxt) // 2)]   # and half of the next value
    assert line.startswith(cut)
    return cut


def _resume_and_check(spec, out, df, client, damaged_keys):
    """Resume; the complete rows are kept as they were, only ``damaged_keys`` run again."""
    before = {r["key"]: r for r in df.to_dict("records")}
    s = run_sweep(spec, out, client=client, progress=False, plots=False, resume=True)
    assert s["new"] == len(damaged_keys), s
    assert s["skipped"] == N_ROWS - len(damaged_keys), s
    assert s["rows"] == N_ROWS
    for name in ("results.parquet", "results.csv"):
        got = (pd.read_parquet(out / name) if name.endswith("parquet")
               else pd.read_csv(out / name))
        assert len(got) == N_ROWS and got["key"].is_unique, name
        assert set(got["key"]) == set(before), name
        assert set(got["status"]) == {"ok"}, name
        for r in got.to_dict("records"):
            old = before[r["key"]]
            if r["key"] not in damaged_keys:   # kept, not run again: the same wall time
                assert r["wall_time"] == pytest.approx(old["wall_time"], rel=1e-15), name
            for k in METRIC_KEYS:             # re-run rows: the same (deterministic) metrics
                a, b = r[k], old[k]
                if isinstance(b, float) and math.isnan(b):
                    assert math.isnan(a), (name, k)
                else:
                    assert a == pytest.approx(b, rel=1e-15), (name, k, a, b)
    # the repaired CSV parses strictly: every line a full row
    rows = list(csv.reader(io.StringIO((out / "results.csv").read_text())))
    assert all(len(r) == len(rows[0]) for r in rows) and len(rows) == N_ROWS + 1


@pytest.mark.parametrize("cut", [_cut_in_assignments, _cut_in_metrics],
                         ids=["inside-quoted-field", "inside-metrics"])
def test_tail_cut(pristine, tmp_path, client, cut):
    """The writer was killed in the last row (no line end) and the Parquet file is two rows
    old: the cut row (never kept as "ok" with NaN metrics) runs again, the rest are kept."""
    spec, out, df = _copy(pristine, tmp_path)
    lines = _lines(out / "results.csv")
    (out / "results.csv").write_text("".join(lines[:-1]) + cut(lines[-1]), newline="")
    _stale_parquet(out, df, 2)
    _resume_and_check(spec, out, df, client, {df["key"].iloc[-1]})


def test_cut_rows_inside_the_file(pristine, tmp_path, client):
    """A row cut inside its quoted field and another cut inside its metrics, each followed by
    complete rows (e.g. appended by a later run): both re-run, every complete row kept."""
    spec, out, df = _copy(pristine, tmp_path)
    lines = _lines(out / "results.csv")
    lines[3] = _cut_in_assignments(lines[3]) + "\r\n"     # data rows 2 and 4 (0-based)
    lines[5] = _cut_in_metrics(lines[5]) + "\r\n"
    (out / "results.csv").write_text("".join(lines), newline="")
    _stale_parquet(out, df, 1)
    _resume_and_check(spec, out, df, client, {df["key"].iloc[2], df["key"].iloc[4]})


def test_reader_keeps_complete_rows_and_drops_half_rows(pristine, tmp_path):
    """_load_existing alone (no Parquet file): the cut rows are gone, the others intact."""
    _, out, df = _copy(pristine, tmp_path)
    (out / "results.parquet").unlink()
    lines = _lines(out / "results.csv")
    lines[2] = _cut_in_metrics(lines[2], keep=0) + "\r\n"
    text = "".join(lines[:-1]) + _cut_in_metrics(lines[-1], keep=10)
    (out / "results.csv").write_text(text, newline="")
    rows = _load_existing(out)
    keys = [r["key"] for r in rows]
    assert keys == [k for i, k in enumerate(df["key"]) if i not in (1, N_ROWS - 1)]
    for r in rows:
        old = df[df["key"] == r["key"]].iloc[0]
        assert r["status"] == "ok" and r["point"] == old["point"]
        assert r["theta1_rms_error"] == old["theta1_rms_error"]
        assert r["samples"] == old["samples"] and r["saturated"] is False


def test_rewrite_is_atomic(pristine, tmp_path):
    """Starting a resumed table rewrites results.csv through a temporary file: a rewrite that
    fails half way leaves the old file as it was."""
    _, out, df = _copy(pristine, tmp_path)
    old = (out / "results.csv").read_bytes()

    class Boom:
        def __str__(self):
            raise RuntimeError("cannot write this value")

    rows = df.to_dict("records")
    rows[3]["error"] = Boom()
    with pytest.raises(RuntimeError, match="cannot write"):
        _Table(out, list(df.columns), rows)
    assert (out / "results.csv").read_bytes() == old
    assert not list(out.glob("*.tmp"))


def test_keys_that_look_like_numbers_stay_text(pristine, tmp_path):
    """A key is 16 hex digits: one of only decimal digits (or like 12e4...) is still a key."""
    _, out, df = _copy(pristine, tmp_path)
    (out / "results.parquet").unlink()
    text = (out / "results.csv").read_text()
    for old, new in zip(df["key"].iloc[:2], ("0123456789012345", "12e4567890123456")):
        text = text.replace(old, new)
    (out / "results.csv").write_text(text, newline="")
    keys = [r["key"] for r in _load_existing(out)]
    assert keys[:2] == ["0123456789012345", "12e4567890123456"] and len(keys) == N_ROWS
