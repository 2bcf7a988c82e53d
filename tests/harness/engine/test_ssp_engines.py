"""ClosedLoop.ssp: its structure against harness.engine.connections, and the same closed loop run in
Jacobi order by the harness, by fmpy's SSP runner and by OSP libcosim."""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from harness.engine.connections import COMPONENTS, CONNECTIONS, RECORDED
from harness.engine.master import CosimSession
from harness.engine.ssp import SSP_NAME, paper_parameters
from support.engine_runs import engine_runs

pytestmark = [pytest.mark.fmu, pytest.mark.interop]

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
T_END = 60.0
TOL = 1e-9


@pytest.fixture(scope="module")
def ssd(dist):
    with zipfile.ZipFile(dist / SSP_NAME) as z:
        return ET.fromstring(z.read("SystemStructure.ssd"))


@pytest.fixture(scope="module")
def harness_jacobi(dist):
    c, p, exp = paper_parameters()
    with CosimSession(dist) as s:
        r = s.run(c, p, t_end=T_END, master="jacobi", comm_divisor=round(c["Ts"] / exp["step"]))
    assert r.error is None
    return r


def test_ssd_connections_are_the_masters(ssd):
    got = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
           for c in ssd.iter(f"{SSD}Connection")}
    want = {(c.start_element, c.start_connector, c.end_element, c.end_connector) for c in CONNECTIONS}
    assert got == want and len(got) == 6


def test_ssd_components_connectors_parameters_and_experiment(ssd, dist):
    comps = {c.get("name"): c for c in ssd.iter(f"{SSD}Component")}
    assert set(comps) == {c.name for c in COMPONENTS}
    with zipfile.ZipFile(dist / SSP_NAME) as z:
        for c in COMPONENTS:
            assert comps[c.name].get("source") == f"resources/{c.fmu}"
            assert z.read(f"resources/{c.fmu}") == (dist / c.fmu).read_bytes()
    for comp, outs in RECORDED.items():
        kinds = {k.get("name"): k.get("kind") for k in comps[comp].iter(f"{SSD}Connector")}
        assert all(kinds.get(n) == "output" for n, _ in outs), comp
    ctrl, plant, exp = paper_parameters()
    for comp, values in (("controller", ctrl), ("plant", plant)):
        params = {}
        for p in comps[comp].iter(f"{SSV}Parameter"):
            (v,) = list(p)
            params[p.get("name")] = v.get("value")
        assert set(params) == set(values), comp
        for k, v in values.items():
            if isinstance(v, str):
                assert params[k] == v
            else:
                assert float(params[k]) == pytest.approx(float(v), rel=0, abs=0), k
    assert ctrl["predictor"] == "attractor" and ctrl["Ts"] == 0.01 and plant["Jm1"] == 0.5
    de = ssd.find(f"{SSD}DefaultExperiment")
    assert float(de.get("stopTime")) == exp["t_end"] == 60.0


def test_fmpy_reads_and_validates_the_ssd(dist):
    from fmpy.ssp.ssd import read_ssd
    sd = read_ssd(str(dist / SSP_NAME), validate=True)  # SSP 1.0 schema
    assert {c.name for c in sd.system.elements} == {"plant", "controller"}


def _agree(name, got, want, columns):
    assert len(got["time"]) == len(want["time"]) == int(round(T_END / 0.01)), name
    worst = {}
    for k in columns:
        worst[k] = float(np.max(np.abs(np.asarray(got[k], dtype=float) - want[k])))
    assert worst["theta1"] < TOL and worst["theta2"] < TOL, (name, worst)
    assert max(worst.values()) < 1e-6, (name, worst)


def test_fmpy_ssp_runner_agrees_with_the_harness_jacobi(dist, harness_jacobi):
    from harness.engine.ssp_runners import run_ssp_fmpy
    _, _, exp = paper_parameters()
    r = run_ssp_fmpy(dist / SSP_NAME, T_END, exp["step"])
    _agree("fmpy", r, harness_jacobi, list(r))
    assert "predictor_ready" in r and r["predictor_ready"][-1] == 1.0


def test_libcosim_agrees_with_the_harness_jacobi(dist, harness_jacobi):
    pytest.importorskip("libcosimpy")
    from harness.engine.ssp_runners import run_ssp_libcosim
    _, _, exp = paper_parameters()
    r = run_ssp_libcosim(dist / SSP_NAME, T_END, exp["step"])
    _agree("libcosim", r, harness_jacobi, list(r))
    assert "tau1" in r and "d_true1" in r


def test_the_jacobi_run_is_not_the_gauss_seidel_run(dist, harness_jacobi):
    """The engines' agreement is with the Jacobi loop; the sampled (GS) loop differs."""
    c, p, _ = paper_parameters()
    with CosimSession(dist) as s:
        gs = s.run(c, p, t_end=5.0)
    n = len(gs["time"])
    assert np.max(np.abs(gs["theta1"] - harness_jacobi["theta1"][:n])) > 1e-4


def test_libcosim_takes_the_step_from_the_ssd(dist):
    """Without a step size libcosim uses the SSD's OSP FixedStepAlgorithm annotation (Ts / 10)."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    ex = CosimExecution.from_ssp_file(str(dist / SSP_NAME))
    assert ex.num_slaves() == 2
    assert ex.step(3)
    assert ex.status().current_time == 3 * 1_000_000  # ns


def test_engines_agree_at_a_communication_step_of_half_Ts(dist):
    pytest.importorskip("libcosimpy")
    from harness.engine.ssp_runners import run_ssp_fmpy, run_ssp_libcosim
    c, p, _ = paper_parameters()
    T = 5.0
    with CosimSession(dist) as s:
        h = s.run(c, p, t_end=T, master="jacobi", comm_divisor=2)
        one = s.run(c, p, t_end=T, master="jacobi", comm_divisor=1)
    f = run_ssp_fmpy(dist / SSP_NAME, T, c["Ts"] / 2)
    lc = run_ssp_libcosim(dist / SSP_NAME, T, c["Ts"] / 2)
    for name, r in (("fmpy", f), ("libcosim", lc)):
        assert len(r["time"]) == 500, name
        for k in ("theta1", "theta2"):
            assert np.max(np.abs(r[k] - h[k])) < TOL, (name, k)
        assert np.max(np.abs(r["d_true1"] - h["d_true1"])) < 1e-6, name
    assert np.max(np.abs(h["theta1"] - one["theta1"])) > 1e-6  # the step did change the loop



def test_an_ssp_engine_runs_each_mode_with_its_values(dist, tmp_path):
    """`run --engine fmpy-ssp|libcosim`: one SSP per run with that run's values."""
    pytest.importorskip("libcosimpy")
    from harness.engine.ssp_runners import EngineError, run_ssp_fmpy
    from harness.scenario.scenarios import load_scenario
    from harness.engine.ssp import write_ssp_for
    sc = load_scenario("paper", ["scenario.t_end=3.0", "scenario.metrics_from=1.0",
                                 "scenario.master=jacobi"])  # both tools refuse gauss-seidel
    runs = {m: (c, p) for _, m, c, p in sc.runs()}
    c, p = runs["linear"]  # predictor = "linear": a String fmpy's runner cannot set itself
    with CosimSession(dist) as s:
        h = s.run(c, p, t_end=sc.t_end, master="jacobi", x0=sc.x0)
    for engine in ("fmpy-ssp", "libcosim"):
        r = engine_runs(engine, sc, dist)(c, p)
        assert r.error is None, engine
        assert np.max(np.abs(r["theta1"] - h["theta1"])) < TOL, engine
    # without the shim, fmpy's runner refuses rather than silently running another mode
    path = write_ssp_for(tmp_path / "linear.ssp", dist, c, p, t_end=1.0, step=0.01)
    with pytest.raises(EngineError, match="String"):
        run_ssp_fmpy(path, 1.0, 0.01)
    bad = engine_runs("libcosim", sc, dist)(runs["attractor"][0], dict(p, omega_max=0.5))
    assert bad.error and "omega_max" in bad.error and "t = " in bad.error
