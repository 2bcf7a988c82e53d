"""``output_delay = 1``: the controller compensates a one-sample delay between its output and
the plant (a Jacobi master at h = Ts: u(k) acts over [t_k+1, t_k+2)).

What is checked: the parameter (table, bounds, validation); that ``output_delay = 0`` is the
undelayed path and state image it always was; the Python controller against the C kernel with
``output_delay = 1`` (bit-identical for none/estimate/linear, open and closed loop; the attractor
to rounding); an analytic case (an exact double integrator with the nominal inertia and no
disturbance, where the one-step state prediction is exact, so the delayed loop with compensation
retraces the undelayed one); the kernel's state image with the delay line (round trip, the
header's refusal of an image of the other delay, crafted delay-line values); and the paper's
closed loop through the FMUs on a Jacobi master at h = Ts (docs/fmu/delay-compensation.md).
"""
from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from dobcore.kernel.compiled import CompiledController, kernel_available
from dobcore.controller import Controller
from dobcore.errors import ParameterError
from dobcore.fmu.variables import BY_NAME, VARIABLES, check_value, params_from_values, value_reference
from dobcore.params import AttractorParams, ControllerParams

needs_kernel = pytest.mark.skipif(not kernel_available(), reason="kernel not built (attractor-dob build)")

TS = 0.01


def measurements(n: int, refs: bool = False) -> list[list[float]]:
    """Quasi-periodic measurements with incommensurate frequencies (no two delay vectors are
    equal, so no neighbour search meets an exact tie, which numpy and the kernel would break
    differently)."""
    t = np.arange(n) * TS
    th1 = 0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.01 * np.sin(2 * np.pi * 3.1 * math.sqrt(2) * t)
    th2 = np.sin(2 * np.pi * 0.45 * math.sqrt(3) * t) + 0.5 * np.sin(2 * np.pi * 1.3 * t)
    cols = [th1, th2, np.gradient(th1, TS), np.gradient(th2, TS)]
    if refs:
        cols += [0.25 * np.sin(2 * np.pi * 0.6 * t), 0.1 * np.sin(2 * np.pi * 0.35 * t)]
    return np.column_stack(cols).tolist()


def outputs(ctrl, rows) -> np.ndarray:
    return np.array([dataclasses.astuple(ctrl.sample(*row)) for row in rows], float)


# -- the parameter ----------------------------------------------------------------------------

def test_the_parameter_is_appended_to_the_table_with_its_bounds():
    v = BY_NAME["output_delay"]
    assert value_reference("output_delay") == 51  # appended after error_status and backend
    assert [w.name for w in VARIABLES[52:]] == ["blend_time", "rate_source", "output_delay_detected"]  # only appended
    # the value references before it are as they were
    assert (value_reference("theta1"), value_reference("tau1"), value_reference("Ts"),
            value_reference("solver"), value_reference("error_status"), value_reference("backend")) == \
        (0, 6, 15, 48, 49, 50)
    assert (v.causality, v.type, v.start, v.min, v.max, v.field) == ("parameter", "Integer", -1, -1, 1, "output_delay")
    assert check_value(v, 1) == 1 and check_value(v, -1) == -1
    for bad in (2, -2):
        with pytest.raises(ParameterError, match="output_delay"):
            check_value(v, bad)
    assert params_from_values({"output_delay": 1}).validate().output_delay == 1


@pytest.mark.parametrize("bad", [2, -2, 0.5, "1", None])
def test_bad_values_are_refused_by_name(bad):
    with pytest.raises(ParameterError, match="output_delay"):
        ControllerParams(output_delay=bad).validate()


def test_validation_normalises_and_needs_a_theiler_window_for_the_two_step_fit():
    assert ControllerParams(output_delay=1.0).validate().output_delay == 1
    no_window = AttractorParams(theiler=0.0)
    with pytest.raises(ParameterError, match="theiler"):
        ControllerParams(output_delay=1, attractor=no_window).validate()
    ControllerParams(output_delay=0, attractor=no_window).validate()  # undelayed: no two-step fit
    ControllerParams(output_delay=1, predictor="estimate", attractor=no_window).validate()


def test_a_scenario_override_reaches_the_controller():
    from harness.scenario.scenarios import load_scenario
    sc = load_scenario("paper", ["controller.output_delay=1"])
    assert all(params_from_values(ctrl).validate().output_delay == 1 for _, _, ctrl, _ in sc.runs())


# -- output_delay = 0 is the undelayed path -----------------------------------------------------

@pytest.mark.parametrize("kind", ["estimate", "linear", "attractor"])
def test_output_delay_0_never_enters_the_delayed_path(kind, monkeypatch):
    def boom(*_a, **_k):
        raise AssertionError("delayed path entered with output_delay = 0")
    c = Controller(ControllerParams(predictor=kind, output_delay=0))
    monkeypatch.setattr(c, "_delayed_torque", boom)
    for p in c.predictors:
        if p is not None:
            monkeypatch.setattr(p, "update2", boom)
    rows = measurements(600)
    got = outputs(c, rows)
    want = outputs(Controller(ControllerParams(predictor=kind)), rows)
    assert np.array_equal(got, want)


@needs_kernel
@pytest.mark.parametrize("kind", ["none", "estimate", "linear"])
def test_output_delay_0_scalar_paths_stay_bit_identical(kind):
    p = ControllerParams(predictor=kind, output_delay=0, actuated2=True, kp2=100.0)
    rows = measurements(1500)
    assert np.array_equal(outputs(Controller(p), rows), outputs(CompiledController(p), rows))


@needs_kernel
def test_output_delay_0_keeps_the_state_image_layout():
    c = CompiledController(ControllerParams(output_delay=0, attractor=AttractorParams(library_size=48,
                                                                                      min_library=24)))
    img = c.kernel_state()
    magic, ctrl_size, pred_size, kind, q, N, cap, H = struct.unpack_from("<Q7q", img)
    assert (ctrl_size, pred_size) == (120, 176)  # controller, predictor block (with the blend): no delay line
    assert len(img) == 64 + ctrl_size + pred_size + 8 * (2 * cap * (q + 1) + 2 * cap + 2 * H) + 8 * N


# -- Python against the C kernel with output_delay = 1 --------------------------------------------

@needs_kernel
@pytest.mark.parametrize("kind", ["none", "estimate", "linear"])
@pytest.mark.parametrize("ref_source", ["internal", "input"])
def test_scalar_paths_are_bit_identical_with_output_delay_1(kind, ref_source):
    p = ControllerParams(predictor=kind, ref_source=ref_source, actuated2=True, kp2=100.0, output_delay=1)
    rows = measurements(1500, refs=True)
    a, b = outputs(Controller(p), rows), outputs(CompiledController(p), rows)
    assert np.array_equal(a, b)
    assert np.abs(a[:, 0]).max() > 0.1
    if kind != "none":  # the two-step value is fed back, not the one-step one of output_delay = 0
        undelayed = outputs(Controller(dataclasses.replace(p, output_delay=0)), rows)
        assert not np.array_equal(a[:, 4], undelayed[:, 4])


@needs_kernel
@pytest.mark.parametrize("extra", [{}, {"search": "exact"}, {"solver": "lstsq"}, {"q": 2, "N": 6},
                                   {"q": 5, "gate": 0.0}, {"expansion": "nearest"},
                                   {"gate": 0.0, "shrink_to": "zero"}, {"theiler": 0.01}],
                         ids=lambda e: ",".join(f"{k}={v}" for k, v in e.items()) or "default")
def test_attractor_two_step_predictions_agree_to_rounding(extra):
    """q = 2, N = 6 re-seeds and gates nearly every sample here, and the torque, fed back into
    the observer, amplifies a rounding difference steadily (measured: 1e-12 at sample 700,
    departures above 1e-7 of the signal from sample 1034; with output_delay = 0 the same from
    sample 1519): compared over 700 samples, the others over 3000."""
    p = ControllerParams(predictor="attractor", output_delay=1, actuated2=True, kp2=100.0,
                         attractor=dataclasses.replace(AttractorParams(), **extra))
    rows = measurements(700 if extra == {"q": 2, "N": 6} else 3000, refs=True)
    ca, cb = Controller(p), CompiledController(p)
    a, b = outputs(ca, rows), outputs(cb, rows)
    assert ca.predictor_ready and cb.predictor_ready
    scale = np.abs(a[:, 4]).max()
    assert np.max(np.abs(a - b)) <= 1e-7 * scale, np.max(np.abs(a - b))
    assert np.max(np.abs(a[:, 4] - a[:, 2])) > 1e-3 * scale  # the prediction is the predictor's own


def delayed_plant_loop(ctrl, n: int, *, delayed: bool = True):
    """The paper's plant (Python RK4) under ``ctrl``; with ``delayed`` the plant holds the
    previous sample's torque (the FMU's initial output 0 over the first interval), as a Jacobi
    master at h = Ts does. Returns theta1 and tau1 per sample."""
    from harness.engine.reference import PlantIntegrator
    from plant_model.reference import PlantParams

    integ = PlantIntegrator(PlantParams(Jm1=0.5, b1=0.01, b2=0.1))
    x, held = (0.0, 0.0, 0.0, 0.0), (0.0, 0.0)
    th, tau = np.zeros(n), np.zeros(n)
    for k in range(n):
        o = ctrl.sample(*x)
        applied, held = (held, (o.tau1, o.tau2)) if delayed else ((o.tau1, o.tau2), held)
        th[k], tau[k] = x[0], o.tau1
        x = integ.advance(x, applied[0], applied[1], ctrl.params.Ts, 0.25e-3)
    return th, tau


@needs_kernel
@pytest.mark.parametrize("kind,seconds,tol", [("estimate", 20, 0.0), ("linear", 20, 0.0), ("attractor", 15, 1e-10)])
def test_closed_loop_with_a_one_sample_delay_agrees(kind, seconds, tol):
    """The attractor's closed loop amplifies rounding: measured 1e-13 rad at 15 s, 2e-9 at 20 s
    (the delay-compensated loop is near its stability margin on this plant, see docs/fmu/delay-compensation.md);
    with the evidence blend and the defaults of issue 14 B (gate 0.2, ridge 2e-3) 1.8e-11 at 15 s (the
    blend with gate 0.1, ridge 1e-2: 1e-13; those defaults without the blend: 3e-3). Against the plain numpy
    specification of issue 13 (dobcore.predictors, the python backend): 3e-15 rad and 7e-12 N m up to 8 s, then
    growing about 10x per 2 s, 4.0e-11 rad and 1.4e-7 N m at 15 s; tau is compared to 1e4 x the theta bound."""
    p = ControllerParams(predictor=kind, output_delay=1)
    th_a, tau_a = delayed_plant_loop(Controller(p), seconds * 100)
    th_b, tau_b = delayed_plant_loop(CompiledController(p), seconds * 100)
    assert np.max(np.abs(th_a - th_b)) <= tol
    assert np.max(np.abs(tau_a - tau_b)) <= 1e4 * tol


# -- analytic: exact prediction on a double integrator ------------------------------------------

def double_integrator(ctrl, n: int, J: float, *, delayed: bool):
    """J alpha = u, integrated exactly for a held u; with ``delayed`` the plant holds the previous
    sample's output (0 over the first interval). Returns theta1, tau1, d_est1 per sample."""
    th = w = 0.0
    held = 0.0
    out = np.zeros((n, 3))
    for k in range(n):
        o = ctrl.sample(th, 0.0, w, 0.0)
        u, held = (held, o.tau1) if delayed else (o.tau1, held)
        out[k] = (th, o.tau1, o.d_est1)
        a = u / J
        th, w = th + TS * w + 0.5 * TS * TS * a, w + TS * a
    return out


@pytest.mark.parametrize("backend", ["python", pytest.param("compiled", marks=needs_kernel)])
@pytest.mark.parametrize("kind", ["none", "estimate", "linear"])
def test_on_an_exact_double_integrator_the_compensated_loop_retraces_the_undelayed_one(backend, kind):
    """J = Jn (Jn1_cos = 0, theta2 = 0), no disturbance: the DOB sees 0 (to rounding), the
    one-step state prediction under the torque in flight is exact, so u_delayed(k), computed
    at t_k for [t_k+1, t_k+2), is the undelayed u(k+1) and the angles are the same."""
    J = 1.75
    base = ControllerParams(predictor=kind, Jn1=J, Jn1_cos=0.0, backend=backend)
    n = 800  # through the reference's ramp-in (3 s) into the sine
    gs = double_integrator(Controller(base) if backend == "python" else CompiledController(base), n, J,
                           delayed=False)
    p1 = dataclasses.replace(base, output_delay=1)
    comp = double_integrator(Controller(p1) if backend == "python" else CompiledController(p1), n, J, delayed=True)
    scale = np.abs(gs[:, 1]).max()
    assert scale > 1.0
    assert np.max(np.abs(comp[:, 2])) < 1e-9 * scale  # no disturbance seen
    assert np.max(np.abs(comp[:, 0] - gs[:, 0])) < 1e-12  # the same angles
    assert np.max(np.abs(comp[:-1, 1] - gs[1:, 1])) < 1e-9 * scale  # u_delayed(k) = u(k+1)
    # without the compensation the delay shows
    plain = double_integrator(Controller(base) if backend == "python" else CompiledController(base), n, J,
                              delayed=True)
    assert np.max(np.abs(plain[:, 0] - gs[:, 0])) > 1e-5


# -- the state image with the delay line ----------------------------------------------------------

DELAY_LINE_AT = 64 + 120  # header, controller block; then u_pend[2], Jn_pend[2] (little-endian float64)


@needs_kernel
@pytest.mark.parametrize("kind", ["attractor", "linear", "estimate"])
def test_state_round_trip_with_output_delay_1(kind):
    p = ControllerParams(predictor=kind, output_delay=1, actuated2=True, kp2=100.0)
    rows = measurements(2600)
    a = CompiledController(p)
    for row in rows[:1500]:
        last = a.sample(*row)
    img = a.kernel_state()
    magic, ctrl_size, *_ = struct.unpack_from("<Q7q", img)
    assert ctrl_size == 120 + 32
    u1, u2, j1, j2 = struct.unpack_from("<4d", img, DELAY_LINE_AT)
    assert (u1, u2) == (last.tau1, last.tau2)  # the torques in flight
    assert j1 == 1.25 + 0.5 * math.cos(rows[1499][1]) and j2 == 0.25
    b = CompiledController(p)
    b.set_kernel_state(img)
    assert b.kernel_state() == img
    for row in rows[1500:]:
        assert a.sample(*row) == b.sample(*row)
    # fresh images too
    c = CompiledController(p)
    c.set_kernel_state(c.kernel_state())


@needs_kernel
def test_the_header_refuses_an_image_of_the_other_delay():
    rows = measurements(400)
    kernels = {d: CompiledController(ControllerParams(output_delay=d)) for d in (-1, 0, 1)}
    for row in rows:
        for c in kernels.values():
            c.sample(*row)
    for got in (-1, 0, 1):
        for want in (-1, 0, 1):
            if got != want:
                with pytest.raises(ValueError, match=f"output_delay = {got}, not this kernel's output_delay = {want}"):
                    kernels[want].set_kernel_state(kernels[got].kernel_state())


@needs_kernel
@pytest.mark.parametrize("field,value,needle", [
    (0, 31.0, "delay line u_pend 31 is outside"),           # beyond tau_max1 = 30
    (1, 0.5, "axis 2 delay line u_pend 0.5 is outside"),    # axis 2 is passive: its torque is 0
    (2, 2.0, "delay line Jn_pend 2 is outside"),            # Jn1 + |Jn1_cos| = 1.75
    (3, math.nan, "delay line Jn_pend nan is not finite"),
])
def test_a_crafted_delay_line_is_refused_and_changes_nothing(field, value, needle):
    p = ControllerParams(output_delay=1)
    rows = measurements(700)
    a, twin = CompiledController(p), CompiledController(p)
    for row in rows[:500]:
        a.sample(*row)
        twin.sample(*row)
    img = bytearray(a.kernel_state())
    struct.pack_into("<d", img, DELAY_LINE_AT + 8 * field, value)
    with pytest.raises(ValueError, match=needle):
        a.set_kernel_state(bytes(img))
    for row in rows[500:]:
        assert a.sample(*row) == twin.sample(*row)


@needs_kernel
def test_a_delay_line_before_the_first_sample_must_be_zero():
    c = CompiledController(ControllerParams(output_delay=1))
    img = bytearray(c.kernel_state())
    struct.pack_into("<d", img, DELAY_LINE_AT + 16, 1.25)
    with pytest.raises(ValueError, match="delay line Jn_pend 1.25 is not 0"):
        c.set_kernel_state(bytes(img))


@needs_kernel
def test_the_fmu_state_format_carries_the_delay():
    from dobcore.fmu import state_format as sf
    from dobcore.signals import EXCHANGE_SIZE
    from dobcore.fmu.variables import PARAMETERS

    values = {v.name: v.start for v in PARAMETERS}
    values["output_delay"] = 1
    ctrl = CompiledController(params_from_values(values))
    rows = measurements(900)
    for row in rows[:600]:
        ctrl.sample(*row)
    state = sf.FmuState(3, 0.0, 6.0, tuple(float(v) for v in np.linspace(-1, 1, EXCHANGE_SIZE)), values,
                        ctrl.kernel_state())
    back = sf.decode(sf.encode(state))
    assert back == state and back.parameters["output_delay"] == 1
    restored = CompiledController(params_from_values(back.parameters))
    restored.set_kernel_state(back.kernel)
    for row in rows[600:]:
        assert restored.sample(*row) == ctrl.sample(*row)
    undelayed = CompiledController(params_from_values(dict(values, output_delay=0)))
    with pytest.raises(ValueError, match="output_delay"):
        undelayed.set_kernel_state(back.kernel)


# -- the paper's closed loop through the FMUs, Jacobi at h = Ts ---------------------------------

def jacobi_runs(dist, modes, output_delay):
    from harness.engine.master import CosimSession
    from harness.report.metrics import compute_metrics
    from harness.engine.ssp import paper_parameters

    out = {}
    with CosimSession(dist) as s:
        for mode in modes:
            c, p, exp = paper_parameters(mode)
            c = dict(c, output_delay=output_delay)
            r = s.run(c, p, t_end=exp["t_end"], master="jacobi", comm_divisor=1)
            assert r.error is None
            out[mode] = compute_metrics(r.data, metrics_from=30.0, t_end=exp["t_end"], ref_freq=0.7,
                                        tau_max=30.0)
    return out


@pytest.fixture(scope="module")
def jacobi_paper(dist):
    return {d: jacobi_runs(dist, ("estimate", "attractor"), d) for d in (0, 1)}


@pytest.mark.fmu
def test_the_compensated_jacobi_loop_tracks_without_saturation(jacobi_paper):
    """Paper scenario, harness engine, Jacobi, h = Ts, 60 s, metrics over 30..60 s. Measured
    (docs/fmu/delay-compensation.md): without compensation 14.7 / 17.9 mrad with tau1 saturated in
    58 / 44 % of the samples; with it estimate 2.0285 mrad (2.17 before the state was predicted with
    the raw estimate), attractor 0.534 mrad, no saturation."""
    without, with_ = jacobi_paper[0], jacobi_paper[1]
    for mode in ("estimate", "attractor"):
        assert not with_[mode]["diverged"]
        assert with_[mode]["saturation_fraction"] == 0.0, mode
        assert without[mode]["saturation_fraction"] > 0.3
        assert with_[mode]["theta1_rms_error"] < without[mode]["theta1_rms_error"] / 6
    assert with_["estimate"]["theta1_rms_error"] < 2.3e-3
    assert with_["attractor"]["theta1_rms_error"] < 2.0e-3
    assert with_["attractor"]["theta1_rms_error"] < with_["estimate"]["theta1_rms_error"]


@pytest.mark.fmu
@pytest.mark.xfail(strict=True, reason="goal not reached: the estimate's 2.0285 mrad is 2.0001x its Gauss-Seidel "
                   "1.0142 mrad (goal 2x; 2.17, 2.14x, before the raw estimate predicts the state); see "
                   "docs/fmu/delay-compensation.md")
def test_the_goal_for_the_estimate(jacobi_paper):
    assert jacobi_paper[1]["estimate"]["theta1_rms_error"] <= 2 * 1.014e-3


@pytest.mark.fmu
@pytest.mark.parametrize("k", [0, 3, 7])
def test_the_goal_for_the_attractor_holds_for_every_start(dist, k):
    """The compensated attractor within 2x of its own Gauss-Seidel run, whatever the start (before
    the evidence blend it met that only unperturbed: 0.70..1.86 mrad for k = 1..7). theta1(0) =
    k 1e-12 rad; measured 0.534, 0.449, 0.442 mrad against 0.282 (docs/fmu/delay-compensation.md)."""
    from harness.engine.master import CosimSession
    from harness.report.metrics import compute_metrics
    from harness.engine.ssp import paper_parameters

    c, p, exp = paper_parameters("attractor")
    p = dict(p, theta1_0=k * 1e-12)
    errors = {}
    with CosimSession(dist) as s:
        for master, delay in (("gauss-seidel", 0), ("jacobi", 1)):
            r = s.run(dict(c, output_delay=delay), p, t_end=exp["t_end"], master=master, comm_divisor=1)
            assert r.error is None
            m = compute_metrics(r.data, metrics_from=30.0, t_end=exp["t_end"], ref_freq=0.7, tau_max=30.0)
            assert m["saturation_fraction"] == 0.0
            errors[master] = m["theta1_rms_error"]
    assert errors["jacobi"] <= 2 * errors["gauss-seidel"], errors
