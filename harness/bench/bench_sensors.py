"""Encoders, two actuated axes, ties: the figures of docs/fmu/sensors-and-axes.md (issue 22).

Three tables, each from the code it describes:

1. ``rate_source``: the paper scenario's loop (:func:`harness.engine.reference.run_reference_loop`,
   the compiled kernel on the RK4 plant, the same records as the FMUs through the harness
   master), theta1 RMS tracking error over 30..60 s with the rate measured (``input``) and
   formed from the clean angle (``angle``, ``angle_lead``), estimate and attractor.
2. Two actuated axes: the stable range of the DOB cutoff (:func:`dobcore.two_axis.cutoff_limit`)
   for Ts = 5, 10, 20 ms at the paper's nominal inertias and gains, and the fraction of torque
   samples at the +-30 N m limit over 10..20 s (estimate) just inside (0.96 g_max), just outside
   (1.04 g_max) and at the default g = 100.
   The same with white stand-ins for 14- and 12-bit encoder noise (:func:`angle_noise_table`).
3. Ties: one-step predictions of a series with many exact ties (a gauged flow with dry spells,
   :func:`dry_spell_flow`) by the specification and by the kernel: how many differ by more than
   1e-9 of the range, and the largest difference.

    python -m harness.bench.bench_sensors

A benchmark script, not a test (tests/controller_fmu/test_rate_from_angle.py, tests/controller_fmu/test_two_axis.py and
tests/kernel/test_neighbour_ties.py assert what these tables show).
"""
from __future__ import annotations

import math

import numpy as np


def _rms_steady(r, t_from=30.0):
    keep = r["time"] >= t_from
    return float(np.sqrt(np.mean((r["theta1"][keep] - r["ref1"][keep]) ** 2)))


def _plant():
    from plant_model.reference import PlantParams
    return PlantParams(Jm1=0.5, b1=0.01, b2=0.1)


def rate_source_table() -> list[str]:
    from dobcore.params import ControllerParams
    from harness.engine.reference import run_reference_loop
    rows = ["| predictor | input (mrad) | angle (mrad) | angle_lead (mrad) | angle / input | angle_lead / input |",
            "|---|---|---|---|---|---|"]
    for pred in ("estimate", "attractor"):
        e = [_rms_steady(run_reference_loop(ControllerParams(predictor=pred, rate_source=rs), _plant(), t_end=60.0))
             for rs in SOURCES]
        rows.append(f"| {pred} | {1e3 * e[0]:.3f} | {1e3 * e[1]:.3f} | {1e3 * e[2]:.3f} | {e[1] / e[0]:.2f} | "
                    f"{e[2] / e[0]:.2f} |")
    return rows


SOURCES = ("input", "angle", "angle_lead")


def angle_noise_table() -> list[str]:
    """White stand-ins for encoder noise (issue 22): angle sigma = LSB / sqrt(12) of a B-bit
    encoder; the rate input (rate_source = input) gets sqrt(2) sigma / Ts, as a backward
    difference would have; rate_source = angle reads only the noisy angle."""
    from dobcore.params import ControllerParams
    from harness.scenario.disturbances import MeasurementNoise
    from harness.engine.reference import run_reference_loop
    rows = ["| encoder | predictor | input (mrad) | angle (mrad) | angle_lead (mrad) |", "|---|---|---|---|---|"]
    for bits in (14, 12):
        sig = 2 * math.pi / 2 ** bits / math.sqrt(12)
        noise = MeasurementNoise(theta_sigma=sig, omega_sigma=math.sqrt(2) * sig / 0.01, seed=1)
        for pred in ("estimate", "attractor"):
            e = [_rms_steady(run_reference_loop(ControllerParams(predictor=pred, rate_source=rs), _plant(),
                                                t_end=60.0, noise=noise)) for rs in SOURCES]
            rows.append(f"| {bits} bit | {pred} | {1e3 * e[0]:.3f} | {1e3 * e[1]:.3f} | {1e3 * e[2]:.3f} |")
    return rows


def _saturation(g, Ts):
    from dobcore.params import ControllerParams
    from harness.engine.reference import run_reference_loop
    r = run_reference_loop(ControllerParams(Ts=Ts, actuated2=True, dob_cutoff=g, predictor="estimate"), _plant(),
                           t_end=20.0)
    late = r["time"] >= 10.0
    return float(np.mean(np.abs(np.vstack([r["tau1"][late], r["tau2"][late]])) >= 30.0 - 1e-9))


def two_axis_table() -> list[str]:
    from dobcore.params import ControllerParams
    from dobcore.two_axis import cutoff_limit
    rows = ["| Ts (ms) | stable g (rad/s) | worst cos theta2 | saturated at 0.96 g_max | at 1.04 g_max | at g = 100 |",
            "|---|---|---|---|---|---|"]
    for Ts in (0.005, 0.01, 0.02):
        g_max, c = cutoff_limit(ControllerParams(Ts=Ts, actuated2=True, dob_cutoff=1e4))
        if g_max == 0.0:
            rows.append(f"| {1e3 * Ts:g} | none | {c:g} | - | - | {_saturation(100.0, Ts):.0%} |")
            continue
        inside, outside = _saturation(0.96 * g_max, Ts), _saturation(1.04 * g_max, Ts)
        rows.append(f"| {1e3 * Ts:g} | < {g_max:.4g} | {c:g} | {inside:.0%} | {outside:.0%} | "
                    f"{_saturation(100.0, Ts):.0%} |")
    return rows


def dry_spell_flow(n: int = 3000, seed: int = 2) -> np.ndarray:
    """Daily flows with long dry spells: a yearly and a 50-day wave with noise, less 50, floored
    at 0 and rounded to whole units (1,684 exact zeros, 451 distinct values in 3,000)."""
    t = np.arange(n)
    rng = np.random.default_rng(seed)
    wet = 300 * np.sin(2 * np.pi * t / 365.0) + 200 * np.sin(2 * np.pi * t / 50.0) + rng.normal(0, 60, n)
    return np.round(np.maximum(wet - 50.0, 0.0))


def ties_table() -> list[str]:
    from dobcore.kernel import compiled
    from dobcore.params import AttractorParams
    from dobcore.predictors import AttractorPredictor, predict_series
    s = dry_spell_flow()
    rows = ["| setting | predictions differing (of 3000) | largest difference |", "|---|---|---|"]
    for extra in ({}, {"search": "exact"}, {"expansion": "nearest", "q": 2, "N": 8}):
        p = AttractorParams(tau=0.01, **extra)
        d = np.abs(predict_series(AttractorPredictor(p, 0.01), s) - np.asarray(compiled.predict_series(p, 0.01, s)))
        name = ", ".join(f"{k} = {v}" for k, v in extra.items()) or "defaults (tau = 1 sample)"
        rows.append(f"| {name} | {int(np.sum(d > 1e-9 * np.ptp(s)))} | {d.max():.2g} |")
    return rows


def main() -> int:
    for title, table in (("rate from the angle (paper scenario, 30..60 s)", rate_source_table),
                         ("with white stand-ins for encoder noise (seed 1)", angle_noise_table),
                         ("two actuated axes", two_axis_table), ("ties (spec vs kernel)", ties_table)):
        print(f"\n{title}\n")
        print("\n".join(table()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
