"""The encoder model and the scenario references (harness/scenario/encoder.py, harness/scenario/reference_input.py)
through the real FMUs on the harness master and on the reference loop: what the controller read
against an independent quantization of the recorded true angle, the reference it echoes against
the analytic sum of sines, the two runners of the master bit for bit, and the refusals."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.scenario.disturbances import disturbance_of
from harness.engine import EngineError, make_engine
from harness.scenario.scenarios import ScenarioError, load_scenario

SHORT = ['scenario.modes=["estimate"]', "scenario.t_end=6.0", "scenario.metrics_from=3.0"]


def _quantize(theta, lsb, off):
    """Nearest count, written independently of harness.scenario.encoder (math, one value at a time)."""
    return [lsb * round((v - off) / lsb) + off for v in theta]


@pytest.fixture(scope="module")
def encoder_runs():
    sc = load_scenario("encoder", SHORT)
    spec = [s for s in sc.runs() if s.label == "12 bit, seed 2"][0]
    return spec, {e: make_engine(e).run(spec) for e in ("harness", "reference")}


@pytest.mark.parametrize("engine", ["harness", "reference"])
def test_encoder_reads_counts_and_differences(encoder_runs, engine):
    from harness.scenario.encoder import encoder_of
    spec, runs = encoder_runs
    res = runs[engine]
    assert res.error is None
    enc = encoder_of(spec)
    lsb = 2 * math.pi / 4096
    assert enc.lsb == pytest.approx(lsb, rel=1e-15)
    off1, off2 = enc.offsets
    assert 0 < abs(off1) <= lsb / 2 and abs(off2) <= lsb / 2
    d = res.data
    q1 = np.array(_quantize(d["theta1"], lsb, off1))
    np.testing.assert_allclose(d["theta1_meas"], q1, rtol=0, atol=1e-15)
    assert np.max(np.abs(d["theta1_meas"] - d["theta1"])) <= lsb / 2 + 1e-15
    rate = np.diff(q1) / spec.Ts
    np.testing.assert_allclose(d["omega1_meas"][1:], rate, rtol=0, atol=1e-9)
    assert d["omega1_meas"][0] == 0.0
    # the quantization error is about uniform: its RMS near LSB / sqrt(12) over the moving part
    err = (d["theta1_meas"] - d["theta1"])[100:]
    assert 0.7 < np.sqrt(np.mean(err ** 2)) / (lsb / math.sqrt(12)) < 1.3


def test_encoder_engines_agree(encoder_runs):
    _, runs = encoder_runs
    a, b = runs["harness"].data, runs["reference"].data
    assert np.max(np.abs(a["theta1"] - b["theta1"])) < 1e-9


def test_compiled_and_python_runners_bit_identical_with_encoder_reference_noise():
    from harness.engine import master
    if master._cosim is None:
        pytest.skip("harness/engine/_cosim.c not built")
    sc = load_scenario("two-tone", SHORT + ["encoder.bits=13", "encoder.seed=4",
                                            "noise.theta_sigma=1e-5", "noise.omega_sigma=0.01",
                                            "scenario.comm_divisor=2"])
    spec, = sc.runs()
    s = master.shared_session(make_engine("harness").dist)
    a, b = (s.run_spec(spec, loop=lp) for lp in ("python", "compiled"))
    assert a.error is None and b.error is None and set(a.data) == set(b.data)
    for c in a.data:
        assert np.array_equal(a.data[c], b.data[c], equal_nan=True), c


@pytest.mark.parametrize("engine", ["harness", "reference"])
def test_two_tone_reference_is_written_and_tracked(engine):
    sc = load_scenario("two-tone", SHORT)
    spec, = sc.runs()
    assert spec.controller["ref_source"] == "input"
    res = make_engine(engine).run(spec)
    assert res.error is None
    t = res.data["time"]
    f2 = 0.5 * math.sqrt(7)
    want = []
    for tk in t:
        s = min(tk / 3.0, 1.0)
        want.append((3 * s * s - 2 * s ** 3) * (0.25 * math.sin(2 * math.pi * 0.5 * tk)
                                                 + 0.1 * math.sin(2 * math.pi * f2 * tk)))
    np.testing.assert_allclose(res.data["ref1"], want, rtol=0, atol=1e-12)
    late = t >= 3.0
    e = res.data["ref1"][late] - res.data["theta1"][late]
    # it tracks it (the error, about 20 mrad, is what the input path lacks: the controller forms
    # ref' by backward difference and has no ref'' feedforward, so a_ref misses ref'')
    assert np.sqrt(np.mean(e ** 2)) < 0.1 * 0.25
    assert np.all(res.data["ref2"] == 0.0)


def test_file_reference(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text("t, r\n0, 0\n10, 0.5\n")
    sc = load_scenario("two-tone", SHORT + [f'reference.axis1={{file = "{path}"}}'])
    res = make_engine("reference").run(next(iter(sc.runs())))
    np.testing.assert_allclose(res.data["ref1"], 0.05 * res.data["time"], atol=1e-12)
    with pytest.raises(ScenarioError, match="covers"):
        load_scenario("two-tone", ["scenario.t_end=20.0", "scenario.metrics_from=10.0",
                                   f'reference.axis1={{file = "{path}"}}'])


def test_refusals():
    with pytest.raises(ScenarioError, match="encoder.bits = 40"):
        load_scenario("encoder", ["encoder.bits=40"])
    with pytest.raises(ScenarioError, match="encoder.rate = 'tacho'"):
        load_scenario("encoder", ["encoder.rate=tacho"])
    with pytest.raises(ScenarioError, match="ref_source = 'internal'"):
        load_scenario("two-tone", ["controller.ref_source=internal"])
    with pytest.raises(ScenarioError, match="freqs has 1 values, amps 2"):
        load_scenario("two-tone", ["reference.axis1.freqs=[0.5]"])
    sc = load_scenario("encoder", SHORT)
    for name in ("fmpy-ssp", "libcosim"):
        with pytest.raises(EngineError, match="encoder"):
            make_engine(name).check_inputs(sc)
    with pytest.raises(EngineError, match="reference input"):
        make_engine("libcosim").check_inputs(load_scenario("two-tone", SHORT))


def test_square_wave_disturbance():
    sc = load_scenario("paper", ['disturbance.source="square"', "disturbance.rms=2.0",
                                 "disturbance.time_scale=2.0"])
    d = disturbance_of(sc)
    t = np.arange(0, 60, 0.01) + 0.005
    v = d.at(t)[:, 0]
    assert set(np.round(v, 12)) == {2.0, -2.0}
    assert np.all(v[(t % 2.0) < 1.0] == 2.0) and np.all(v[(t % 2.0) > 1.0] == -2.0)
    assert np.all(d.at(t)[:, 1] == 0.0)


def test_variant_encoder_needs_bits_somewhere(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text('[scenario]\nname = "v"\n[[variants]]\nlabel = "a"\n'
                    'encoder = { seed = 2 }\n')
    with pytest.raises(ScenarioError, match="bits is needed"):
        load_scenario(str(path))
    path.write_text('[scenario]\nname = "v"\n[encoder]\nbits = 10\n[[variants]]\nlabel = "a"\n'
                    'encoder = { seed = 2 }\n')
    spec = next(iter(load_scenario(str(path)).runs()))
    assert spec.encoder == {"bits": 10, "seed": 2}
