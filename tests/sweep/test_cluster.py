"""Sweeps on a real cluster: a ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1,
started as a user starts them on machines that share nothing.

- a worker in a private mount namespace (``unshare``) where the FMU folder, the scenario folder
  (the base TOML and its disturbance CSV), the checkout's ``dist/`` and built-in scenarios are
  empty: every row ok, equal to the same points run in this process from the client's files;
- a worker whose installed ``attractor-dob`` metadata says another version (a
  ``*.dist-info`` first on its PYTHONPATH): refused by name before any point, exit 2;
- a worker SIGKILLed in the middle of a sweep, then the client: every row once, the lost points
  run on the other worker, ``--resume`` continues the same table.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("distributed")

from harness.bench.bench_sweep_cluster import start_scheduler, start_worker, wait_until  # noqa: E402
from harness.report.metrics import METRIC_KEYS  # noqa: E402
from harness.resources import SCENARIO_DIR  # noqa: E402
from harness.sweep import expand, load_spec  # noqa: E402
from harness.sweep.table import read_results_csv  # noqa: E402
from harness.sweep.worker import run_point_here  # noqa: E402

pytestmark = [pytest.mark.dask, pytest.mark.cosim]
BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]


class Cluster:
    """A ``dask scheduler`` process and ``dask worker`` processes (no nanny: a killed worker
    stays dead), each a process of its own on 127.0.0.1."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        scheduler, self.address = start_scheduler(tmp)
        self.procs = [scheduler]
        from distributed import Client
        self.client = Client(self.address, timeout=30)

    def worker(self, name: str, *, prefix=(), env=None) -> str:
        """Start a worker (``prefix``: a command it runs under); its address once registered."""
        local = self.tmp / f"worker-{name}"
        local.mkdir()
        self.procs.append(start_worker(self.address, local, prefix=prefix, env=env, name=name,
                                       stderr=open(local / "stderr.txt", "w")))

        def registered():
            return next((a for a, w in self.client.scheduler_info(n_workers=-1)["workers"].items()
                         if w["name"] == name), None)
        return wait_until(registered, 90, f"worker {name} (stderr: {local / 'stderr.txt'})")

    def close(self):
        try:
            self.client.shutdown()   # the scheduler closes its workers, then itself
        except Exception:   # noqa: BLE001 - already gone; the processes are stopped below
            self.client.close()
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()


def _same_metrics(row, here) -> None:
    for k in METRIC_KEYS:
        a, b = row[k], here[k]
        assert (math.isnan(a) if isinstance(b, float) and math.isnan(b) else a == b), (k, a, b)


def _unshare_problem() -> str | None:
    """Why a private mount namespace cannot be made here (None: it can)."""
    if not shutil.which("unshare"):
        return "no unshare command"
    probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            "mount -t tmpfs adob-probe /mnt"], capture_output=True, text=True)
    if probe.returncode:
        return f"unshare --mount cannot mount here: {probe.stderr.strip() or probe.returncode}"
    return None


def _hidden(paths) -> list[str]:
    """A command prefix: the rest runs in a private mount namespace where each of ``paths`` is
    an empty folder."""
    mounts = " && ".join(f"mount -t tmpfs adob-hidden {shlex.quote(str(p))}" for p in paths)
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c", f'{mounts} && exec "$@"',
            "sh"]


def _scenario_folder(folder: Path, t_end: float) -> Path:
    """A base scenario (the paper's, with a disturbance file) and its CSV in ``folder``."""
    folder.mkdir()
    t = [i * 0.01 for i in range(int(round((t_end + 1.0) / 0.01)))]
    rows = "\n".join(f"{a!r},{0.4 * math.sin(2 * math.pi * 0.3 * a)!r}" for a in t)
    (folder / "torque.csv").write_text("t,d1\n" + rows + "\n")
    base = folder / "base.toml"
    base.write_text((SCENARIO_DIR / "paper.toml").read_text().replace('name = "paper"',
                    'name = "shipped"') + f'\n[disturbance]\nfile = "{folder / "torque.csv"}"\n')
    return base


def test_a_worker_that_sees_none_of_the_clients_files(tmp_path, cluster, dist):
    """The 6-point sweep on a worker where the FMU folder, the scenario folder, dist/ and the
    built-in scenarios are empty: every row ok, equal to the points run here, GUIDs in rows."""
    problem = _unshare_problem()
    if problem:
        pytest.skip(problem)
    base = _scenario_folder(tmp_path / "scenario", 4.0)
    hide = [dist, base.parent, SCENARIO_DIR] + [REPO / "dist"] * (REPO / "dist").is_dir()
    address = cluster.worker("alone", prefix=_hidden(hide))
    assert cluster.client.run(lambda: [os.listdir(p) for p in hide]) == {address: [[]] * len(hide)}
    spec = tmp_path / "spec.toml"
    spec.write_text(f'[sweep]\nbase = "{base}"\nmodes = ["estimate", "attractor"]\n'
                    f'window = [2.0, 4.0]\n[grid]\n"controller.q" = [2, 3, 4]\n')
    from harness.cli import main
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--scheduler",
                 cluster.address, "--dist", str(dist)]) == 0
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(df) == 6 and set(df["status"]) == {"ok"}, df[["status", "error"]]
    assert set(df["worker"]) == {address}
    # the worker's cache: each file once, under the sha256 of the client's copy, and one
    # session of the FMUs for the 6 points (extracted once)
    sent = {hashlib.sha256(p.read_bytes()).hexdigest() for p in
            [dist / "AttractorDOB.fmu", dist / "DoublePendulum.fmu", base, base.parent / "torque.csv"]}

    def cache(dask_worker):
        from harness.engine.master import _SESSIONS
        return (sorted(os.listdir(Path(dask_worker.local_directory) / "adob-files")),
                len(_SESSIONS))
    (names, sessions), = cluster.client.run(cache).values()
    assert {n for n in names if not n.startswith("dist-")} == sent and sessions == 1
    from fmpy import read_model_description
    assert set(df["controller_guid"]) == {read_model_description(str(dist / "AttractorDOB.fmu")).guid}
    assert set(df["plant_guid"]) == {read_model_description(str(dist / "DoublePendulum.fmu")).guid}
    tasks = {t.key: dataclasses.replace(t, dist=str(dist)) for t in expand(load_spec(spec))}
    for _, row in df.iterrows():   # the same points from the client's files, in this process
        here = run_point_here(tasks[row["key"]])
        assert here["status"] == "ok"
        _same_metrics(row, here)
    t = tasks[df["key"].iloc[0]]   # the shipped CSV took effect: without it the point differs
    quiet = dataclasses.replace(t, scenario=None, assignments=t.assignments + ('disturbance.source="none"',))
    assert run_point_here(quiet)["theta1_rms_error"] != df["theta1_rms_error"].iloc[0]


def test_a_worker_of_another_version_is_refused_before_any_point(tmp_path, cluster, capsys):
    """A worker whose Python finds attractor-dob 0.0.1 installed (a dist-info first on its
    PYTHONPATH, as a stale install would be): exit 2 naming it with both versions, no row."""
    fake = tmp_path / "stale"
    (fake / "attractor_dob-0.0.1.dist-info").mkdir(parents=True)
    (fake / "attractor_dob-0.0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: attractor-dob\nVersion: 0.0.1\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(fake), os.environ.get("PYTHONPATH", "")]))
    good = cluster.worker("current")
    stale = cluster.worker("stale", env=env)
    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\nmodes = ["estimate"]\nengine = "reference"\nwindow = [1.0, 2.0]\n'
                    '[grid]\n"controller.q" = [2, 3]\n')
    from harness.cli import main
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", cluster.address]) == 2
    err = capsys.readouterr().err
    assert f"worker {stale} runs attractor-dob 0.0.1 (the client: {version('attractor-dob')})" in err
    assert good not in err
    assert not out.exists()


def _csv_rows(out: Path) -> list[dict]:
    path = out / "results.csv"
    return read_results_csv(path) if path.is_file() else []


def test_a_killed_worker_and_a_killed_client_lose_no_row(tmp_path, cluster, dist):
    """SIGKILL one of two workers while it runs a point, later the client: every point's row is
    written once, the killed worker's point re-runs on the other one, and --resume continues
    the same table (the rows written before the client died are kept as they were)."""
    a, b = cluster.worker("a"), cluster.worker("b")
    pids = cluster.client.run(os.getpid)
    n = 16
    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\nmodes = ["attractor"]\nwindow = [30.0, 60.0]\n[grid]\n'
                    f'"controller.dob_cutoff" = {[60.0 + 5 * i for i in range(n)]}\n')
    out = tmp_path / "out"
    args = ["sweep", str(spec), "--out", str(out), "--scheduler", cluster.address, "--dist",
            str(dist)]
    with open(tmp_path / "sweep-stderr.txt", "w") as err:
        sweep = subprocess.Popen([BIN / "attractor-dob", *args, "--batch", "1"],
                                 stdout=subprocess.DEVNULL, stderr=err)
    wait_until(lambda: len(_csv_rows(out)) >= 2 and cluster.client.processing(workers=[a])[a],
          120, "two rows and a point running on worker a")
    time.sleep(0.1)
    lost = cluster.client.processing(workers=[a])[a]
    os.kill(pids[a], signal.SIGKILL)
    time.sleep(0.5)
    done_by_a = {r["key"] for r in _csv_rows(out) if r["worker"] == a}
    at_kill = len(_csv_rows(out))
    wait_until(lambda: len(_csv_rows(out)) >= at_kill + 3, 120, "rows after the kill")
    sweep.kill()   # the client, in the middle of the sweep
    sweep.wait()
    kept = {r["key"]: r for r in _csv_rows(out)}
    assert 0 < len(kept) < n
    lost_keys = {k.split("-")[1] for k in lost}   # sweep-<first point's key>-<points>-<run>
    assert lost_keys - done_by_a, "the killed worker finished its point before the kill"
    for key in lost_keys - done_by_a:
        assert key not in kept or kept[key]["worker"] == b, kept[key]
    from harness.cli import main
    assert main(args + ["--resume"]) == 0
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == n and df["key"].is_unique and set(df["status"]) == {"ok"}
    assert set(df["worker"]) <= {a, b} and set(df[df["key"].isin(lost_keys - done_by_a)]["worker"]) == {b}
    by_key = df.set_index("key")
    for key, row in kept.items():   # the same table: the rows before the client died, as written
        assert by_key.loc[key, "worker"] == row["worker"]
        assert by_key.loc[key, "wall_time"] == float(row["wall_time"])
    tasks = {t.key: dataclasses.replace(t, dist=str(dist)) for t in expand(load_spec(spec))}
    for key in sorted(lost_keys - done_by_a)[:1] + sorted(set(by_key.index) - set(kept))[:1]:
        _same_metrics(by_key.loc[key], run_point_here(tasks[key]))   # as if run alone, here
