"""The scenario predictor setting ``auto`` (harness/engine/auto.py) on the reference engine:
it resolves to the attractor predictor with what harness.embedding.recommend chooses on the
warm-up's d_est1, the choice lands in metrics.json and report.md, it beats the DOB estimate
on the paper scenario, and bad settings fail in validation naming the key."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dobcore.fmu.variables import params_from_values
from harness.embedding import recommend
from harness.engine import auto as auto_embedding
from harness.pipeline import run_scenario
from harness.scenario.scenarios import ScenarioError, from_dict, load_scenario
from support.engine_runs import engine_runs

SHORT = ["scenario.t_end=30", "scenario.metrics_from=15", "scenario.auto_warmup=15"]


def _paper(*sets):
    return load_scenario("paper", [*SHORT, *sets])


def _auto_run(scenario):
    (_, mode, ctrl, plant), = [r for r in scenario.runs() if r[2]["predictor"] == "auto"]
    return mode, ctrl, plant


@pytest.fixture(scope="module")
def paper_doc(tmp_path_factory):
    """The shortened paper scenario with estimate, attractor and auto, through run_scenario."""
    out = tmp_path_factory.mktemp("auto")
    scenario = _paper('scenario.modes=["estimate", "attractor", "auto"]')
    doc = run_scenario(scenario, out, engine="reference", progress=False)
    return scenario, out, doc


def test_auto_resolves_to_what_recommend_chooses_on_the_warmup(paper_doc):
    scenario, _, doc = paper_doc
    _, ctrl, plant = _auto_run(scenario)
    # independently: the warm-up run with the DOB estimate, d_est1 after the 3 s ramp
    warm = engine_runs("reference", auto_embedding.warmup_scenario(scenario))(
        dict(ctrl, predictor="estimate"), plant)
    t = warm["time"]
    assert t[-1] == pytest.approx(15.0 - 0.01)
    series = warm["d_est1"][t >= 3.0 - 1e-9]
    assert series.size == 1200
    p = params_from_values(dict(ctrl, predictor="attractor"))
    rec = recommend(series, 0.01, base=p.attractor)

    resolved, info = auto_embedding.resolve_auto(
        engine_runs("reference", auto_embedding.warmup_scenario(scenario)), scenario, ctrl, plant)
    assert resolved["predictor"] == "attractor"
    # the trial kept the selection's settings or the run's own, whichever tracked better
    given = (p.attractor.q, p.attractor.tau, p.attractor.N, p.attractor.ridge)
    want = {"selection": (rec.q, rec.tau, rec.N, rec.ridge), "given": given}[info["settings"]]
    cands = info["trial"]["candidates"]
    assert cands[info["settings"]] == min(cands.values())
    assert (resolved["q"], resolved["tau"], resolved["N"], resolved["ridge"]) == want
    lag = resolved["tau"] / 0.01
    assert lag == round(lag) >= 1                      # a whole multiple of Ts
    assert {k: v for k, v in resolved.items() if k not in ("predictor", "q", "tau", "N",
                                                             "ridge")} == \
        {k: v for k, v in ctrl.items() if k not in ("predictor", "q", "tau", "N", "ridge")}
    # run_scenario recorded the same choice (metrics.json keys added, existing ones kept)
    rec_doc = doc["modes"]["auto"]["auto_embedding"]
    assert tuple(rec_doc[k] for k in ("q", "tau", "N", "ridge")) == want
    assert rec_doc["warmup_s"] == 15.0 and rec_doc["segment_s"] == [3.0, 15.0]
    assert rec_doc["samples"] == 1200 and rec_doc["lag_samples"] == round(lag)
    assert info["notes"] == list(rec.notes)


def test_metrics_json_and_report_carry_the_choice(paper_doc):
    _, out, doc = paper_doc
    saved = json.loads((out / "metrics.json").read_text())
    assert set(doc["modes"]["estimate"]) <= set(saved["modes"]["auto"])
    assert "auto_embedding" not in saved["modes"]["estimate"]
    a = saved["modes"]["auto"]["auto_embedding"]
    assert saved["settings"]["auto_warmup"] == 15.0
    report = (out / "report.md").read_text()
    assert "## Automatic embedding" in report
    assert f"q = {a['q']}, tau = {a['tau']:g} s, N = {a['N']}" in report
    assert (out / "auto.csv").is_file()


def test_auto_tracks_better_than_the_dob_estimate_on_the_paper_scenario(paper_doc):
    _, _, doc = paper_doc
    e = {m: doc["modes"][m]["theta1_rms_error"] for m in ("estimate", "attractor", "auto")}
    assert not any(doc["modes"][m]["diverged"] for m in e)
    assert e["auto"] < e["estimate"]


def test_a_modes_table_with_predictor_auto_is_the_same_as_the_bare_mode():
    bare = _paper('scenario.modes=["auto"]')
    table = _paper('scenario.modes=["mine"]', "modes.mine.predictor=auto")
    assert _auto_run(bare)[1:] == _auto_run(table)[1:]
    assert bare.auto_warmup == 15.0
    assert load_scenario("paper").auto_warmup == 20.0     # the default


def test_auto_validates_as_the_attractor_with_the_scenarios_other_values():
    with pytest.raises(ScenarioError, match=r"controller\.tau.*mode auto"):
        _paper('scenario.modes=["auto"]', "controller.tau=0.083")
    # without an auto mode the warm-up is not checked against t_end
    assert load_scenario("paper", ["scenario.t_end=10", "scenario.metrics_from=5"]).t_end == 10


@pytest.mark.parametrize("value, match", [
    ("-5", r"scenario\.auto_warmup = -5.*> 0"),
    ("45", r"scenario\.auto_warmup = 45\.0 s must lie in \(ref_ramp = 3, t_end = 30\]"),
    ("2", r"scenario\.auto_warmup = 2\.0 s must lie in \(ref_ramp = 3"),
    ("6", r"scenario\.auto_warmup = 6\.0 s leaves 300 samples.*at least 500"),
    ('"long"', r"scenario\.auto_warmup = 'long'"),
])
def test_bad_warmup_fails_naming_the_key(value, match):
    with pytest.raises(ScenarioError, match=match):
        _paper('scenario.modes=["auto"]', f"scenario.auto_warmup={value}")


@pytest.mark.parametrize("sets, key", [
    (['scenario.modes=["mine"]', "modes.mine.predictor=autox"], r"modes\.mine\.predictor"),
    (["controller.predictor=autox"], r"controller\.predictor"),
])
def test_unknown_predictor_fails_naming_the_key(sets, key):
    with pytest.raises(ScenarioError, match=key + r" = 'autox': allowed .*attractor_literal, auto"):
        _paper(*sets)
    with pytest.raises(ScenarioError, match=r"scenario\.modes: 'autox'"):
        _paper('scenario.modes=["autox"]')


def test_a_failed_warmup_is_a_failed_run_with_its_reason():
    scenario = from_dict({"scenario": {"name": "t", "t_end": 10.0, "metrics_from": 5.0,
                                       "auto_warmup": 10.0, "modes": ["auto"]}})
    _, ctrl, plant = _auto_run(scenario)

    def broken(c, p):
        res = engine_runs("reference", auto_embedding.warmup_scenario(scenario))(c, p)
        return type(res)({k: v[:400] for k, v in res.data.items()}, "engine gave up")

    res, run_ctrl, info = auto_embedding.run_auto(None, broken, scenario, ctrl, plant)
    assert "warm-up with predictor estimate failed: engine gave up" in res.error
    assert info["error"] == res.error and info["warmup_s"] == 10.0
    assert run_ctrl["predictor"] == "attractor" and len(res["time"]) == 0
    assert np.isfinite(params_from_values(run_ctrl).validate().Ts)


def test_a_mode_with_its_own_name_gets_every_figure(tmp_path):
    """A [modes.<name>] of the user's own (not a predictor kind) is plotted like the others."""
    f = tmp_path / "s.toml"
    f.write_text('[scenario]\nname = "own"\nt_end = 6.0\nmetrics_from = 3.0\n'
                 'modes = ["estimate", "mine"]\n[modes.mine]\npredictor = "attractor"\nN = 12\n')
    doc = run_scenario(load_scenario(str(f)), tmp_path / "out", engine="reference", progress=False)
    assert set(doc["modes"]) == {"estimate", "mine"}
    assert all((tmp_path / "out" / f"{p}.png").is_file() for p in ("angles", "metrics", "disturbance"))


# --- auto is never worse than the estimate (issue 14) ----------------------------------------
def test_predictor_helps_compares_the_validation_with_persistence():
    from types import SimpleNamespace
    helps, why = auto_embedding.predictor_helps(SimpleNamespace(nrmse=0.02, persistence=1.0))
    assert helps and "ratio 0.02, below 0.95" in why
    helps, why = auto_embedding.predictor_helps(SimpleNamespace(nrmse=0.99, persistence=1.0))
    assert not helps and "does not help" in why and "DOB estimate" in why
    assert auto_embedding.predictor_helps(SimpleNamespace(nrmse=0.99, persistence=1.0),
                                          helps_below=math.inf)[0]
    assert auto_embedding.predictor_helps(SimpleNamespace(nrmse=math.nan, persistence=1.0))[0]
    for bad in (0.0, -1.0, math.nan, "0.9"):
        with pytest.raises(ValueError, match=r"helps_below = .*a number > 0"):
            auto_embedding.predictor_helps(SimpleNamespace(nrmse=0.5, persistence=1.0), bad)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["g = 200 rad/s", "Ts = 20 ms, g = 50 rad/s",
                                  "Ts = 20 ms, g = 100 rad/s"])
def test_auto_is_never_worse_than_the_estimate_on_the_method_rows(name):
    """Rows of the method benchmark (60 s each, reference engine), both windows: where the
    validation says the predictor helps, auto runs it and beats the estimate; where it says it
    does not (Ts = 20 ms at g = 100: one-step NRMSE at persistence's), auto runs the estimate,
    bit for bit the estimate's run, and its record says why."""
    from harness.bench.bench_auto import run_row
    from harness.bench.bench_method import ROWS
    row, = [r for r in ROWS if r.name == name]
    res = run_row(row, "reference", None, auto_embedding.HELPS_BELOW)
    choice = res["choice"]
    ratio = choice["nrmse"] / choice["persistence_nrmse"]
    for window in ("learning", "steady"):
        w = res[window]
        assert w["auto"] <= w["estimate"], (window, w, choice["reason"])
    if ratio < auto_embedding.HELPS_BELOW:
        assert choice["predictor"] == "attractor"
        assert res["steady"]["auto"] < 0.9 * res["steady"]["estimate"]
    else:
        assert choice["predictor"] == "estimate" and "does not help" in choice["reason"]
        assert all(res[w]["auto"] == res[w]["estimate"] for w in ("learning", "steady"))
