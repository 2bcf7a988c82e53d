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
5. unless the predictor, run as it will run, does not help: a second warm-up run of
   ``auto_warmup`` s with the chosen settings (and a third with the run's own attractor
   settings, the scenario's q, tau, N, ridge; the one that tracks better in its trial is kept,
   ``settings`` = ``"selection"`` or ``"given"``) (the closed loop with its gate, blend and library
   as the run will have them: the run's first ``auto_warmup`` s, the same inputs, the same
   numbers) is compared with the estimate's warm-up, theta1 RMS error over ``ref_ramp <= t <
   auto_warmup``; when the predictor's is not below :data:`TRIAL_BELOW` times the estimate's
   the run is ``predictor = "estimate"`` instead and the record says so (``predictor``,
   ``reason``, ``trial``). ``judge = "one-step"`` keeps the earlier rule (the chosen settings'
   gated one-step NRMSE on the warm-up's d_est1 below :data:`HELPS_BELOW` times
   persistence's), which gave up large periodic wins: a gated one-step score on a 20 s
   warm-up is near persistence's where the library is still sparse (a +-2 N m square-wave
   disturbance: 0.98 of persistence, while the fixed predictor is 2.4x better than the
   estimate in the steady window), and it did not see the closed-loop losses of rows whose
   one-step score was good (Ts 20 ms, g 100: 0.16 of persistence ungated).

The segment must hold at least :data:`MIN_SAMPLES` samples; :class:`harness.scenario.scenarios.Scenario`
checks that, and ``ref_ramp < auto_warmup <= t_end``, before any FMU is loaded. The cost is two
warm-up runs (the estimate's and the trial: 0.14..0.44 s each through the FMUs, median 0.22 s
over the rows of harness.bench.bench_auto) plus the selection (about 5..15 s for the 1,700
samples of the default 20 s warm-up of the paper scenario, roughly linear in the samples).

A warm-up that stops before ``auto_warmup`` (an engine error, a diverged state) or a failed
selection raises :class:`AutoEmbeddingError`; :func:`run_auto` turns that into a failed run
with the reason, as a failed engine run is, so the scenario's other modes still run.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

__all__ = ["AUTO", "MIN_SAMPLES", "HELPS_BELOW", "TRIAL_BELOW", "JUDGES", "trial_helps",
           "AutoEmbeddingError", "predictor_helps", "is_auto", "warmup_segment",
           "warmup_scenario", "resolve_auto", "run_auto"]

#: The scenario-level predictor setting resolved here.
AUTO = "auto"
#: Fewest samples of d_est1 after the reference ramp that the selection is given (half of them
#: are the validation's warm-up, so fewer leave too few scored predictions to compare q by).
MIN_SAMPLES = 500


#: The attractor predictor is run only when its validated one-step NRMSE on the warm-up's
#: d_est1 is below this fraction of persistence's (see the module docstring). Measured on the
#: 11 rows of harness.bench.bench_method with the rule off (harness.bench.bench_auto
#: --helps-below inf, docs/use/embedding.md): auto was worse than the estimate in the three rows
#: whose ratio was 0.97..1.00 (Ts 20 ms g 100, rate noise 10 mrad/s, chaos: up to 1.49x in the
#: learning window), better or equal in every row at 0.90 or below; two rows at 0.97..0.98
#: that auto won (external, b2 = 0.01) are given up for that.
HELPS_BELOW = 0.95
#: The attractor predictor is run only when its closed-loop warm-up trial tracks with a theta1
#: RMS error below this fraction of the estimate's over the same samples (``judge = "trial"``).
#: Measured on the rows of harness.bench.bench_auto (docs/use/embedding.md): the trials of the rows
#: the chosen settings win are 0.50..0.99 of the estimate (plant.b2 = 0.01 0.989, external
#: 0.991), of those they lose 1.00..1.44 (a 12-bit encoder 1.000: the gate keeps the trial on
#: the estimate while the library is sparse, the loss comes later); chaos, 0.997, is given up.
TRIAL_BELOW = 0.995
#: How an ``auto`` run judges whether the predictor helps (see the module docstring).
JUDGES = ("trial", "one-step")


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


def _tracking_rms(res, k0: int, k1: int) -> float:
    """theta1 RMS error (rad) of a record over samples k0 .. k1 - 1 (NaN when not reached)."""
    e = np.asarray(res.data["ref1"], float)[k0:k1] - np.asarray(res.data["theta1"], float)[k0:k1]
    return float(np.sqrt(np.mean(e ** 2))) if e.size == k1 - k0 and e.size else math.nan


def trial_helps(est_rms: float, trial_rms: float,
                trial_below: float | None = None) -> tuple[bool, str]:
    """Whether the closed-loop trial of the chosen settings helps: (``trial_rms < trial_below
    * est_rms``, the reason in words; ``trial_below`` default :data:`TRIAL_BELOW`, read when
    called); a trial that failed or diverged (NaN) does not."""
    trial_below = TRIAL_BELOW if trial_below is None else trial_below
    ratio = trial_rms / est_rms if est_rms > 0 else math.nan
    verdict = math.isfinite(ratio) and ratio < trial_below
    return verdict, (f"closed-loop warm-up trial: theta1 RMS error {trial_rms * 1e3:.3g} mrad "
                     f"with the predictor against {est_rms * 1e3:.3g} with the estimate (ratio "
                     f"{ratio:.2f}, " + ("below" if verdict else "not below")
                     + f" {trial_below:g}): " + ("the attractor predictor" if verdict else
                                                 "the predictor does not help here, the run "
                                                 "uses the DOB estimate"))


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
                 helps_below: float = HELPS_BELOW, judge: str = "trial") -> tuple[dict, dict]:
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
        See :func:`predictor_helps` (``math.inf``: always the attractor predictor, whatever
        the judge).
    judge : str
        ``"trial"`` (a closed-loop warm-up run with the chosen settings, :func:`trial_helps`)
        or ``"one-step"`` (:func:`predictor_helps` alone).

    Returns
    -------
    (dict, dict)
        The controller values to run (``predictor = "attractor"`` with the chosen q, tau, N,
        ridge, or ``"estimate"`` when the predictor does not help), and the record of the
        choice for metrics.json: ``q``, ``tau`` (s), ``lag_samples``, ``N``, ``ridge``,
        ``delay_rule``, ``nrmse`` and ``persistence_nrmse`` (the validation's, as it runs),
        ``predictor`` (what runs), ``reason``, ``warmup_s``, ``segment_s`` ([from, to) in s),
        ``samples``, ``warmup_wall_s``, ``selection_wall_s``, ``notes`` (why, in words) and,
        judged by trial, ``settings`` (``"selection"``: the chosen embedding, ``"given"``: the
        run's own, whichever tracked better) and ``trial`` (``estimate_rms``, ``attractor_rms``
        in rad, ``ratio``, ``wall_s``, ``candidates``: each candidate's attractor_rms).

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
    if judge not in JUDGES:
        raise AutoEmbeddingError(f"auto embedding: judge = {judge!r}: allowed {', '.join(JUDGES)}")
    chosen = dict(ctrl, predictor="attractor", q=rec.q, tau=rec.tau, N=rec.N, ridge=rec.ridge)
    try:
        params_from_values(chosen).validate()
    except DobError as exc:  # the selection validates against Ts; this is a safety net
        raise AutoEmbeddingError(f"auto embedding: the chosen settings are refused: {exc}") \
            from None
    helps, reason = predictor_helps(rec, helps_below)
    trial, source = None, "selection"
    if judge == "trial" and math.isfinite(helps_below):
        given = dict(ctrl, predictor="attractor")
        source, chosen, trial = _best_trial(runner, {"selection": chosen, "given": given}, plant,
                                            res, k0, k1)
        att = trial["attractor_rms"]
        helps, reason = trial_helps(trial["estimate_rms"], math.nan if att is None else att)
        if source == "given":
            reason += "; the run's own settings tracked better in their trial than the selection's"
    a = params_from_values(dict(chosen, predictor="attractor")).attractor
    resolved = dict(chosen, predictor="attractor" if helps else "estimate", q=a.q, tau=a.tau,
                    N=a.N, ridge=a.ridge)
    info = {"q": a.q, "tau": a.tau, "lag_samples": a.lag_samples(Ts), "N": a.N,
            "ridge": a.ridge, "delay_rule": rec.delay_rule, "nrmse": _number(rec.nrmse),
            "persistence_nrmse": _number(rec.persistence), "predictor": resolved["predictor"],
            "reason": reason, "warmup_s": warmup, "segment_s": [round(k0 * Ts, 12), round(k1 * Ts, 12)],
            "samples": k1 - k0, "settings": source,
            "warmup_wall_s": t1 - t0, "selection_wall_s": t2 - t1, "notes": list(rec.notes)}
    if trial is not None:
        info["trial"] = trial
    return resolved, info


def _best_trial(runner, candidates: dict, plant: dict, est_res, k0: int, k1: int):
    """``(name, controller values, trial)`` of the candidate (name -> controller values; the
    selection's first, the run's own second, the same settings tried once) whose closed-loop
    trial tracks best; each trial records the others' figures under ``candidates``."""
    trials, seen = {}, []
    for name, values in candidates.items():
        if values in seen:
            continue
        seen.append(values)
        trials[name] = _trial(runner, values, plant, est_res, k0, k1)

    def key(name):
        att = trials[name]["attractor_rms"]
        return math.inf if att is None else att
    best = min(trials, key=key)
    out = dict(trials[best], candidates={n: t["attractor_rms"] for n, t in trials.items()})
    return best, candidates[best], out


def _trial(runner, chosen: dict, plant: dict, est_res, k0: int, k1: int) -> dict:
    """The closed-loop warm-up trial of the chosen settings against the estimate's warm-up
    ``est_res``: both theta1 RMS errors (rad) over samples k0 .. k1 - 1, their ratio, the
    trial's wall time (s)."""
    t0 = time.perf_counter()
    res = runner(chosen, plant)
    est, att = _tracking_rms(est_res, k0, k1), _tracking_rms(res, k0, k1)
    if res.error:
        att = math.nan
    return {"estimate_rms": est, "attractor_rms": _number(att),
            "ratio": _number(att / est if est > 0 else math.nan),
            "wall_s": time.perf_counter() - t0}


def _number(v: float):
    return float(v) if math.isfinite(v) else None


def run_auto(runner, warmup_runner, scenario, ctrl: dict, plant: dict,
             helps_below: float = HELPS_BELOW, judge: str = "trial"):
    """Resolve an ``auto`` run with ``warmup_runner`` (see :func:`resolve_auto`) and run it
    with ``runner``; return ``(LoopResult, controller values run, choice record)``.

    If the resolution fails, the result is an empty record whose ``error`` gives the reason,
    the controller values are the run's with ``predictor = "attractor"`` (so that metrics can
    read Ts, ref_freq1 and tau_max1), and the choice record is ``{"warmup_s", "error"}``.
    """
    from harness.engine.record import COLUMNS, LoopResult

    try:
        resolved, info = resolve_auto(warmup_runner, scenario, ctrl, plant, helps_below, judge)
    except AutoEmbeddingError as exc:
        empty = {c: np.zeros(0) for c in COLUMNS}
        return (LoopResult(empty, str(exc)), dict(ctrl, predictor="attractor"),
                {"warmup_s": float(scenario.auto_warmup), "error": str(exc)})
    return runner(resolved, plant), resolved, info
