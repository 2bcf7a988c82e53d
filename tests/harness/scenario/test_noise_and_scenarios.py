"""Measurement noise and the external disturbance in the loops, the scenarios that use them, and
the metrics of the learning window.

- noise: the same draws, added the same way, in the harness's Python and C loops (bit for bit,
  both orderings, one and two communication steps a sample) and in the reference loop (its
  inputs = its state + the draws, bit for bit; the run itself as close as the FMUs' is without
  noise); the same seed gives the same controller inputs, another seed others; zero sigmas (and
  a zero d_ext) change nothing, bit for bit;
- the SSP engines refuse noise and a disturbance (the engine's check, the command line);
- the scenario tables are checked; a disturbance file must cover the run;
- chaos: its largest Lyapunov exponent estimate (two runs, theta2(0) 1e-9 apart) is positive,
  the paper scenario's is not;
- the metrics of the learning window and predictor_helps_from on constructed records, and
  present in a run's metrics.json.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dobcore.fmu.variables import params_from_values
from harness.scenario import disturbances as D
from harness.engine.record import COLUMNS, DISTURBANCE_COLUMNS, NOISE_COLUMNS
from harness.engine.reference import run_reference_loop
from harness.scenario.scenarios import ScenarioError, load_scenario, plant_params

NOISE = D.MeasurementNoise(theta_sigma=2e-4, omega_sigma=0.01, seed=5)
T = 10.0


def _same(a, b) -> bool:
    return list(a.data) == list(b.data) and all(
        np.array_equal(a[k], b[k], equal_nan=True) for k in a.data)


# ---------------------------------------------------------------------------------------------
# Noise and disturbance in the loops
# ---------------------------------------------------------------------------------------------
def test_the_draws_are_seeded_per_sample_and_per_channel():
    d = NOISE.draws(100)
    assert d.shape == (100, 4)
    z = np.random.default_rng(5).standard_normal((100, 4))
    np.testing.assert_array_equal(d, z * [2e-4, 2e-4, 0.01, 0.01])
    np.testing.assert_array_equal(NOISE.draws(300)[:100], d)         # a longer run extends it
    assert not np.array_equal(D.MeasurementNoise(2e-4, 0.01, 6).draws(100), d)
    cols = NOISE.for_outputs(100, ["omega2", "theta1", "alpha1"])
    np.testing.assert_array_equal(cols[:, 0], d[:, 3])
    np.testing.assert_array_equal(cols[:, 1], d[:, 0])
    assert np.all(cols[:, 2] == 0.0)
    assert not D.MeasurementNoise(0.0, 0.0, 3).active and NOISE.active


@pytest.mark.fmu
@pytest.mark.parametrize("master, M", [("gauss-seidel", 1), ("gauss-seidel", 2), ("jacobi", 2)])
def test_noise_and_d_ext_are_applied_identically_by_the_c_and_the_python_loop(session, paper, master, M):
    sc, runs = paper
    c, p = runs["attractor"]
    dist = D.chaotic_series("lorenz", t_end=T, rms=1.0, time_scale=1.0, seed=2)
    kw = dict(t_end=T, master=master, comm_divisor=M, x0=sc.x0, noise=NOISE, disturbance=dist)
    a = session.run(c, p, loop="python", **kw)
    b = session.run(c, p, loop="compiled", **kw)
    assert a.error is None and b.error is None
    assert list(a.data) == list(COLUMNS) + list(DISTURBANCE_COLUMNS) + list(NOISE_COLUMNS)
    assert _same(a, b)
    # what the controller read at t_k: the true outputs plus the draw of sample k, bit for bit
    draws = NOISE.draws(len(a["time"]))
    for j, name in enumerate(D.MEASURED):
        np.testing.assert_array_equal(a[f"{name}_meas"], a[name] + draws[:, j])
    # the d_ext record: the sample's mean of the series at its communication points
    t = D.communication_times(len(a["time"]), M, c["Ts"])
    np.testing.assert_allclose(a["d_ext1"], dist.at(t)[:, 0].reshape(-1, M).mean(axis=1),
                               rtol=0, atol=1e-15)


@pytest.mark.fmu
def test_the_reference_loop_applies_the_same_noise_and_d_ext(session, paper):
    sc, runs = paper
    c, p = runs["attractor"]
    dist = D.chaotic_series("mackey-glass", t_end=T, rms=1.0, time_scale=0.02, seed=1)
    ref = run_reference_loop(params_from_values(c), plant_params(p), t_end=T, x0=sc.x0,
                             noise=NOISE, disturbance=dist)
    fmu = session.run(c, p, t_end=T, x0=sc.x0, noise=NOISE, disturbance=dist)
    assert ref.error is None and list(ref.data) == list(fmu.data)
    draws = NOISE.draws(len(ref["time"]))
    for j, name in enumerate(D.MEASURED):   # the same inputs, computed the same way
        np.testing.assert_array_equal(ref[f"{name}_meas"], ref[name] + draws[:, j])
    np.testing.assert_array_equal(ref["d_ext1"], fmu["d_ext1"])
    np.testing.assert_array_equal(ref["d_ext1"], dist.at(np.arange(len(ref["time"])) * c["Ts"])[:, 0])
    # and the same run: as close as the FMUs follow the reference loop without noise
    for name in ("theta1", "theta2", "theta1_meas", "omega1_meas"):
        assert np.max(np.abs(ref[name] - fmu[name])) < 1e-9, name
    assert np.max(np.abs(ref["tau1"] - fmu["tau1"])) < 1e-6
    # the disturbance did reach the plant and the noise the controller
    plain = session.run(c, p, t_end=T, x0=sc.x0)
    assert np.max(np.abs(plain["theta1"] - fmu["theta1"])) > 1e-5


@pytest.mark.fmu
def test_the_same_seed_gives_the_same_controller_inputs_and_another_seed_others(session, paper):
    sc, runs = paper
    c, p = runs["estimate"]
    a = session.run(c, p, t_end=5.0, x0=sc.x0, noise=NOISE)
    b = session.run(c, p, t_end=5.0, x0=sc.x0, noise=NOISE)
    other = session.run(c, p, t_end=5.0, x0=sc.x0, noise=D.MeasurementNoise(2e-4, 0.01, seed=6))
    assert _same(a, b)
    assert not np.array_equal(a["omega1_meas"], other["omega1_meas"])


@pytest.mark.fmu
@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_zero_sigma_and_zero_d_ext_change_nothing(session, paper, loop):
    sc, runs = paper
    c, p = runs["attractor"]
    plain = session.run(c, p, t_end=T, x0=sc.x0, loop=loop)
    zero = session.run(c, p, t_end=T, x0=sc.x0, loop=loop, noise=D.MeasurementNoise(0.0, 0.0, 9))
    assert _same(plain, zero) and list(zero.data) == list(COLUMNS)
    flat = session.run(c, p, t_end=T, x0=sc.x0, loop=loop,
                       disturbance=D.from_arrays([0.0, 100.0], [0.0, 0.0]))
    assert all(np.array_equal(plain[k], flat[k]) for k in COLUMNS)   # d_ext = 0 as before
    assert np.all(flat["d_ext1"] == 0.0)
    ref = run_reference_loop(params_from_values(c), plant_params(p), t_end=T, x0=sc.x0)
    ref0 = run_reference_loop(params_from_values(c), plant_params(p), t_end=T, x0=sc.x0,
                              noise=D.MeasurementNoise(0.0, 0.0, 9))
    assert _same(ref, ref0)


def test_a_zero_sigma_scenario_is_a_scenario_without_noise():
    sc = load_scenario("paper", ["noise.theta_sigma=0.0", "noise.omega_sigma=0.0", "noise.seed=4"])
    assert D.loop_inputs(sc) == {"noise": None, "disturbance": None}
    assert not D.has_inputs(sc) and D.has_inputs(load_scenario("noise"))


@pytest.mark.fmu
def test_a_disturbance_that_does_not_cover_the_run_or_an_old_plant_is_refused_before_running(session, paper):
    sc, runs = paper
    c, p = runs["estimate"]
    short = D.from_arrays([0.0, 4.0], [1.0, 1.0])
    with pytest.raises(D.DisturbanceError, match="covers \\[0, 4\\] s"):
        session.run(c, p, t_end=5.0, x0=sc.x0, disturbance=short)


# ---------------------------------------------------------------------------------------------
# Engines that cannot
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("engine", ["fmpy-ssp", "libcosim"])
@pytest.mark.parametrize("name, what", [("noise", "measurement noise"),
                                        ("external", "an external disturbance")])
def test_the_ssp_engines_refuse_noise_and_a_disturbance(engine, name, what, tmp_path):
    from harness.engine import ENGINES, EngineError, make_engine
    sc = load_scenario(name, ["scenario.master=jacobi"])
    with pytest.raises(EngineError, match=f"engine '{engine}' cannot apply {what}.*--engine harness"):
        ENGINES[engine].check_inputs(sc)
    with pytest.raises(EngineError, match=f"engine '{engine}' cannot apply"):
        make_engine(engine, tmp_path).check(sc)        # before any work: no FMU needed
    for ok in ("harness", "reference"):
        ENGINES[ok].check_inputs(sc)
    ENGINES[engine].check_inputs(load_scenario("paper"))


@pytest.mark.fmu
def test_the_command_line_refuses_an_ssp_engine_with_noise(dist, tmp_path, capsys):
    from harness.cli import main
    rc = main(["run", "noise", "--engine", "libcosim", "--out", str(tmp_path / "o"), "--dist", str(dist)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "engine 'libcosim' cannot apply measurement noise" in err[0]
    assert not (tmp_path / "o" / "metrics.json").exists()


# ---------------------------------------------------------------------------------------------
# Scenario tables
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sets, fragment", [
    (["noise.omega_sigma=-0.1"], "noise.omega_sigma = -0.1: a standard deviation \\(rad/s\\) is >= 0"),
    (["noise.sigma=0.1"], "noise.sigma: unknown key"),
    (["noise.seed=1.5"], "noise.seed = 1.5: a whole number"),
    (["noise.theta_sigma=\"a\""], "noise.theta_sigma = 'a': a finite number"),
    (["disturbance.source=\"henon\""], "disturbance.source = 'henon': allowed none, file, lorenz"),
    (["disturbance.source=\"file\""], "needs disturbance.file"),
    (["disturbance.rms=2.0"], "disturbance.rms applies to a generated source"),
    (["disturbance.source=\"lorenz\"", "disturbance.joint=3"], "disturbance.joint = 3: 1 or 2"),
    (["disturbance.source=\"lorenz\"", "disturbance.time_scale=0.0"], "time_scale = 0.0: must be > 0"),
    (["disturbance.source=\"lorenz\"", "disturbance.file=\"x.csv\""], "disturbance.file applies to"),
    (["disturbance.file=\"/no/such/file.csv\""], "disturbance.file = '/no/such/file.csv'"),
])
def test_bad_noise_and_disturbance_settings_are_refused_naming_the_key(sets, fragment):
    with pytest.raises(ScenarioError, match=fragment):
        load_scenario("paper", sets)


def test_a_disturbance_file_scenario_is_read_and_checked_to_cover_the_run(tmp_path):
    f = tmp_path / "d.csv"
    f.write_text("t,d1,d2\n0,0,0\n30,1,0.5\n60,0,0\n")
    sc = load_scenario("paper", [f'disturbance.file="{f}"'])
    s = D.loop_inputs(sc)["disturbance"]
    np.testing.assert_array_equal(s.at([15.0, 45.0]), [[0.5, 0.25], [0.5, 0.25]])
    assert sc.settings()["disturbance"] == {"file": str(f)}
    with pytest.raises(ScenarioError, match="covers \\[0, 60\\] s, the run needs \\[0, 80\\] s"):
        load_scenario("paper", [f'disturbance.file="{f}"', "scenario.t_end=80"])
    f.write_text("t,d1\n0,0\n30,nan\n60,0\n")
    with pytest.raises(ScenarioError, match="d1 is not finite at sample 1"):
        load_scenario("paper", [f'disturbance.file="{f}"'])


def test_the_shipped_scenarios_say_what_they_are():
    chaos, noise, ext = (load_scenario(n) for n in ("chaos", "noise", "external"))
    assert chaos.plant["b2"] == 0.01 and chaos.t_end == 120.0 and chaos.metrics_from == 60.0
    assert not D.has_inputs(chaos)
    n = D.noise_of(noise)
    assert (n.theta_sigma, n.omega_sigma, n.seed) == (1e-4, 0.005, 1)
    d = D.disturbance_of(ext)
    assert d.rms()[0] == pytest.approx(2.0, rel=0.1) and np.all(d.d[:, 1] == 0.0) and "lorenz" in d.source
    assert ext.t_end == 120.0 and ext.metrics_from == 60.0


# ---------------------------------------------------------------------------------------------
# Chaos
# ---------------------------------------------------------------------------------------------
def _lyapunov(session, name, t_end=40.0, eps=1e-9):
    """Largest-Lyapunov-exponent estimate (1/s) from two runs whose theta2(0) differ by eps: the
    growth rate of the separation in (theta2, omega2 / 10) from 1e-8 to 1e-3 (its running max);
    None when it never reaches 1e-3 (with the final separation)."""
    sc = load_scenario(name, [f"scenario.t_end={t_end}", f"scenario.metrics_from={t_end / 2}"])
    (c, p), = [(c, p) for _, m, c, p in sc.runs() if m == "estimate"]
    a = session.run(c, p, t_end=t_end, x0=sc.x0)
    b = session.run(c, dict(p, theta2_0=sc.x0[1] + eps), t_end=t_end, x0=sc.x0)
    sep = np.maximum.accumulate(np.hypot(a["theta2"] - b["theta2"], 0.1 * (a["omega2"] - b["omega2"])))
    t = a["time"]
    if sep[-1] < 1e-3:
        return None, float(sep[-1])
    i0, i1 = int(np.argmax(sep > 1e-8)), int(np.argmax(sep > 1e-3))
    return math.log(sep[i1] / sep[i0]) / (t[i1] - t[i0]), float(sep[-1])


@pytest.mark.fmu
def test_the_chaos_scenario_is_chaotic_and_the_paper_scenario_is_not(session):
    lam, end = _lyapunov(session, "chaos")
    assert lam is not None and lam > 0.3, (lam, end)     # measured about 0.9 /s
    assert end > 0.1                                      # the runs part completely
    lam, end = _lyapunov(session, "paper")
    assert lam is None and end < 1e-8, (lam, end)         # the perturbation dies out


# ---------------------------------------------------------------------------------------------
# The learning window and when the predictor helps
# ---------------------------------------------------------------------------------------------
def _record(t, err, tau=None, ready_from=0.0):
    n = len(t)
    return {"time": t, "ref1": np.zeros(n), "theta1": -np.asarray(err, float),
            "tau1": np.ones(n) if tau is None else tau,
            "predictor_ready": (t >= ready_from).astype(float)}


def test_the_window_metrics_on_constructed_records():
    from harness.report.metrics import WINDOW_KEYS, window_metrics
    t = np.arange(6000) * 0.01                              # 60 s at Ts = 10 ms
    ctrl = {"Ts": 0.01, "ref_freq1": 0.7, "ref_ramp": 3.0}
    attr = np.where(t < 20.0, 2e-3, 0.5e-3)
    alternating = np.where(np.arange(6000) % 2 == 0, 1.0, -1.0)
    records = {"estimate": _record(t, np.full(6000, 1e-3)),
               "attractor": _record(t, attr, tau=alternating, ready_from=5.0),
               "linear": _record(t, np.full(6000, 2e-3)),
               "late": _record(t, np.where((t > 40) & (t < 41), 5e-3, 0.5e-3)),
               "v/estimate": _record(t, np.full(6000, 1e-3)),
               "v/attractor": _record(t, np.full(6000, 0.5e-3))}
    out = window_metrics(records, {k: ctrl for k in records}, metrics_from=30.0)
    for key, m in out.items():
        assert set(WINDOW_KEYS) <= set(m), key
        assert m["learning_from"] == 3.0 and m["steady_from"] == 30.0
    a, e = out["attractor"], out["estimate"]
    assert e["theta1_rms_error_learning"] == pytest.approx(1e-3, rel=1e-12)
    assert e["predictor_baseline"] is None and math.isnan(e["predictor_helps_from"])
    n_old, n_new = 1700, 1000                               # 3..20 s and 20..30 s
    assert a["theta1_rms_error_learning"] == pytest.approx(
        math.sqrt((n_old * 4e-6 + n_new * 0.25e-6) / (n_old + n_new)), rel=1e-12)
    assert a["theta1_max_error_learning"] == pytest.approx(2e-3)
    assert a["torque_chatter_learning"] == pytest.approx(2.0)
    assert a["predictor_ready_from"] == pytest.approx(5.0)
    # running RMS over one reference period, W = 143 samples, below 1e-3 once at most 28 of
    # them are from before 20 s: from sample 2000 + 143 - 1 - 28 = 2114 on
    assert a["predictor_baseline"] == "estimate"
    assert a["predictor_helps_from"] == pytest.approx(t[2114])
    assert math.isnan(out["linear"]["predictor_helps_from"])          # never below
    assert out["late"]["predictor_helps_from"] > 41.0                 # the last crossing counts
    assert out["v/attractor"]["predictor_baseline"] == "v/estimate"
    assert out["v/attractor"]["predictor_helps_from"] == pytest.approx(3.0 + 143 * 0.01)


def test_running_rms_and_helps_from():
    from harness.report.metrics import helps_from, running_rms
    r = running_rms([3.0, 4.0, 0.0, 0.0], 2)
    assert math.isnan(r[0]) and r[1] == pytest.approx(math.sqrt(12.5)) and r[3] == 0.0
    t = np.arange(5.0)
    assert helps_from(t, [2, 0, 2, 0, 0], [1] * 5, 0.0) == 3.0
    assert math.isnan(helps_from(t, [0, 0, 0, 0, 2], [1] * 5, 0.0))
    assert helps_from(t, [0] * 5, [1] * 5, 2.0) == 2.0


@pytest.mark.fmu
def test_a_run_writes_the_window_metrics_to_metrics_json(dist, tmp_path):
    from harness.pipeline import run_scenario
    from harness.report.metrics import WINDOW_KEYS
    sc = load_scenario("paper", ["scenario.t_end=12", "scenario.metrics_from=8",
                                 'scenario.modes=["estimate", "attractor"]'])
    doc = run_scenario(sc, tmp_path / "out", engine="harness", dist=dist, progress=False)
    saved = json.loads((tmp_path / "out" / "metrics.json").read_text())
    for mode in ("estimate", "attractor"):
        assert set(WINDOW_KEYS) <= set(saved["modes"][mode]), mode
        assert saved["modes"][mode]["learning_from"] == 3.0
        assert saved["modes"][mode]["steady_from"] == 8.0
    assert saved["modes"]["attractor"]["predictor_baseline"] == "estimate"
    assert doc["modes"]["attractor"]["theta1_rms_error_learning"] > 0
