"""The scenario predictor setting ``auto``: choose q, tau, N and ridge on a warm-up run.

``predictor = "auto"`` (in any controller table of a scenario, or the bare mode name ``auto``)
is not a predictor of the controller FMU. Before such a run, :func:`resolve_auto`

1. runs the same controller and plant values with ``predictor = "estimate"`` (the DOB alone)
   for ``scenario.auto_warmup`` seconds, through the runner it is given (the same engine as
   the run itself: on the harness engine a co-simulation of the FMUs);
2. takes the DOB estimate ``d_est1`` of the samples ``ref_ramp <= t < auto_warmup`` (the
   reference ramp is start-up, not the steady disturbance);
3. calls :func:`harness.embedding.recommend` on it with its defaults (the same choice as
   ``attractor-dob embed`` makes on that series) and, as ``base``, the run's own attractor
   settings (library_size, theiler, gate, ...), which the online validation then uses;
4. returns the run's controller values with ``predictor = "attractor"`` and the chosen
   ``q``, ``tau`` (a whole multiple of Ts: the selection works in samples), ``N`` and
   ``ridge``; every other value is the run's own;
5. unless the validation says the predictor does not help: when the chosen settings, as they
   run (gate included), forecast the warm-up's d_est1 one step ahead with an NRMSE above
   :data:`HELPS_BELOW` times that of persistence (feeding back the estimate itself), the run
   is ``predictor = "estimate"`` instead and the record says so (``predictor``, ``reason``).

The segment must hold at least :data:`MIN_SAMPLES` samples; :class:`harness.scenario.scenarios.Scenario`
checks that, and ``ref_ramp < auto_warmup <= t_end``, before any FMU is loaded. The cost is one
warm-up run plus the selection (about 5..15 s for the 1,700 samples of the default 20 s warm-up
of the paper scenario, roughly linear in the samples).

A warm-up that stops before ``auto_warmup`` (an engine error, a diverged state) or a failed
selection raises :class:`AutoEmbeddingError`; :func:`run_auto` turns that into a failed run
with the reason, as a failed engine run is, so the scenario's other modes still run.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

__all__ = ["AUTO", "MIN_SAMPLES", "HELPS_BELOW", "AutoEmbeddingError", "predictor_helps", "is_auto", "warmup_segment",
           "warmup_scenario", "resolve_auto", "run_auto"]

#: The scenario-level predictor setting resolved here.
AUTO = "auto"
#: Fewest samples of d_est1 after the reference ramp that the selection is given (half of them
#: are the validation's warm-up, so fewer leave too few scored predictions to compare q by).
MIN_SAMPLES = 500


#: The attractor predictor is run only when its validated one-step NRMSE on the warm-up's
#: d_est1 is below this fraction of persistence's (see the module docstring). Measured on the
#: 11 rows of harness.bench.bench_method with the rule off (harness.bench.bench_auto
#: --helps-below inf, docs/embedding.md): auto was worse than the estimate in the three rows
#: whose ratio was 0.97..1.00 (Ts 20 ms g 100, rate noise 10 mrad/s, chaos: up to 1.49x in the
#: learning window), better or equal in every row at 0.90 or below; two rows at 0.97..0.98
#: that auto won (external, b2 = 0.01) are given up for that.
HELPS_BELOW = 0.95


def predictor_helps(rec, helps_below: float = HELPS_BELOW) -> tuple[bool, str]:
    """Whether a :class:`harness.embedding.Recommendation` says the attractor
    predictor helps: (``rec.nrmse < helps_below * rec.persistence``, the reason in words).
    Without a validation (NaN) it is taken to help, as before this rule. ``helps_below`` must
    be a number > 0 (``math.inf``: always helps)."""
    if isinstance(helps_below, bool) or not isinstance(helps_below, (int, float)) \
            or not helps_below > 0:
        from dobcore.errors import ParameterError
        raise ParameterError("helps_below", helps_below, "a number > 0 (a fraction of "
                             "persistence's NRMSE; inf: always the attractor predictor)")
    ratio = rec.nrmse / rec.persistence if rec.persistence > 0 else math.nan
    if not math.isfinite(ratio):
        return True, "no validation figure: the attractor predictor as chosen"
    verdict = ratio < helps_below
    return verdict, (f"one-step NRMSE {rec.nrmse:.3g} as it runs against persistence's "
                     f"{rec.persistence:.3g} (ratio {ratio:.2f}, "
                     + ("below" if verdict else "not below") + f" {helps_below:g}): "
                     + ("the attractor predictor" if verdict else
                        "the predictor does not help here, the run uses the DOB estimate"))


class AutoEmbeddingError(RuntimeError):
    """The warm-up run or the selection of an ``auto`` mode failed; the message says why."""


def is_auto(ctrl: dict) -> bool:
    """Whether a run's controller values ask for the automatic embedding."""
    return ctrl.get("predictor") == AUTO


def warmup_segment(ref_ramp: float, warmup: float, Ts: float) -> tuple[int, int]:
    """Sample indices ``(k0, k1)`` of the segment ``ref_ramp <= k Ts < warmup`` (times in s,
    compared with a tolerance of 1e-9 Ts); ``k1 - k0`` is its length in samples."""
    k0 = math.ceil(ref_ramp / Ts - 1e-9)
    k1 = int(round(warmup / Ts))
    return k0, k1


def warmup_scenario(scenario):
    """The scenario whose runs last ``scenario.auto_warmup`` seconds (for a warm-up runner)."""
    return dataclasses.replace(scenario, t_end=scenario.auto_warmup)


def resolve_auto(runner, scenario, ctrl: dict, plant: dict,
                 helps_below: float = HELPS_BELOW) -> tuple[dict, dict]:
    """Resolve one ``auto`` run: warm-up with the DOB estimate, then choose the embedding.

    Parameters
    ----------
    runner : callable
        ``runner(controller_values, plant_values) -> LoopResult``, run for at least
        ``scenario.auto_warmup`` s (a longer record is cut there, so the scenario's own
        runner works too, at the cost of a longer warm-up run).
    scenario : harness.scenario.scenarios.Scenario
        Gives ``auto_warmup`` (s).
    ctrl, plant : dict
        The run's controller values (``predictor = "auto"``) and plant values.
    helps_below : float
        See :func:`predictor_helps` (``math.inf``: always the attractor predictor).

    Returns
    -------
    (dict, dict)
        The controller values to run (``predictor = "attractor"`` with the chosen q, tau, N,
        ridge, or ``"estimate"`` when the predictor does not help), and the record of the
        choice for metrics.json: ``q``, ``tau`` (s), ``lag_samples``, ``N``, ``ridge``,
        ``delay_rule``, ``nrmse`` and ``persistence_nrmse`` (the validation's, as it runs),
        ``predictor`` (what runs), ``reason``, ``warmup_s``, ``segment_s`` ([from, to) in s),
        ``samples``, ``warmup_wall_s``, ``selection_wall_s`` and ``notes`` (why, in words).

    Raises
    ------
    AutoEmbeddingError
        The warm-up failed or diverged, or the selection refused the series.
    """
    from dobcore.errors import DobError
    from dobcore.fmu.variables import params_from_values
    from harness.embedding import recommend

    params = params_from_values(dict(ctrl, predictor="attractor")).validate()
    Ts, warmup = params.Ts, float(scenario.auto_warmup)
    t0 = time.perf_counter()
    res = runner(dict(ctrl, predictor="estimate"), plant)
    t1 = time.perf_counter()
    k0, k1 = warmup_segment(params.ref_ramp, warmup, Ts)
    d = np.asarray(res.data["d_est1"], dtype=float)
    if d.size < k1:
        raise AutoEmbeddingError(
            f"auto embedding: the {warmup:g} s warm-up with predictor estimate failed: "
            f"{res.error or f'{d.size} of {k1} samples recorded'}")
    try:
        rec = recommend(d[k0:k1], Ts, base=params.attractor, name="warm-up d_est1")
    except DobError as exc:
        raise AutoEmbeddingError(f"auto embedding: the selection failed on the warm-up's "
                                 f"d_est1 ({k1 - k0} samples): {exc}") from None
    t2 = time.perf_counter()
    helps, reason = predictor_helps(rec, helps_below)
    resolved = dict(ctrl, predictor="attractor" if helps else "estimate", q=rec.q, tau=rec.tau,
                    N=rec.N, ridge=rec.ridge)
    try:
        params_from_values(resolved).validate()
    except DobError as exc:  # the selection validates against Ts; this is a safety net
        raise AutoEmbeddingError(f"auto embedding: the chosen settings are refused: {exc}") \
            from None
    info = {"q": rec.q, "tau": rec.tau, "lag_samples": rec.lag, "N": rec.N, "ridge": rec.ridge,
            "delay_rule": rec.delay_rule, "nrmse": _number(rec.nrmse),
            "persistence_nrmse": _number(rec.persistence), "predictor": resolved["predictor"],
            "reason": reason, "warmup_s": warmup, "segment_s": [round(k0 * Ts, 12), round(k1 * Ts, 12)],
            "samples": k1 - k0,
            "warmup_wall_s": t1 - t0, "selection_wall_s": t2 - t1, "notes": list(rec.notes)}
    return resolved, info


def _number(v: float):
    return float(v) if math.isfinite(v) else None


def run_auto(runner, warmup_runner, scenario, ctrl: dict, plant: dict,
             helps_below: float = HELPS_BELOW):
    """Resolve an ``auto`` run with ``warmup_runner`` (see :func:`resolve_auto`) and run it
    with ``runner``; return ``(LoopResult, controller values run, choice record)``.

    If the resolution fails, the result is an empty record whose ``error`` gives the reason,
    the controller values are the run's with ``predictor = "attractor"`` (so that metrics can
    read Ts, ref_freq1 and tau_max1), and the choice record is ``{"warmup_s", "error"}``.
    """
    from harness.engine.record import COLUMNS, LoopResult

    try:
        resolved, info = resolve_auto(warmup_runner, scenario, ctrl, plant, helps_below)
    except AutoEmbeddingError as exc:
        empty = {c: np.zeros(0) for c in COLUMNS}
        return (LoopResult(empty, str(exc)), dict(ctrl, predictor="attractor"),
                {"warmup_s": float(scenario.auto_warmup), "error": str(exc)})
    return runner(resolved, plant), resolved, info
