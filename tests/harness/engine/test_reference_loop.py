"""The plain-Python reference loop: its integrator against the plant reference, and the
paper's ordering (attractor < estimate < linear on theta1 tracking error at Ts = 10 ms)."""

import numpy as np
import pytest

from dobcore.fmu.variables import params_from_values
from harness.report.metrics import compute_metrics
from harness.engine.reference import PlantIntegrator, run_reference_loop, substeps
from plant_model.reference import PlantParams, rk4_step


def test_float_rk4_matches_the_plant_reference():
    p = PlantParams(fc1=0.3, fc2=0.1)
    integ = PlantIntegrator(p)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform(-2, 2, 4)
        tau = rng.uniform(-5, 5, 2)
        ours = integ.step(tuple(x), tau[0], tau[1], 2.5e-4)
        ref = rk4_step(x, tau, 2.5e-4, p)
        np.testing.assert_allclose(ours, ref, rtol=1e-13, atol=1e-15)


def test_substeps_split_without_drift():
    assert substeps(0.01, 0.25e-3) == (40, 0.0)
    n, rest = substeps(0.0101, 0.25e-3)
    assert n == 40 and rest == pytest.approx(1e-4)


def _metrics(mode, t_end=40.0, **ctrl):
    values = {"predictor": mode, **ctrl}
    if mode == "attractor_literal":
        values["N"] = 8
    r = run_reference_loop(params_from_values(values), PlantParams(), t_end=t_end)
    return compute_metrics(r.data, metrics_from=25.0, t_end=t_end, ref_freq=0.7, tau_max=30.0,
                           error=r.error)


@pytest.fixture(scope="module")
def paper():
    return {m: _metrics(m) for m in ("none", "estimate", "linear", "attractor")}


def test_paper_ordering_on_theta1_error(paper):
    e = {m: paper[m]["theta1_rms_error"] for m in paper}
    assert e["attractor"] < 0.5 * e["estimate"]
    assert e["estimate"] < 0.2 * e["linear"]
    assert e["none"] > 5 * e["estimate"]
    assert not any(paper[m]["diverged"] for m in paper)


def test_linear_extrapolation_chatters_and_the_others_do_not(paper):
    assert paper["linear"]["torque_chatter"] > 1.5
    assert paper["estimate"]["torque_chatter"] < 0.2
    assert paper["attractor"]["torque_chatter"] < 0.2
    assert paper["attractor"]["prediction_nrmse_true"] < 0.5 * paper["estimate"]["prediction_nrmse_true"]


def test_negative_control_low_cutoff_linear_and_attractor_tie():
    # at g = 50 rad/s the sampled loop does not need the prediction: linear and attractor agree
    lin = _metrics("linear", dob_cutoff=50.0)["theta1_rms_error"]
    att = _metrics("attractor", dob_cutoff=50.0)["theta1_rms_error"]
    assert abs(lin - att) < 0.1 * max(lin, att)
