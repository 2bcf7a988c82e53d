"""The main job through the FMUs: `run paper` on the harness engine, its outputs and the
paper's ordering with margins; the negative control; `validate`; bad scenario input.

The margins are those of issue 5, measured with the reference loop (attractor 0.28, estimate
1.01, linear 18.9 mrad): the co-simulation must keep them, so a broken FMU, wiring or metric
shows here even when the reference loop still passes.
"""
from __future__ import annotations

import json
import zipfile

import pytest

from harness.cli import main as cli_main
from harness.pipeline import run_scenario
from harness.build.validate import validate_dist
from harness.scenario.scenarios import ScenarioError, load_scenario

pytestmark = [pytest.mark.fmu, pytest.mark.cosim]


@pytest.fixture(scope="module")
def paper_run(dist, tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    rc = cli_main(["run", "paper", "--out", str(out), "--dist", str(dist), "--strict"])
    assert rc == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_run_paper_writes_every_output(paper_run):
    out, doc = paper_run
    modes = ["none", "estimate", "linear", "attractor", "attractor_literal"]
    assert doc["scenario"] == "paper" and doc["engine"] == "harness"
    assert list(doc["modes"]) == modes
    for key in ("theta1_rms_error", "prediction_nrmse_true", "prediction_nrmse_estimate",
                "theta2_irregularity", "torque_chatter", "diverged"):
        assert all(key in doc["modes"][m] for m in modes), key
    for m in modes:
        header = (out / f"{m}.csv").read_text().splitlines()[0].split(",")
        assert header[0] == "time" and {"theta1", "tau1", "d_fb1", "d_true1"} <= set(header)
    for png in ("angles", "disturbance", "attractor", "metrics"):
        data = (out / f"{png}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, png
    report = (out / "report.md").read_text()
    assert all(f"![{png}]({png}.png)" in report for png in ("angles", "metrics"))


def test_cosimulated_paper_ordering_with_margins(paper_run):
    m = paper_run[1]["modes"]
    e = {k: v["theta1_rms_error"] for k, v in m.items()}
    assert e["attractor"] < 0.5 * e["estimate"]
    assert e["estimate"] < 0.2 * e["linear"]
    assert e["none"] > 5 * e["estimate"]
    assert m["linear"]["torque_chatter"] > 1.5
    assert m["estimate"]["torque_chatter"] < 0.2 and m["attractor"]["torque_chatter"] < 0.2
    assert not any(v["diverged"] for v in m.values())
    # the fed-back value of the attractor predictor is closer to the true disturbance than
    # the one-sample-late estimate: the claim of the paper, on the plant's own accelerations
    assert m["attractor"]["prediction_nrmse_true"] < 0.5 * m["estimate"]["prediction_nrmse_true"]


def test_cosimulation_matches_the_reference_engine_where_the_loop_is_smooth(dist, tmp_path):
    """estimate and attractor through the FMUs equal the plain-Python loop (same metrics to
    1e-6 relative); attractor_literal is not compared: its nearest-neighbour expansion is
    discontinuous, and rounding-level differences between the C and the Python plant change
    its trajectory (README, "Results")."""
    sc = load_scenario("paper", ["scenario.t_end=20.0", "scenario.metrics_from=10.0",
                                 'scenario.modes=["estimate", "attractor"]'])
    h = run_scenario(sc, tmp_path / "h", engine="harness", dist=dist, progress=False)
    r = run_scenario(sc, tmp_path / "r", engine="reference", dist=dist, progress=False)
    for mode in ("estimate", "attractor"):
        for key in ("theta1_rms_error", "prediction_nrmse_true", "torque_chatter"):
            assert h["modes"][mode][key] == pytest.approx(r["modes"][mode][key], rel=1e-6), (mode, key)


def test_negative_control_low_cutoff_through_the_fmus(dist, tmp_path):
    """At g = 50 rad/s (g Ts = 0.5) the one-sample delay costs little: linear and attractor
    agree within 10%, so a metric that always favours the attractor would fail here."""
    sc = load_scenario("paper", ["controller.dob_cutoff=50.0", 'scenario.modes=["linear", "attractor"]'])
    doc = run_scenario(sc, tmp_path, engine="harness", dist=dist, progress=False)
    lin, att = (doc["modes"][k]["theta1_rms_error"] for k in ("linear", "attractor"))
    assert abs(lin - att) < 0.1 * max(lin, att)
    assert not doc["errors"]


def test_validate_passes_on_the_built_folder(dist):
    checks = validate_dist(dist)
    assert all(c.ok for c in checks), [c.line() for c in checks if not c.ok]
    kinds = {(c.path.name, c.kind) for c in checks}
    assert ("DoublePendulum.fmu", "smoke ModelExchange") in kinds
    assert ("AttractorDOB.fmu", "smoke CoSimulation") in kinds
    assert ("ClosedLoop.ssp", "SSD") in kinds


def test_validate_fails_on_a_plant_whose_default_is_refused(dist, tmp_path, capsys):
    """A plant FMU whose modelDescription says m1 = -1: fmpy's validator accepts the file,
    the smoke run must not (the FMU refuses the value at initialisation)."""
    bad = tmp_path / "bad"
    bad.mkdir()
    src = dist / "DoublePendulum.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad / src.name, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                i = text.index('name="m1"')
                j = text.index('start="', i) + len('start="')
                k = text.index('"', j)
                data = (text[:j] + "-1" + text[k:]).encode()
            zout.writestr(item, data)
    rc = cli_main(["validate", "--dist", str(bad)])
    out = capsys.readouterr().out
    assert rc == 1
    assert "FAIL DoublePendulum.fmu" in out and "smoke" in out


def test_validate_on_an_empty_folder_says_to_build(tmp_path, capsys):
    assert cli_main(["validate", "--dist", str(tmp_path)]) == 1
    assert "attractor-dob build" in capsys.readouterr().out


@pytest.mark.parametrize("sets, key", [
    (["controller.qq=3"], "controller.qq"),
    (["controller.q=3.5"], "controller.q"),
    (["controller.tau=0.083"], "tau"),
    (["scenario.t_end=-1"], "scenario.t_end"),
    (["plant.m1=-2"], "m1"),
    (["scenario.master=parallel"], "scenario.master"),
    (["controller.predictor=magic"], "predictor"),
])
def test_bad_set_values_fail_before_any_fmu_is_loaded(tmp_path, capsys, sets, key):
    """`run` refuses before touching dist/ (an empty folder here: loading would fail
    differently), naming the key."""
    args = ["run", "paper", "--out", str(tmp_path / "o"), "--dist", str(tmp_path)]
    for s in sets:
        args += ["--set", s]
    assert cli_main(args) == 2
    err = capsys.readouterr().err
    assert key in err
    assert not (tmp_path / "o").exists()


def test_bad_scenario_file_names_the_key(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[scenario]\nname = "x"\nt_end = "long"\n')
    with pytest.raises(ScenarioError, match="scenario.t_end"):
        load_scenario(str(f))
    f.write_text('[scenario]\nname = "x"\n[controler]\nq = 3\n')
    with pytest.raises(ScenarioError, match="controler"):
        load_scenario(str(f))


def test_friction_scenario_keeps_the_ordering(dist, tmp_path):
    """Coulomb friction (0.5 / 0.05 N m, tanh-smoothed) is part of the disturbance the
    predictor learns: the attractor predictor still halves the DOB's error."""
    sc = load_scenario("friction", ['scenario.modes=["estimate", "attractor"]'])
    doc = run_scenario(sc, tmp_path, engine="harness", dist=dist, progress=False)
    e = {k: v["theta1_rms_error"] for k, v in doc["modes"].items()}
    assert e["attractor"] < 0.5 * e["estimate"]
    assert sc.plant["fc1"] > 0 and sc.plant["fc2"] > 0
