"""The sweep spec parser (harness/sweep/spec.py): every problem of a spec at once, and the
scored window stated by the spec (``sweep.window``) and by every task. No Dask, no FMUs."""
from __future__ import annotations

import pytest

from harness.sweep import SweepError, expand, load_spec, point_key

# tests/ is on sys.path (no package): the 3-point x 2-mode reference spec of the Dask tests,
# here with two points
from test_sweep import SPEC6  # noqa: E402

GOOD = SPEC6.replace('"controller.q" = [2, 3, 4]', '"controller.q" = [2, 3]')


def _spec(tmp_path, text):
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def test_three_mistakes_are_reported_together(tmp_path):
    """An unknown [sweep] key, an empty grid axis and a distribution that does not exist: one
    SweepError, one line, naming all three with what is allowed."""
    text = ('[sweep]\nengin = "reference"\nmodes = ["estimate"]\n'
            '[grid]\n"controller.q" = []\n'
            '[random]\nsamples = 3\n"plant.Jm1" = {dist = "gamma", low = 0.3, high = 0.7}\n')
    with pytest.raises(SweepError) as exc:
        load_spec(_spec(tmp_path, text))
    err = exc.value
    assert len(err.problems) == 3, err.problems
    msg = str(err)
    assert msg.startswith("3 problems in spec.toml: (1) ") and "\n" not in msg
    assert "sweep.engin: unknown key" in msg and "engine" in msg      # the known keys
    assert "grid.'controller.q': empty list" in msg
    assert "random.plant.Jm1.dist = 'gamma': allowed uniform, normal" in msg


def test_one_mistake_is_reported_as_before(tmp_path):
    """A single problem is the message alone (the CLI prints it as one 'error:' line)."""
    with pytest.raises(SweepError) as exc:
        load_spec(_spec(tmp_path, GOOD.replace('engine = "reference"', 'engine = "fmu"')))
    assert exc.value.problems == [str(exc.value)]
    assert str(exc.value) == "sweep.engine = 'fmu': allowed harness, reference"


def test_problems_in_every_table(tmp_path):
    """One mistake per table and two in [sweep]: each is a problem of its own."""
    text = ('[sweep]\nseed = -1\ntimeout = 0\nmodes = ["estimate"]\n'
            '[fixed]\n"plant" = 1.0\n'
            '[grid]\n"controller.q,controller.N" = [[2, 10], [3]]\n'
            '[random]\nsamples = 2\n"plant.b2" = {dist = "normal", mean = 0.1, std = -1.0}\n'
            '[extra]\nx = 1\n')
    with pytest.raises(SweepError) as exc:
        load_spec(_spec(tmp_path, text))
    probs = exc.value.problems
    expected = ["unknown table(s) ['extra']", "sweep.seed = -1", "sweep.timeout = 0",
                "fixed.'plant': a setting is 'section.key'",
                "each value must be a list of 2", "random.plant.b2.std = -1.0: must be > 0"]
    assert len(probs) == len(expected), probs
    for want, got in zip(expected, probs):
        assert want in got, (want, got)


def test_window_states_the_scored_window(tmp_path):
    """window = [from, to] is metrics_from and t_end: the same tasks, keys and windows as the
    two keys, and every task carries the window its metrics score."""
    two = expand(load_spec(_spec(tmp_path, GOOD)))
    text = GOOD.replace("t_end = 6.0\nmetrics_from = 3.0", "window = [3.0, 6.0]")
    spec = load_spec(_spec(tmp_path, text))
    assert spec.window == (3.0, 6.0)
    one = expand(spec)
    assert [t.key for t in one] == [t.key for t in two]
    assert {t.window for t in one} == {(3.0, 6.0)}
    assert [t.assignments for t in one] == [t.assignments for t in two]


def test_window_from_the_base_when_the_spec_gives_none(tmp_path):
    """Without a window the tasks carry the base scenario's (paper: 30..60 s)."""
    text = GOOD.replace("t_end = 6.0\nmetrics_from = 3.0\n", "")
    tasks = expand(load_spec(_spec(tmp_path, text)))
    from harness.scenario.scenarios import load_scenario
    sc = load_scenario("paper")
    assert {t.window for t in tasks} == {(sc.metrics_from, sc.t_end)}


@pytest.mark.parametrize("window, match", [
    ("[6.0, 3.0]", r"sweep\.window = \[6\.0, 3\.0\]: empty"),
    ("[3.0]", r"sweep\.window = \[3\.0\]: \[from, to\] in s"),
    ("[-1.0, 3.0]", r"sweep\.window\[0\] = -1\.0: must be >= 0"),
    ('"steady"', r"sweep\.window = 'steady': \[from, to\]"),
])
def test_bad_window(tmp_path, window, match):
    text = GOOD.replace("t_end = 6.0\nmetrics_from = 3.0", f"window = {window}")
    with pytest.raises(SweepError, match=match):
        load_spec(_spec(tmp_path, text))


def test_window_and_t_end_together_is_a_problem(tmp_path):
    text = GOOD.replace("t_end = 6.0", "window = [3.0, 6.0]\nt_end = 6.0")
    with pytest.raises(SweepError, match=r"sweep\.window and sweep\.t_end and "
                                         r"sweep\.metrics_from: give the scored window once"):
        load_spec(_spec(tmp_path, text))


def test_key_depends_on_the_window(tmp_path):
    """Rows of another window are other rows (a --resume does not take them)."""
    a = load_spec(_spec(tmp_path, GOOD))
    b = load_spec(_spec(tmp_path, GOOD.replace("metrics_from = 3.0", "metrics_from = 2.0")))
    assert point_key(a, {"controller.q": 2}, "estimate") != point_key(b, {"controller.q": 2},
                                                                     "estimate")


def test_the_stability_band_spec_states_its_window():
    """The shipped band study says which window it scores, and that is what its tasks score."""
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / "harness" / "sweeps" / "stability_band.toml"
    assert "window = [" in path.read_text()
    spec = load_spec(path)
    assert spec.window == (15.0, 30.0)
    tasks = expand(spec)
    assert len(tasks) == 54 and {t.window for t in tasks} == {(15.0, 30.0)}


def test_a_point_that_raises_is_a_failed_row(tmp_path):
    """A worker that cannot load its point's scenario (here: the base file is gone) records a
    failed row with the error's name and message; the metrics stay NaN."""
    import dataclasses
    import math

    from harness.report.metrics import METRIC_KEYS
    from harness.sweep.worker import run_point_here
    task = expand(load_spec(_spec(tmp_path, GOOD)))[0]
    gone = dataclasses.replace(task, scenario=None, base=str(tmp_path / "gone.toml"))
    row = run_point_here(gone, worker="here")
    assert row["status"] == "failed" and row["worker"] == "here"
    assert row["error"].startswith("ScenarioError: scenario ") and "gone.toml" in row["error"]
    assert all(math.isnan(row[k]) for k in METRIC_KEYS)
    assert row["key"] == task.key and row["window_from"] == 3.0 and row["window_to"] == 6.0


def test_an_unreadable_parquet_file_is_said_and_the_csv_kept(tmp_path):
    """--resume over a results.parquet that is not Parquet: a note says so; no rows invented."""
    from harness.sweep import load_existing
    (tmp_path / "results.parquet").write_bytes(b"not parquet")
    notes = []
    assert load_existing(tmp_path, notes) == []
    assert len(notes) == 1 and "results.parquet cannot be read" in notes[0]
