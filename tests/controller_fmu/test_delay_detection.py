"""``output_delay = auto`` (the default): the controller detects a one-sample output delay from its
own data (dobcore/delay_detector.py, the same in adob_kernel.c).

What is checked:

- the detector alone on an exact double integrator driven by a known torque sequence (an
  independent plant: the regression must find the lag the plant really has; no controller);
- that auto never changes the loop under a correct host: the Gauss-Seidel records with auto are
  those of output_delay = 0, bit for bit, through both FMUs and every mode;
- every master ordering of the harness (Gauss-Seidel controller-first, plant-first at h = Ts and
  Ts/10, Jacobi at h = Ts and Ts/10) across 10 perturbed starts theta1(0) = k 1e-12: the decision
  at the end is the right one (1 only for Jacobi at h = Ts) and no switch happens after the
  reference's ramp-in (3 s), read from the FMU's logEvents message;
- a host whose timing changes (Jacobi at Ts, then Gauss-Seidel, then Jacobi again) is followed;
- the state image: a restored kernel continues the decision bit for bit; crafted detector fields
  are refused naming the field.
"""
from __future__ import annotations

import re
import struct

import numpy as np
import pytest

from dobcore.kernel.compiled import CompiledController, kernel_available
from dobcore.controller import Controller
from dobcore.delay_detector import RATIO, WARMUP, DelayDetector
from dobcore.params import ControllerParams

needs_kernel = pytest.mark.skipif(not kernel_available(), reason="kernel not built (attractor-dob build)")

TS = 0.01
RAMP = 3.0  # the paper's reference ramp-in, s
SWITCH = re.compile(r"output_delay = auto: .*?; (compensating a one-sample output delay|no output delay "
                    r"compensation) from sample (\d+) \(t = ([0-9.e+-]+) s\)")


# -- the detector alone ---------------------------------------------------------------------------

def integrator_rates(u: np.ndarray, lag: int, J: float = 0.6) -> np.ndarray:
    """omega(k) of J alpha = u_applied with u_applied over [t_k-1, t_k] = u(k-1-lag) (u = 0 before
    the first output), exactly."""
    applied = np.concatenate([np.zeros(1 + lag), u])[:len(u)]
    return np.concatenate([[0.0], np.cumsum(applied[1:] * TS / J)])


@pytest.mark.parametrize("lag", [0, 1])
def test_the_detector_finds_the_lag_of_an_exact_integrator(lag):
    """A torque of smooth and rough parts (a chirp plus a pseudo-random sequence) into an exact
    double integrator whose inertia the detector does not know: the regression names the lag,
    and with lag 0 never leaves 0 (the residual of the right hypothesis is 0 here, the wrong
    one's is not)."""
    rng = np.random.default_rng(7)
    n = 400
    t = np.arange(n) * TS
    u = 3 * np.sin(2 * np.pi * (0.5 + 2 * t) * t) + rng.normal(0, 0.5, n)
    omega = integrator_rates(u, lag)
    det = DelayDetector([0])
    decisions = []
    for k in range(n):
        decisions.append(det.observe(k, (omega[k], 0.0)))
        det.output((u[k], 0.0))
    if lag == 0:
        assert set(decisions) == {0}
    else:
        first = decisions.index(1)
        assert first <= WARMUP + 3 and set(decisions[first:]) == {1}
        assert det.switch_ratio > RATIO


# -- closed loops in Python: both implementations --------------------------------------------------

def host_loop(ctrl, n: int, lag_at, x0=(0.0, 0.0, 0.0, 0.0)):
    """The paper plant (Python RK4) under ``ctrl``; ``lag_at(k)`` is the host's delay (0: the
    controller-first Gauss-Seidel loop, 1: Jacobi at h = Ts) at sample k. Returns theta1, tau1 and
    the delay the controller compensated, per sample."""
    from harness.engine.reference import PlantIntegrator
    from plant_model.reference import PlantParams

    integ = PlantIntegrator(PlantParams(Jm1=0.5, b1=0.01, b2=0.1))
    x, held = x0, 0.0
    out = np.zeros((n, 3))
    for k in range(n):
        o = ctrl.sample(*x)
        applied = held if lag_at(k) else o.tau1
        held = o.tau1
        out[k] = (x[0], o.tau1, ctrl.output_delay_detected)
        x = integ.advance(x, applied, 0.0, TS, 0.25e-3)
    return out


@needs_kernel
@pytest.mark.parametrize("kind", ["estimate", "attractor"])
def test_a_host_whose_timing_changes_is_followed(kind):
    """Jacobi at Ts for 0..10 s, Gauss-Seidel for 10..20 s, Jacobi again after: the decision follows
    each change within a second, and for the scalar estimate the specification and the kernel agree
    bit for bit through the switches. (Not ``linear``: compensated, its loop holds the torque at the
    limit, and a constant torque carries no evidence; docs/fmu/delay-compensation.md.)"""
    def lag(k):
        return 0 if 1000 <= k < 2000 else 1
    p = ControllerParams(predictor=kind)
    b = host_loop(CompiledController(p), 3000, lag)
    if kind == "estimate":
        assert np.array_equal(host_loop(Controller(p), 3000, lag), b)
    used = b[:, 2]
    assert used[100:1000].min() == 1 and used[1100:2000].max() == 0 and used[2100:].min() == 1


RAMP_SAMPLES = int(RAMP / TS)


@needs_kernel
def test_a_restored_state_continues_the_decision():
    p = ControllerParams(predictor="estimate")
    a = CompiledController(p)
    host_loop(a, 500, lambda k: 1)
    assert a.output_delay_detected == 1 and a.delay_switch is not None
    b = CompiledController(p)
    b.set_kernel_state(a.kernel_state())
    assert b.output_delay_detected == 1 and b.delay_switch == a.delay_switch
    x0 = (0.1, 0.2, 0.0, 0.0)
    ra, rb = host_loop(a, 300, lambda k: 1, x0), host_loop(b, 300, lambda k: 1, x0)
    assert np.array_equal(ra, rb)


#: offsets in the image of output_delay = auto: header 64, controller 120, delay line 32, then the
#: detector: 2 observers of 5 fields, 2 x 12 evidence fields, decision, switched, switch sample, ratio
DETECTOR_AT = 64 + 120 + 32
DECISION_AT = DETECTOR_AT + 8 * (10 + 24)


@needs_kernel
@pytest.mark.parametrize("offset,fmt,value,needle", [
    (DECISION_AT, "q", 2, "detector decision 2 is outside 0..1"),
    (DECISION_AT + 16, "q", 10**6, "detector switch sample 1000000 is outside -1..499"),
    (DECISION_AT + 24, "d", float("nan"), "detector ratio nan is not >= 0"),
    (DETECTOR_AT + 8 * 10 + 8 * 5, "d", -1.0, "axis 1 detector energies -1, "),  # ev[0].sxx0
    (DETECTOR_AT + 8 * 10 + 8 * 10, "q", 7, "axis 1 detector rates seen 7 is not 500"),
    (DETECTOR_AT + 8 * 10 + 8 * 12, "d", 0.5, "axis 2 detector evidence is not 0"),  # passive axis
])
def test_a_crafted_detector_is_refused_and_changes_nothing(offset, fmt, value, needle):
    p = ControllerParams(predictor="estimate")
    a, twin = CompiledController(p), CompiledController(p)
    host_loop(a, 500, lambda k: 1)
    twin.set_kernel_state(a.kernel_state())
    img = bytearray(a.kernel_state())
    struct.pack_into("<" + fmt, img, offset, value)
    with pytest.raises(ValueError, match=re.escape(needle)):
        a.set_kernel_state(bytes(img))
    assert a.kernel_state() == twin.kernel_state()


# -- the FMUs on every ordering of the harness --------------------------------------------------

ORDERINGS = [("gauss-seidel", 1, 0), ("plant-first", 1, 0), ("plant-first", 10, 0), ("jacobi", 1, 1),
             ("jacobi", 10, 0)]  # (master, comm_divisor, the delay to find)


def switches(messages) -> list[tuple[int, float]]:
    """(delay, t) of each switch the controller logged."""
    out = []
    for _, text in messages:
        m = SWITCH.search(text)
        if m:
            out.append((1 if m.group(1).startswith("compensating") else 0, float(m.group(3))))
    return out


@pytest.fixture(scope="module")
def native_dist(dist, tmp_path_factory):
    from harness.engine.select import native_dist
    return native_dist(dist)


@pytest.mark.fmu
@pytest.mark.slow
@pytest.mark.parametrize("master,M,want", ORDERINGS, ids=[f"{m}-h=Ts/{M}" for m, M, _ in ORDERINGS])
def test_every_ordering_and_start_is_decided_within_the_ramp_in(native_dist, master, M, want):
    """Paper scenario, estimate and attractor, 60 s, theta1(0) = k 1e-12 rad for k = 0..9, through the
    native controller FMU (the same kernel as the pythonfmu one, which test_auto_changes_nothing_under_gauss_
    seidel runs): the last switch is before the ramp-in ends and leaves the right decision; a correct host
    never sees one."""
    from harness.engine.master import CosimSession
    from harness.report.metrics import compute_metrics
    from harness.engine.ssp import paper_parameters

    with CosimSession(native_dist) as s:
        for mode in ("estimate", "attractor"):
            c, p, exp = paper_parameters(mode)
            for k in range(10):
                r = s.run(c, dict(p, theta1_0=k * 1e-12), t_end=exp["t_end"], master=master, comm_divisor=M)
                assert r.error is None
                sw = switches(s.controller.messages)
                if want == 0:
                    assert sw == [], (mode, k, sw)
                else:
                    assert sw and sw[-1][0] == 1 and sw[-1][1] < RAMP, (mode, k, sw)
                m = compute_metrics(r.data, metrics_from=30.0, t_end=exp["t_end"], ref_freq=0.7, tau_max=30.0)
                assert m["saturation_fraction"] == 0.0, (mode, k)


@pytest.mark.fmu
@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_auto_changes_nothing_under_gauss_seidel(dist, native_dist, native):
    """Every mode of the paper scenario, 60 s: auto's record is output_delay = 0's bit for bit."""
    from harness.engine.master import CosimSession
    from harness.engine.ssp import paper_parameters

    with CosimSession(native_dist if native else dist) as s:
        for mode in ("none", "estimate", "linear", "attractor", "attractor_literal"):
            c, p, exp = paper_parameters(mode)
            runs = [s.run(dict(c, output_delay=d), p, t_end=exp["t_end"]) for d in (-1, 0)]
            assert all(r.error is None for r in runs)
            assert runs[0].data.keys() == runs[1].data.keys()
            for name in runs[0].data:
                assert np.array_equal(runs[0].data[name], runs[1].data[name]), (mode, name)


@pytest.mark.fmu
def test_both_fmus_log_the_same_switch_once(dist, native_dist):
    """Jacobi at h = Ts, 5 s: each controller FMU logs the switch once, in the same words, with the
    sample it switched at (found within the ramp-in)."""
    from harness.engine.master import CosimSession
    from harness.engine.ssp import paper_parameters

    c, p, _ = paper_parameters("estimate")
    said = []
    for d in (dist, native_dist):
        with CosimSession(d) as s:
            assert s.run(c, p, t_end=5.0, master="jacobi", comm_divisor=1).error is None
            said.append([m for _, m in s.controller.messages if m.startswith("output_delay = auto")])
    assert said[0] == said[1] and len(said[0]) == 1
    assert switches([(0, said[0][0])])[0][0] == 1 and switches([(0, said[0][0])])[0][1] < RAMP


@pytest.mark.fmu
@pytest.mark.parametrize("native", [False, True], ids=["pythonfmu", "native"])
def test_output_delay_detected_through_fmi2GetInteger(dist, native_dist, native):
    """fmpy, the plant and a controller FMU in a hand-written Jacobi loop at h = Ts: the output reads
    0 before the switch and 1 after it; in a Gauss-Seidel loop it stays 0."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def load(path, name):
        md = read_model_description(path)
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), instanceName=name,
                      modelIdentifier=md.coSimulation.modelIdentifier)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        return s, {v.name: v.valueReference for v in md.modelVariables}

    folder = native_dist if native else dist
    meas = ["theta1", "theta2", "omega1", "omega2"]
    for jacobi in (True, False):
        plant, pv = load(str(folder / "DoublePendulum.fmu"), "plant")
        ctrl, cv = load(str(folder / "AttractorDOB.fmu"), "controller")
        seen = []
        for k in range(100):
            t = k * TS
            ctrl.setReal([cv[n] for n in meas], plant.getReal([pv[n] for n in meas]))
            held = ctrl.getReal([cv["tau1"], cv["tau2"]])
            ctrl.doStep(t, TS)
            seen.append(ctrl.getInteger([cv["output_delay_detected"]])[0])
            plant.setReal([pv["tau1"], pv["tau2"]], held if jacobi else ctrl.getReal([cv["tau1"], cv["tau2"]]))
            plant.doStep(t, TS)
        for s in (ctrl, plant):
            s.terminate()
            s.freeInstance()
        if jacobi:
            first = seen.index(1)
            assert 0 < first < 20 and set(seen[first:]) == {1} and set(seen[:first]) == {0}
        else:
            assert set(seen) == {0}


@pytest.mark.fmu
def test_plant_first_at_ts_is_the_controller_first_loop_one_sample_late(session):
    """The paper plant starts at rest in its equilibrium with zero torque, so the plant-first loop
    at h = Ts (its controller at t_k reads the state of t_k+1) is the controller-first loop shifted
    by one sample: the same torques sample for sample, theta1 one sample later; the C runner refuses
    the ordering by name."""
    from harness.engine.ssp import paper_parameters

    c, p, _ = paper_parameters("attractor")
    gs = session.run(c, p, t_end=10.0)
    pf = session.run(c, p, t_end=10.0, master="plant-first")
    assert gs.error is None and pf.error is None
    assert np.array_equal(pf.data["tau1"], gs.data["tau1"])
    assert np.array_equal(pf.data["theta1"][1:], gs.data["theta1"][:-1])
    with pytest.raises(ValueError, match="plant-first"):
        session.run(c, p, t_end=1.0, master="plant-first", loop="compiled")
