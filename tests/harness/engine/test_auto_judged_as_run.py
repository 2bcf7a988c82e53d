"""``auto`` judges the predictor the way it will run (harness/engine/auto.py, judge = "trial"),
through the FMUs on the harness master: on the square-wave disturbance it runs the attractor
predictor where the earlier gated one-step rule ran the estimate, keeps most of the fixed
predictor's gain, and is never worse than the estimate; through an encoder it runs the estimate.
The issue's goal for the fixed predictor through an encoder (<= 1.05 x the estimate) is not
reached: a strict xfail with the measured reason."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness.engine import auto as auto_embedding
from harness.bench.bench_method import _window_rms
from harness.engine import make_engine
from harness.scenario.scenarios import load_scenario


def _runs(name, sets=(), modes=("estimate", "attractor", "auto")):
    sc = load_scenario(name, list(sets) + [f"scenario.modes={list(modes)!r}".replace("'", '"')])
    sc = dataclasses.replace(sc, variants=())
    eng = make_engine("harness")
    return sc, {s.mode: eng.run(s) for s in sc.runs()}


def _windows(res, sc):
    p = res.spec.params()
    return {"learning": _window_rms(res.data, p.ref_ramp, sc.metrics_from),
            "steady": _window_rms(res.data, sc.metrics_from, None)}


@pytest.fixture(scope="module")
def square():
    return _runs("square-wave")


def test_square_wave_auto_runs_the_predictor_and_keeps_its_gain(square):
    sc, r = square
    info = r["auto"].auto_embedding
    assert info["predictor"] == "attractor", info["reason"]
    assert info["trial"]["ratio"] < auto_embedding.TRIAL_BELOW
    w = {m: _windows(res, sc) for m, res in r.items()}
    for window in ("learning", "steady"):
        assert w["auto"][window] <= w["estimate"][window]
    est, att, auto = (w[m]["steady"] for m in ("estimate", "attractor", "auto"))
    assert att < 0.6 * est                      # the fixed predictor's gain is large here
    assert (est - auto) / (est - att) >= 0.8    # and auto keeps at least 80 % of it


def test_square_wave_one_step_judge_gave_it_up(square):
    """The case that failed before: the gated one-step rule runs the estimate here."""
    sc, r = square
    spec = next(s for s in sc.runs() if s.mode == "auto")
    eng = make_engine("harness")

    def run(ctrl, plant):
        return eng.run(spec.replace(controller=ctrl, plant=plant))

    def warm(ctrl, plant):
        return eng.run(spec.replace(controller=ctrl, plant=plant, t_end=spec.auto_warmup))
    _, ctrl, info = auto_embedding.run_auto(run, warm, spec, spec.controller, spec.plant,
                                            judge="one-step")
    assert info["predictor"] == "estimate" and "trial" not in info


def test_trial_is_the_runs_first_seconds(square):
    """The trial is the auto run's own first auto_warmup seconds, bit for bit (same settings,
    inputs and numbers), so it judges what the run will do there."""
    sc, r = square
    res = r["auto"]
    spec = res.spec
    trial = make_engine("harness").run(spec.replace(t_end=spec.auto_warmup))
    k = trial.data["theta1"].size
    assert np.array_equal(trial.data["theta1"], res.data["theta1"][:k])
    k0, k1 = auto_embedding.warmup_segment(spec.params().ref_ramp, spec.auto_warmup, spec.Ts)
    e = trial.data["ref1"][k0:k1] - trial.data["theta1"][k0:k1]
    assert np.sqrt(np.mean(e ** 2)) == pytest.approx(
        res.auto_embedding["trial"]["attractor_rms"], rel=1e-12)


#: the two rate paths: the encoder's backward difference, the controller's own from the angle
RATE_PATHS = {"difference": (), "angle": ("controller.rate_source=angle",)}


def _encoder_ratios(bits: int, mode: str, path: str = "difference"):
    """(seed, window, mode's error / the estimate's) of the encoder at three mountings."""
    for seed in (1, 2, 3):
        sc, r = _runs("encoder", [f"encoder.bits={bits}", f"encoder.seed={seed}",
                                  *RATE_PATHS[path]], ("estimate", mode))
        w = {m: _windows(res, sc) for m, res in r.items()}
        for window in ("learning", "steady"):
            yield seed, window, w[mode][window] / w["estimate"][window]


@pytest.mark.parametrize("path", list(RATE_PATHS))
@pytest.mark.parametrize("bits", [12, 14])
def test_encoder_auto_never_worse_than_the_estimate(bits, path):
    for seed, window, ratio in _encoder_ratios(bits, "auto", path):
        assert ratio <= 1.0000001, (seed, window)


@pytest.mark.xfail(strict=True, reason=(
    "through a 12- or 14-bit encoder the fixed predictor (q 3, tau 80 ms, N 16) is 1.27..1.83x "
    "the estimate with the rate by backward difference, 1.08..1.91x with rate_source = angle "
    "(harness/bench/bench_encoder.py [--set controller.rate_source=angle]): the "
    "quantization noise (sigma_omega 16..63 mrad/s) enters d_est and the library's coordinates, "
    "so the N = 16 neighbours are picked by noise and their local fit passes more noise than "
    "the estimate; more neighbours average it (N = 64: 0.97..1.43x; q 6, tau 20 ms, N 48: "
    "1.00..1.05x), the gate is not the cause (gate 0: up to 3.0x); a noise-aware predictor is "
    "a change of the controller's predictor, not made here"))
@pytest.mark.parametrize("path", list(RATE_PATHS))
@pytest.mark.parametrize("bits", [12, 14])
def test_encoder_fixed_attractor_within_5_percent_of_the_estimate(bits, path):
    for seed, window, ratio in _encoder_ratios(bits, "attractor", path):
        assert ratio <= 1.05, (seed, window)
