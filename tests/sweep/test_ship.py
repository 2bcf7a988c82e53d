"""Shipping a sweep's files by content (harness/sweep/ship.py), without Dask: the plugin's setup
stores the bundle into a cache folder, each task is localized against it, and the rows equal
those of the same tasks run from the client's files. The points are run from copies in a
folder that is then deleted, so nothing but the cache can serve them."""
from __future__ import annotations

import hashlib
import math
import shutil

import pytest

pytest.importorskip("distributed")

from harness.report.metrics import METRIC_KEYS  # noqa: E402
from harness.sweep import expand, load_spec  # noqa: E402
from harness.sweep.ship import ShipError, ShipFiles, collect, localize, named_files  # noqa: E402
from harness.sweep.worker import run_point_here  # noqa: E402


def _csv(path, amplitude: float) -> None:
    rows = [f"{i * 0.01!r},{amplitude * math.sin(0.02 * i)!r}" for i in range(400)]
    path.write_text("t,d1\n" + "\n".join(rows) + "\n")


@pytest.fixture
def sweep(tmp_path):
    """A grid over two disturbance files, reference engine, 3 s: (tasks, the client folder)."""
    client = tmp_path / "client"
    client.mkdir()
    _csv(client / "a.csv", 0.5)
    _csv(client / "b.csv", 1.5)
    spec = client / "spec.toml"
    spec.write_text(f'[sweep]\nmodes = ["estimate"]\nengine = "reference"\nwindow = [1.0, 3.0]\n'
                    f'[grid]\n"disturbance.file" = ["{client / "a.csv"}", "{client / "b.csv"}"]\n')
    return expand(load_spec(spec)), client


def test_a_grid_over_files_runs_from_the_cache_alone(sweep, tmp_path, monkeypatch):
    tasks, client = sweep
    assert [named_files(t.scenario) for t in tasks] == [
        [("disturbance.file", str(client / n))] for n in ("a.csv", "b.csv")]
    here = [run_point_here(t) for t in tasks]
    bundle, shipped = collect(tasks, None)
    digests = {hashlib.sha256((client / n).read_bytes()).hexdigest() for n in ("a.csv", "b.csv")}
    assert digests < set(bundle.blobs) and len(bundle.blobs) == 3   # + the base TOML, once
    assert all(t.scenario is None for t in shipped)
    cache = tmp_path / "cache"
    monkeypatch.setenv("ADOB_SWEEP_CACHE", str(cache))
    ShipFiles(bundle).setup(worker=None)
    shutil.rmtree(client)   # the client's files are gone: only the cache can serve the points
    for task, row in zip(shipped, here):
        local = localize(task)
        assert str(cache) in local.base and all(str(cache) in s for s in local.local_sets)
        got = run_point_here(local)
        assert got["status"] == "ok" and got["key"] == row["key"]
        for k in METRIC_KEYS:
            assert got[k] == row[k] or (math.isnan(got[k]) and math.isnan(row[k])), k
    assert here[0]["theta1_rms_error"] != here[1]["theta1_rms_error"]   # the files differ


def test_a_missing_or_damaged_file_is_named(sweep, tmp_path, monkeypatch):
    tasks, _ = sweep
    bundle, shipped = collect(tasks, None)
    cache = tmp_path / "cache"
    monkeypatch.setenv("ADOB_SWEEP_CACHE", str(cache))
    cache.mkdir()
    with pytest.raises(ShipError, match=r"a\.csv \(sha256 [0-9a-f]{16}\.\.\.\) is not in this "
                                        r"worker's cache"):
        base = shipped[0].shipped.base[1]
        (cache / base).write_bytes(bundle.blobs[base])
        localize(shipped[0])
    sha = shipped[0].shipped.files[0][2]
    bundle.blobs[sha] = b"not the file"
    with pytest.raises(ShipError, match=f"arrived damaged: its content is not sha256 {sha}"):
        ShipFiles(bundle).setup(worker=None)
