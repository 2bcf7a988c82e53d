"""The run pipeline, once: a :class:`~harness.scenario.runspec.RunSpec` on an engine -> its record and metrics.

``attractor-dob run`` (:func:`run_scenario`) and ``attractor-dob sweep`` (one :func:`run_one` per
point) both come through here, so that a sweep row carries the metrics a run reports.

    run_one(engine, spec) -> (LoopResult, metrics)

``engine``: an :class:`harness.engine.Engine` that can run (:func:`harness.engine.make_engine`);
``spec``: one :class:`harness.scenario.runspec.RunSpec` (e.g. an item of ``Scenario.runs()``). ``metrics``:
the keys of :data:`harness.report.metrics.METRIC_KEYS`, ``auto_embedding`` for an ``auto`` run, and the
learning-window keys :data:`harness.report.metrics.WINDOW_KEYS` of this run alone. A run alone has no
baseline, so ``predictor_helps_from`` is NaN and ``predictor_baseline`` None there; only
:func:`run_scenario`, which has the scenario's ``estimate`` run beside it, fills them.
"""
from __future__ import annotations

import time
from pathlib import Path

from tqdm import tqdm

from harness.engine.record import LoopResult
from harness.engine import make_engine
from harness.report.metrics import compute_metrics, window_metrics

__all__ = ["run_one", "run_metrics", "run_scenario"]


def run_metrics(res: LoopResult, spec) -> dict:
    """metrics.json's entry of one run without the learning window
    (:func:`harness.report.metrics.compute_metrics`), from the spec that ran (an ``auto`` run's chosen
    embedding, recorded under ``auto_embedding``)."""
    p = res.spec.params()
    m = compute_metrics(res.data, metrics_from=spec.metrics_from, t_end=spec.t_end,
                        ref_freq=p.ref_freq1, tau_max=p.tau_max1, error=res.error)
    if res.auto_embedding is not None:
        m["auto_embedding"] = res.auto_embedding
    return m


def run_one(engine, spec) -> tuple[LoopResult, dict]:
    """Run ``spec`` on ``engine`` (``engine.run(spec)``; an ``auto`` predictor's warm-up and
    selection first) and score it: ``(record, metrics)``, see the module's docstring. A failed
    or diverged run is a result too: ``record.error`` says why, ``metrics["diverged"]`` is True."""
    res = engine.run(spec)
    m = run_metrics(res, spec)
    key = spec.key
    m.update(window_metrics({key: res.data}, {key: dict(res.spec.controller)},
                            metrics_from=spec.metrics_from)[key])
    return res, m


def run_scenario(scenario, out: Path, *, engine: str = "harness", dist: Path | None = None,
                 progress: bool = True, notes: list[str] | None = None) -> dict:
    """Run every (variant, mode) of ``scenario`` (its :class:`harness.scenario.runspec.RunSpec`\\ s) on
    ``make_engine(engine, dist)`` through :func:`run_one` and write the outputs; return metrics.json.

    A run whose predictor is ``auto`` is first resolved by :mod:`harness.engine.auto` on a
    warm-up run through the same engine; ``doc["modes"][key]["auto_embedding"]`` records the
    choice, and the run's wall time includes the warm-up and the selection. ``notes``: lines
    the command printed (a fallback engine, ...), repeated in the report."""
    from harness.report import write_outputs

    eng = make_engine(engine, dist)
    eng.check_master(scenario.master, scenario.comm_divisor)  # refused before any work
    records, metrics, errors, timings, ran = {}, {}, {}, {}, {}
    bar = tqdm(list(scenario.runs()), desc=f"{scenario.name}", unit="run", disable=not progress)
    for spec in bar:
        key = spec.key
        bar.set_postfix_str(key)
        t0 = time.perf_counter()
        res, metrics[key] = run_one(eng, spec)
        timings[key] = time.perf_counter() - t0
        records[key], ran[key] = res.data, res.spec
        if res.error:
            errors[key] = res.error
    bar.close()
    controls = {k: dict(s.controller) for k, s in ran.items()}
    # the learning window against the scenario's baseline run (predictor_helps_from)
    for key, extra in window_metrics(records, controls, metrics_from=scenario.metrics_from).items():
        metrics[key].update(extra)
    return write_outputs(out, scenario, records, metrics, errors, engine=engine, timings=timings,
                         controls=controls, specs=ran, notes=notes)
