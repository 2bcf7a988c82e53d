"""One run object and one engine interface (harness/scenario/runspec.py, harness/engine/__init__.py): what
``Scenario.runs()`` yields, the one place x0 and solver_step meet the plant table, and
``make_engine(name, dist).run(spec)`` for the four engines, cross-checked against the loops they
wrap."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dobcore.fmu.variables import params_from_values
from harness.engine import ENGINES, EngineError, make_engine
from harness.engine.record import COLUMNS
from harness.engine.reference import run_reference_loop
from harness.scenario.runspec import RunSpec, fold_plant, spec_of
from harness.scenario.scenarios import load_scenario, plant_params

SHORT = ["scenario.t_end=2.0", "scenario.metrics_from=1.0"]


def test_each_run_of_ts_sweep_carries_its_own_sample_time_and_lag():
    sc = load_scenario("ts-sweep", SHORT)
    specs = list(sc.runs())
    assert len(specs) == len(sc.variants) * len(sc.modes)
    for spec in specs:
        var = next(v for v in sc.variants if v.label == spec.label)
        assert spec.key == f"{var.label}/{spec.mode}"
        assert spec.Ts == var.controller["Ts"] and spec.tau == sc.controller["tau"]
        assert spec.lag == round(sc.controller["tau"] / var.controller["Ts"])
        assert spec.q == sc.controller["q"] and spec.controller["predictor"] == spec.mode
        assert spec.samples == round(sc.t_end / spec.Ts)
        assert (spec.t_end, spec.metrics_from, spec.master, spec.comm_divisor) == \
            (sc.t_end, sc.metrics_from, sc.master, sc.comm_divisor)
    assert sorted({s.lag for s in specs}) == [4, 8, 16, 80]


def test_a_spec_folds_x0_and_solver_step_into_the_plant_and_is_frozen():
    sc = load_scenario("paper", SHORT + ["scenario.x0=[0.1, 0.0, 0.0, -0.2]",
                                         "scenario.solver_step=0.0005", "plant.b2=0.3"])
    spec = next(iter(sc.runs()))
    assert spec.plant == {"theta1_0": 0.1, "theta2_0": 0.0, "omega1_0": 0.0, "omega2_0": -0.2,
                          "solver_step": 0.0005, **sc.plant}
    assert spec.plant["b2"] == 0.3
    assert spec.x0 == (0.1, 0.0, 0.0, -0.2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.t_end = 3.0
    # the older tuple view of runs()
    label, mode, ctrl, plant = spec
    assert (label, mode, ctrl, plant) == ("", sc.modes[0], spec.controller, spec.plant)
    assert spec[2] is spec.controller and len(spec) == 4
    # Ts, tau, q follow a replaced controller
    other = spec.replace(controller=dict(spec.controller, Ts=0.002, tau=0.01))
    assert (other.Ts, other.tau, other.lag) == (0.002, 0.01, 5)


def test_the_plant_table_wins_over_x0_and_solver_step():
    assert fold_plant({"theta1_0": 0.5}, (0.1, 0.2, 0.3, 0.4), 1e-3) == \
        {"theta1_0": 0.5, "theta2_0": 0.2, "omega1_0": 0.3, "omega2_0": 0.4, "solver_step": 1e-3}
    assert fold_plant({"m1": 2.0}) == {"m1": 2.0}          # None: the FMU's start values
    with pytest.raises(ValueError, match="four numbers"):
        fold_plant({}, (0.0, 0.0))
    sc = load_scenario("paper", SHORT)
    spec = spec_of(sc, {"Ts": 0.01}, {"theta2_0": 0.3})
    assert spec.plant["theta2_0"] == 0.3 and spec.plant["solver_step"] == sc.solver_step


def test_make_engine_knows_the_four_engines_and_refuses_another():
    assert set(ENGINES) == {"harness", "reference", "fmpy-ssp", "libcosim"}
    for name in ENGINES:
        e = make_engine(name, "somewhere")
        assert e.name == name and str(e.dist) == "somewhere" and ENGINES[name].dist is None
    with pytest.raises(EngineError, match="engine 'fmpy'.*allowed harness, reference, fmpy-ssp, libcosim"):
        make_engine("fmpy")


def test_the_reference_engine_runs_the_reference_loop_with_the_spec_values():
    sc = load_scenario("paper", SHORT + ["scenario.x0=[0.05, 0.0, 0.0, 0.0]",
                                         "scenario.solver_step=0.0005"])
    spec = next(s for s in sc.runs() if s.mode == "attractor")
    res = make_engine("reference").run(spec)
    direct = run_reference_loop(params_from_values(spec.controller), plant_params(spec.plant),
                                t_end=2.0, solver_step=0.0005, x0=(0.05, 0.0, 0.0, 0.0))
    assert res.spec is spec and res.auto_embedding is None and res.error is None
    for c in COLUMNS:
        assert np.array_equal(res[c], direct[c], equal_nan=True), c
    assert res["theta1"][0] == 0.05


def test_the_harness_engine_matches_the_session_and_the_reference_loop(dist):
    """make_engine("harness") on the FMUs gives the session's record (same calls), and at
    Gauss-Seidel, one step per sample, the reference loop's within the FMU's solver tolerance."""
    from harness.engine.master import CosimSession
    sc = load_scenario("paper", SHORT)
    spec = next(s for s in sc.runs() if s.mode == "attractor")
    h = make_engine("harness", dist).run(spec)
    with CosimSession(dist) as s:
        direct = s.run(spec.controller, {}, t_end=spec.t_end, x0=sc.x0, solver_step=sc.solver_step)
    r = make_engine("reference").run(spec)
    assert h.error is None and h.spec is spec
    for c in COLUMNS:
        assert np.array_equal(h[c], direct[c], equal_nan=True), c
    assert np.max(np.abs(h["theta1"] - r["theta1"])) < 1e-9


def test_the_ssp_engines_refuse_a_spec_they_cannot_run(dist):
    sc = load_scenario("paper", SHORT)           # gauss-seidel
    spec = next(iter(sc.runs()))
    for name in ("fmpy-ssp", "libcosim"):
        with pytest.raises(EngineError, match="cannot run master = 'gauss-seidel'"):
            make_engine(name, dist).run(spec)
    noisy = spec.replace(master="jacobi", noise={"theta_sigma": 1e-3})
    with pytest.raises(EngineError, match="measurement noise"):
        make_engine("libcosim", dist).run(noisy)


def test_runspec_is_importable_from_scenarios():
    from harness.scenario import scenarios
    assert scenarios.RunSpec is RunSpec
