"""Sweeps on a real Dask LocalCluster with 2 process workers (harness/sweep/)."""
from __future__ import annotations

import json
import math
import time

import pandas as pd
import pytest

pytest.importorskip("distributed")

from harness.engine import make_engine  # noqa: E402
from harness.report.metrics import METRIC_KEYS, compute_metrics  # noqa: E402
from harness.scenario.scenarios import load_scenario  # noqa: E402
from harness.sweep import SweepError, expand, load_spec, make_client, run_sweep  # noqa: E402

pytestmark = pytest.mark.dask

SPEC6 = """
[sweep]
base = "paper"
modes = ["estimate", "attractor"]
engine = "reference"
t_end = 6.0
metrics_from = 3.0
[grid]
"controller.q" = [2, 3, 4]
"""


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=":0")
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _spec(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _alone(row):
    """The same point run alone: the reference engine + compute_metrics, in this process."""
    sc = load_scenario("paper", json.loads(row["assignments"]) + [f'scenario.modes=["{row["mode"]}"]'])
    spec, = list(sc.runs())
    res = make_engine("reference").run(spec)
    p = res.spec.params()
    return compute_metrics(res.data, metrics_from=sc.metrics_from, t_end=sc.t_end,
                           ref_freq=p.ref_freq1, tau_max=p.tau_max1, error=res.error)


def test_six_points_match_runs_alone(tmp_path, client):
    out = tmp_path / "out"
    s = run_sweep(_spec(tmp_path, SPEC6), out, client=client, progress=False)
    assert s["rows"] == 6 and s["new"] == 6
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 6 and set(df["status"]) == {"ok"}
    assert df["key"].is_unique
    assert len(set(df["worker"])) == 2          # both process workers took points
    for _, row in df.iterrows():
        alone = _alone(row)
        for k in METRIC_KEYS:
            a, b = row[k], alone[k]
            if isinstance(b, float) and math.isnan(b):
                assert math.isnan(a), k
            else:
                assert a == b, (k, a, b)
    csv = pd.read_csv(out / "results.csv")
    assert len(csv) == 6
    assert (out / "report.md").is_file() and (out / "lines_theta1_rms_error.png").is_file()
    # the window the metrics scored: in every row, in the summary and in the report
    assert set(df["window_from"]) == {3.0} and set(df["window_to"]) == {6.0}
    assert s["window"] == [(3.0, 6.0)]
    assert "scored over 3..6 s" in (out / "report.md").read_text()


def test_failing_point_is_an_error_row(tmp_path, client):
    # omega1_0 passes the scenario check but drives the loop out of bounds at once; a tiny
    # per-point timeout on a long point gives a timeout row; the rest complete
    spec = SPEC6.replace('"controller.q" = [2, 3, 4]',
                         '"plant.omega1_0" = [0.0, 5000.0]')
    out = tmp_path / "out"
    s = run_sweep(_spec(tmp_path, spec), out, client=client, progress=False)
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 4 and s["failed_new"] == 2
    bad = df[df["plant.omega1_0"] == 5000.0]
    assert set(bad["status"]) == {"diverged"}
    assert all("bounds" in e for e in bad["error"])
    assert set(df[df["plant.omega1_0"] == 0.0]["status"]) == {"ok"}


def test_timeout_row(tmp_path, client):
    spec = SPEC6.replace("t_end = 6.0", "t_end = 120.0").replace(
        'engine = "reference"', 'engine = "reference"\ntimeout = 0.5').replace(
        '"controller.q" = [2, 3, 4]', '"controller.q" = [3]')
    t0 = time.perf_counter()
    run_sweep(_spec(tmp_path, spec), tmp_path / "out", client=client, progress=False,
              plots=False)
    assert time.perf_counter() - t0 < 10
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert list(df["status"]) == ["timeout", "timeout"]
    assert df["error"].iloc[0].startswith("timeout after 0.5 s")


def test_a_sweep_goes_on_after_a_timeout(tmp_path, client):
    """A point over sweep.timeout is stopped (its process killed) and the worker goes on with
    the next points, whose rows equal the same points run alone."""
    spec = SPEC6.replace('engine = "reference"', 'engine = "reference"\ntimeout = 5.0').replace(
        '"controller.q" = [2, 3, 4]', '"scenario.t_end" = [400.0, 4.0, 5.0]')
    t0 = time.perf_counter()
    s = run_sweep(_spec(tmp_path, spec), tmp_path / "out", client=client, progress=False,
                  plots=False)
    assert time.perf_counter() - t0 < 30
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert s["new"] == 6 and s["failed_new"] == 2, df[["point", "mode", "status", "error",
                                                        "wall_time"]].to_string()
    long = df[df["scenario.t_end"] == 400.0]
    assert set(long["status"]) == {"timeout"} and all(
        e.startswith("timeout after 5 s") for e in long["error"])
    rest = df[df["scenario.t_end"] != 400.0]
    assert set(rest["status"]) == {"ok"} and len(rest) == 4
    assert set(zip(rest["window_from"], rest["window_to"])) == {(3.0, 4.0), (3.0, 5.0)}
    for _, row in rest.iterrows():
        assert row["theta1_rms_error"] == _alone(row)["theta1_rms_error"]


def test_point_process_is_killed_at_its_limit_and_replaced(tmp_path):
    """The child process behind sweep.timeout, without Dask: a point over its limit gives
    "timeout" and the child is gone (killed, its temporary folder removed); a new child runs
    the next point to the same row as this process does."""
    from pathlib import Path

    from harness.sweep.timeout import PointProcess
    from harness.sweep.worker import run_point_here
    spec = SPEC6.replace('"controller.q" = [2, 3, 4]', '"scenario.t_end" = [400.0, 4.0]')
    long, _, short, _ = expand(load_spec(_spec(tmp_path, spec)))
    p = PointProcess()
    assert p.started
    t0 = time.perf_counter()
    assert p.run(long, 0.5) == ("timeout", None)
    assert time.perf_counter() - t0 < 5
    assert p.proc.returncode == -9 and not Path(p.tmp).exists()
    q = PointProcess()
    kind, row = q.run(short, 60.0)
    assert kind == "row" and row["status"] == "ok"
    here = run_point_here(short)
    for k in METRIC_KEYS:
        a, b = row[k], here[k]
        assert math.isnan(a) if isinstance(b, float) and math.isnan(b) else a == b, k
    q.stop()
    assert q.proc.returncode == -9


def test_a_failed_dask_task_gives_failed_rows_with_its_error(tmp_path, client):
    """A batch whose task raised something that is not a point's error (a fault of the sweep's
    code) or was lost: each of its points is a failed row naming the exception."""
    import operator

    from distributed import wait

    from harness.sweep.run import _rows_of
    tasks = expand(load_spec(_spec(tmp_path, SPEC6)))[:2]
    fut = client.submit(operator.getitem, {}, "no-such-key", pure=False)
    wait([fut])
    rows = _rows_of(fut, tasks)
    assert [r["key"] for r in rows] == [t.key for t in tasks]
    assert {r["status"] for r in rows} == {"failed"}
    assert {r["error"] for r in rows} == {"KeyError: 'no-such-key'"}


def test_interrupt_then_resume_runs_every_point_once(tmp_path, client):
    spec = _spec(tmp_path, SPEC6)
    out = tmp_path / "out"
    s1 = run_sweep(spec, out, client=client, progress=False, max_new_points=2)
    assert s1["interrupted"] and s1["new"] == 2
    assert len(pd.read_csv(out / "results.csv")) == 2
    with pytest.raises(SweepError, match="--resume"):
        run_sweep(spec, out, client=client, progress=False)
    s2 = run_sweep(spec, out, client=client, progress=False, resume=True)
    assert s2["skipped"] == 2 and s2["new"] == 4
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 6 and df["key"].is_unique
    assert sorted(zip(df["point"], df["mode"])) == sorted(
        (p, m) for p in range(3) for m in ("estimate", "attractor"))
    s3 = run_sweep(spec, out, client=client, progress=False, resume=True)
    assert s3["new"] == 0 and len(pd.read_parquet(out / "results.parquet")) == 6


@pytest.mark.parametrize("text, match", [
    ('[grid]\n"controller.qq" = [1, 2]', "controller.qq"),
    ('[grid]\n"contoller.q" = [1, 2]', "contoller"),
    ('[grid]\n"controller.q" = []', "empty"),
    ('[random]\nsamples = 3\n"plant.Jm1" = {dist = "uniform", low = 1.0, high = 0.5}',
     "plant.Jm1"),
    ('[random]\nsamples = 3\n"plant.Jm1" = {dist = "gamma", low = 1.0, high = 0.5}',
     "plant.Jm1.dist"),
    ('[sweep]\nengin = "reference"\n[grid]\n"controller.q" = [1]', "sweep.engin"),
    ('[grid]\n"controller.q" = [1.5, 2]', "controller.q"),
])
def test_bad_spec_errors_before_running(tmp_path, text, match):
    out = tmp_path / "out"
    with pytest.raises(SweepError, match=match):
        run_sweep(_spec(tmp_path, text), out, scheduler="tcp://127.0.0.1:1", progress=False)
    assert not out.exists()


def test_max_points_guard(tmp_path):
    spec = load_spec(_spec(tmp_path, SPEC6))
    with pytest.raises(SweepError, match="max-points 5"):
        expand(spec, max_points=5)
    assert len(expand(spec, max_points=6)) == 6


def test_random_points_are_seeded(tmp_path):
    text = ('[sweep]\nseed = 7\nmodes = ["estimate"]\n[random]\nsamples = 4\n'
            '"plant.Jm1" = {dist = "uniform", low = 0.4, high = 0.6}\n'
            '"plant.b2" = {dist = "normal", mean = 0.1, std = 0.01}\n')
    a = expand(load_spec(_spec(tmp_path, text)))
    b = expand(load_spec(_spec(tmp_path, text)))
    assert [t.settings for t in a] == [t.settings for t in b]
    assert len({t.settings["plant.Jm1"] for t in a}) == 4
    assert all(t.seed == 7 and t.sample == i for i, t in enumerate(a))
    assert all(0.4 <= t.settings["plant.Jm1"] <= 0.6 for t in a)


def test_unreachable_scheduler_names_address():
    t0 = time.perf_counter()
    with pytest.raises(SweepError, match=r"tcp://127\.0\.0\.1:1"):
        make_client("tcp://127.0.0.1:1", connect_timeout=2.0)
    assert time.perf_counter() - t0 < 8


def test_harness_engine_points_equal_run_alone_through_the_fmus(tmp_path, client, dist):
    """The default engine: each point a co-simulation of the built FMUs on a worker; its
    metrics equal those of `attractor-dob run` on the same point in this process."""
    from harness.pipeline import run_scenario
    spec = SPEC6.replace('engine = "reference"\n', "").replace("[2, 3, 4]", "[2, 4]")
    out = tmp_path / "out"
    s = run_sweep(_spec(tmp_path, spec), out, client=client, progress=False, plots=False,
                  dist=dist)
    assert s["rows"] == 4
    df = pd.read_parquet(out / "results.parquet")
    assert set(df["status"]) == {"ok"}
    for _, row in df.iterrows():
        sc = load_scenario("paper", json.loads(row["assignments"]) + [f'scenario.modes=["{row["mode"]}"]'])
        alone = run_scenario(sc, tmp_path / f"alone{row['point']}{row['mode']}", engine="harness",
                             dist=dist, progress=False)["modes"][row["mode"]]
        for k in ("theta1_rms_error", "prediction_nrmse_true", "torque_chatter",
                  # the learning window, as run reports it (its baseline comparison aside)
                  "theta1_rms_error_learning", "torque_chatter_learning", "predictor_ready_from",
                  "learning_from", "steady_from"):
            assert row[k] == alone[k] or (math.isnan(row[k]) and math.isnan(alone[k])), \
                (k, row[k], alone[k])
        assert row["controller_guid"] and row["plant_guid"]


def test_harness_engine_without_fmus_errors_before_running(tmp_path):
    spec = SPEC6.replace('engine = "reference"\n', "")
    with pytest.raises(SweepError, match="attractor-dob build"):
        run_sweep(_spec(tmp_path, spec), tmp_path / "out", progress=False, dist=tmp_path / "empty")
    assert not (tmp_path / "out" / "results.csv").exists()


def test_auto_mode_in_a_sweep_equals_run_alone(tmp_path, client):
    """A point of mode `auto` runs its warm-up and selection on the worker, as `run` does."""
    from harness.pipeline import run_scenario
    spec = SPEC6.replace('modes = ["estimate", "attractor"]', 'modes = ["auto"]').replace(
        "t_end = 6.0", "t_end = 16.0").replace("metrics_from = 3.0", "metrics_from = 10.0").replace(
        '"controller.q" = [2, 3, 4]', '"controller.dob_cutoff" = [100.0]') + \
        '[fixed]\n"scenario.auto_warmup" = 12.0\n'
    out = tmp_path / "out"
    run_sweep(_spec(tmp_path, spec), out, client=client, progress=False, plots=False)
    (_, row), = pd.read_parquet(out / "results.parquet").iterrows()
    assert row["status"] == "ok", row["error"]
    sc = load_scenario("paper", json.loads(row["assignments"]) + ['scenario.modes=["auto"]'])
    alone = run_scenario(sc, tmp_path / "alone", engine="reference", progress=False)["modes"]["auto"]
    assert row["theta1_rms_error"] == alone["theta1_rms_error"]
    # the embedding the worker chose, as the run here chose it (their wall times aside, at any
    # depth: the closed-loop trial's record has its own)
    def chosen(d):
        if not isinstance(d, dict):
            return d
        return {k: chosen(v) for k, v in d.items() if not (k == "wall_s" or k.endswith("_wall_s"))}
    assert chosen(json.loads(row["auto_embedding"])) == chosen(json.loads(json.dumps(
        alone["auto_embedding"], default=str)))


def test_a_task_carries_the_scenario_its_worker_would_load(tmp_path):
    """run_point uses the scenario expand() checked instead of parsing it again: it must be the
    one that base + assignments + that mode give."""
    import dataclasses

    from harness.scenario.scenarios import load_scenario
    from harness.sweep import _toml_value, expand, load_spec

    tasks = expand(load_spec(_spec(tmp_path, SPEC6)))
    assert len(tasks) == 6
    for t in tasks:
        mine = dataclasses.replace(t.scenario, modes=(t.mode,))
        loaded = load_scenario(t.base, t.assignments + (f"scenario.modes={_toml_value([t.mode])}",))
        assert mine == loaded and list(mine.runs()) == list(loaded.runs())


def test_base_with_variants_is_refused_before_running(tmp_path):
    """A point is one run per mode; a base with [[variants]] (ts-sweep) would be several: the
    spec is refused up front, naming the zipped grid axis that sweeps the variants instead."""
    spec = SPEC6.replace('base = "paper"', 'base = "ts-sweep"')
    out = tmp_path / "out"
    with pytest.raises(SweepError, match=r"ts-sweep.* 4 \[\[variants\]\]") as exc:
        run_sweep(_spec(tmp_path, spec), out, scheduler="tcp://127.0.0.1:1", progress=False)
    msg = str(exc.value)
    assert "\n" not in msg
    assert ('"controller.Ts,controller.dob_cutoff,controller.library_size,'
            'controller.min_library" = [[0.001, 1000.0, 25000, 2000], ') in msg
    assert not out.exists()


def test_cli_sweep_over_variants_exits_2(tmp_path, capsys):
    from harness.cli import main
    spec = _spec(tmp_path, SPEC6.replace('base = "paper"', 'base = "ts-sweep"'))
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: sweep.base") and "[[variants]]" in err and "\n" not in err


def test_cli_sweep_every_point_not_ok_prints_a_summary(tmp_path, client, capsys, monkeypatch):
    """Every point diverges: the exit code stays 0 (rows that are not ok are results), but a
    warning line counts them and shows an error; --strict exits 1."""
    from distributed import Client

    import harness.sweep.run
    from harness.cli import main
    monkeypatch.setattr(harness.sweep.run, "make_client",
                        lambda *a, **k: Client(client.scheduler.address))
    spec = _spec(tmp_path, SPEC6.replace('"controller.q" = [2, 3, 4]',
                                         '"plant.omega1_0" = [5000.0, 6000.0]'))
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "metrics over 3..6 s of each run" in cap.out     # the window it scored
    err = cap.err
    line, = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert "4 of 4 new rows not ok" in line and "diverged 4" in line and "bounds" in line
    assert main(["sweep", str(spec), "--out", str(out), "--resume", "--strict"]) == 1
    err = capsys.readouterr().err
    assert "4 of 4 rows not ok" in err
