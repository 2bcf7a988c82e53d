"""What the SSP engines record and refuse: their master, libcosim's Booleans, their temporary folders,
and the communication step ``dist/ClosedLoop.ssp`` carries."""
from __future__ import annotations

import json
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from harness.engine import EngineError
from harness.engine.ssp import SSP_NAME, paper_parameters
from support.engine_runs import engine_runs

pytestmark = [pytest.mark.fmu, pytest.mark.interop]

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"


def _scenario(*sets):
    from harness.scenario.scenarios import load_scenario
    return load_scenario("paper", ["scenario.t_end=3.0", "scenario.metrics_from=1.0", *sets])


def _attractor(sc):
    return next((c, p) for _, m, c, p in sc.runs() if m == "attractor")



# -- master: what each engine is, what it refuses, what the run records ------------------------------

def test_each_engine_states_its_master_and_refuses_what_it_cannot_honour():
    from harness.engine import ENGINES
    assert ENGINES["fmpy-ssp"].masters == ENGINES["libcosim"].masters == ("jacobi",)
    for name in ("fmpy-ssp", "libcosim"):
        ENGINES[name].check_master("jacobi", 10)
        with pytest.raises(EngineError, match=rf"engine '{name}' cannot run master = 'gauss-seidel'.*"
                                              r"supports master = 'jacobi' only"):
            ENGINES[name].check_master("gauss-seidel", 1)
    ref = ENGINES["reference"]
    ref.check_master("gauss-seidel", 1)
    with pytest.raises(EngineError, match="engine 'reference' cannot run master = 'jacobi'.*'gauss-seidel' only"):
        ref.check_master("jacobi", 1)
    with pytest.raises(EngineError, match="engine 'reference' cannot run comm_divisor = 10.*comm_divisor = 1 only"):
        ref.check_master("gauss-seidel", 10)
    for master in ("gauss-seidel", "jacobi"):
        ENGINES["harness"].check_master(master, 7)
    # what is recorded: the master that ran, and what was asked when it differs
    assert ENGINES["libcosim"].master_record("jacobi", 10)["ordering"] == "jacobi"
    rec = ref.master_record("jacobi", 4)
    assert (rec["ordering"], rec["comm_divisor"]) == ("gauss-seidel", 1)
    assert rec["requested"] == {"ordering": "jacobi", "comm_divisor": 4}


def test_the_ssp_engines_refuse_a_gauss_seidel_scenario(dist):
    sc = _scenario()
    assert sc.master == "gauss-seidel"  # the paper scenario's default
    for name in ("fmpy-ssp", "libcosim"):
        with pytest.raises(EngineError, match=f"engine '{name}' cannot run master = 'gauss-seidel'"):
            engine_runs(name, sc, dist)


def test_metrics_json_and_report_name_the_master_that_ran(dist, tmp_path):
    from harness.pipeline import run_scenario
    sc = _scenario("scenario.master=jacobi", "scenario.comm_divisor=10", 'scenario.modes=["attractor"]')
    doc = run_scenario(sc, tmp_path / "f", engine="fmpy-ssp", dist=dist, progress=False)
    on_disk = json.loads((tmp_path / "f" / "metrics.json").read_text())
    for d in (doc, on_disk):
        assert d["master"]["ordering"] == "jacobi" and d["master"]["comm_divisor"] == 10
        assert "requested" not in d["master"]
    report = (tmp_path / "f" / "report.md").read_text()
    assert "master: `jacobi`, 10 communication step(s)" in report and "gauss-seidel" not in report.split("\n")[2]
    assert not doc["modes"]["attractor"]["diverged"]
    # the reference engine is its own sampled loop: run_scenario refuses an option it would ignore
    sc = _scenario("scenario.master=jacobi", 'scenario.modes=["none"]')
    with pytest.raises(EngineError, match="engine 'reference' cannot run master = 'jacobi'"):
        run_scenario(sc, tmp_path / "r", engine="reference", dist=dist, progress=False)
    assert not (tmp_path / "r").exists()


# -- libcosim's Booleans and the divergence check ----------------------------------------------------

def test_libcosim_records_predictor_ready_as_a_boolean_and_does_not_diverge(dist):
    pytest.importorskip("libcosimpy")
    from harness.engine.ssp_runners import run_ssp_libcosim
    from harness.engine.master import CosimSession
    from harness.report.metrics import compute_metrics
    sc = _scenario("scenario.master=jacobi", "scenario.comm_divisor=2")
    c, p = _attractor(sc)
    r = engine_runs("libcosim", sc, dist)(c, p)
    assert r.error is None
    ready = r["predictor_ready"]
    assert np.all(np.isin(ready, (0.0, 1.0))) and ready[0] == 0.0 and ready[-1] == 1.0
    with CosimSession(dist) as s:
        h = s.run(c, p, t_end=sc.t_end, master="jacobi", comm_divisor=2, x0=sc.x0)
    assert np.array_equal(ready, h["predictor_ready"])
    m = compute_metrics(r.data, metrics_from=sc.metrics_from, t_end=sc.t_end, ref_freq=0.7, tau_max=30.0)
    assert m["diverged"] is False
    # the SSP's own record (no step given: the SSP's step), Booleans included
    full = run_ssp_libcosim(dist / SSP_NAME, 1.0)
    assert "predictor_ready" in full and np.all(np.isfinite(full["predictor_ready"]))


def test_a_genuinely_diverged_libcosim_run_is_still_detected(dist):
    pytest.importorskip("libcosimpy")
    from harness.report.metrics import compute_metrics
    sc = _scenario("scenario.master=jacobi")
    c, p = _attractor(sc)
    bad = engine_runs("libcosim", sc, dist)(c, dict(p, omega_max=0.5))  # the plant blows up
    assert bad.error and "omega_max" in bad.error
    kw = dict(metrics_from=sc.metrics_from, t_end=sc.t_end, ref_freq=0.7, tau_max=30.0)
    assert compute_metrics(bad.data, error=bad.error, **kw)["diverged"] is True
    good = engine_runs("libcosim", sc, dist)(c, p)
    data = {k: np.array(v, dtype=float) for k, v in good.data.items()}
    assert compute_metrics(data, **kw)["diverged"] is False
    data["theta1"][len(data["theta1"]) // 2:] = np.nan  # a non-finite state, no error
    assert compute_metrics(data, **kw)["diverged"] is True
    short = {k: v[: len(v) // 2] for k, v in good.data.items()}  # a record that stopped early
    assert compute_metrics(short, **kw)["diverged"] is True


# -- temporary folders ------------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ["fmpy-ssp", "libcosim"])
def test_an_engine_run_leaves_no_temporary_folder(engine, dist, tmp_path, monkeypatch):
    if engine == "libcosim":
        pytest.importorskip("libcosimpy")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    assert tempfile.gettempdir() == str(tmp)
    sc = _scenario("scenario.master=jacobi", "scenario.t_end=1.0", "scenario.metrics_from=0.5")
    c, p = _attractor(sc)
    before = sorted(os.listdir(tmp))
    run = engine_runs(engine, sc, dist)
    assert run(c, p).error is None
    bad = run(c, dict(p, omega_max=0.5))  # a failed run cleans up too
    assert bad.error
    assert sorted(os.listdir(tmp)) == before


# -- the SSP's communication step --------------------------------------------------------------------

def test_the_ssp_carries_a_communication_step_of_Ts_over_10_and_says_why(dist):
    from harness.engine.ssp_runners import ssp_step
    c, _, _ = paper_parameters()
    Ts = c["Ts"]
    with zipfile.ZipFile(dist / SSP_NAME) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    de = root.find(f"{SSD}DefaultExperiment")
    (fixed,) = [e for e in de.iter() if e.tag.endswith("}FixedStepAlgorithm")]
    assert float(fixed.get("baseStepSize")) == pytest.approx(Ts / 10, rel=1e-12)
    assert ssp_step(dist / SSP_NAME) == pytest.approx(Ts / 10, rel=1e-12)
    (why,) = [e for e in de.iter() if e.tag.endswith("}CommunicationStep")]
    assert float(why.get("stepsPerSample")) == 10 and "Jacobi" in why.get("reason")


def test_fmpy_ssp_at_the_ssps_step_does_not_saturate_the_torque(dist, tmp_path):
    """The paper loop through fmpy's SSP runner at the SSP's own step; at Ts it saturates."""
    from dobcore.fmu.variables import BY_NAME
    from harness.engine.ssp_runners import run_ssp_fmpy
    from harness.engine.ssp import write_ssp_for
    c, p, _ = paper_parameters()
    tau_max = float(c.get("tau_max1", BY_NAME["tau_max1"].start))
    r = run_ssp_fmpy(dist / SSP_NAME, 5.0)  # step: the SSP's (Ts / 10)
    below = np.abs(r["tau1"]) < tau_max * (1 - 1e-9)
    assert len(r["time"]) == 500 and below.mean() >= 0.99, below.mean()
    at_Ts = write_ssp_for(tmp_path / "Ts.ssp", dist, c, p, t_end=5.0, step=c["Ts"])
    r = run_ssp_fmpy(at_Ts, 5.0)
    assert (np.abs(r["tau1"]) < tau_max * (1 - 1e-9)).mean() < 0.9  # the delay of one sample
