"""Writes a scenario's outputs: metrics.json, one CSV per run, figures, report.md and
report.html.

The report opens with a paragraph made from the metrics (:func:`harness.report.summary.summary`): which run tracks
best, its theta1 RMS error against the DOB estimate alone and against no compensation, over
which window, why (the one-sample delay of the DOB estimate that a predictor removes) and the
caveats that apply (saturation, chatter, a diverged run with the FMU's message, a Jacobi
master). Then the metrics table, the definition of every metric in it (from the docstring of
:mod:`harness.report.metrics`), the paper, the figures with their captions, and the settings.

Figures are drawn per variant of the scenario from its runs' own RunSpecs (Ts, tau, q, the
torque limit): :func:`harness.report.summary.run_specs`; metrics.json's ``figures`` records what each was drawn with. A figure that cannot be drawn is named in the report
with the reason; it never stops the report.

``report.md`` and ``report.html`` are rendered from one list of blocks (:class:`harness.report.document.Document`);
the HTML is one self-contained file, every figure embedded as a base64 PNG.

Re-using an output folder: the run removes the files the previous run there wrote (listed in
its metrics.json under ``files``; for a folder of an older version, the CSVs of the runs its
metrics.json names and the figure names a run writes) and nothing else, so a folder never
mixes two runs' outputs while a user's own files in it stay.

The package: :mod:`.summary` (the first paragraph and the per-run settings), :mod:`.figures`
(figure jobs, drawn in parallel), :mod:`.document` (the md/html document), :mod:`.outputs` (the
run folder's files), :mod:`.metrics` and :mod:`.plots`; this module writes them all
(:func:`write_outputs`).
"""
from __future__ import annotations

import json
from pathlib import Path

from harness.report.summary import (PAPER, _auto_line, _finite, _fmt, _jsonable, _label, _one_line, _pct,
                                    run_settings, run_specs, summary)
from harness.report.figures import _figure_jobs, render_figures
from harness.report.document import Document, _definitions_rows, _master_text, master_of
from harness.report.outputs import previous_outputs, write_csv

__all__ = ["write_outputs", "write_csv"]


def write_outputs(out: Path, scenario, records: dict, metrics: dict, errors: dict,
                  *, engine: str, timings: dict, controls: dict | None = None,
                  specs: dict | None = None, notes: list[str] | None = None) -> dict:
    """Write everything under ``out``; return the metrics document.

    ``doc["master"]`` is the master the engine actually ran (:func:`master_of`);
    ``doc["settings"]["master"]`` stays what the scenario asked for; ``doc["files"]`` lists
    the files written (the next run into ``out`` removes them first); ``doc["figures"]`` one
    entry per figure drawn: its ``file``, ``variant``, ``figure`` (stem) and the settings it
    was drawn with (the attractor's ``run``, ``Ts``, ``tau``, ``q`` and ``lag``, from that
    run's own RunSpec). ``specs`` maps run keys to the RunSpecs that ran and ``controls`` to
    the controller values that ran (see :func:`run_specs`); ``notes`` are lines the command
    said while it ran (a fallback engine, ...), repeated in the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for p in previous_outputs(out):
        p.unlink(missing_ok=True)
    master = master_of(engine, scenario)
    specs = run_specs(scenario, controls, specs)
    params = run_settings(scenario, specs=specs)
    window = (scenario.metrics_from, scenario.t_end)
    doc = {"scenario": scenario.name, "engine": engine, "master": master,
           "settings": scenario.settings(), "modes": metrics, "errors": errors, "wall_time_s": timings}
    csv_names = {key: f"{key.replace('/', '_')}.csv" for key in records}

    def write_csvs():
        for key, data in records.items():
            write_csv(data, out / csv_names[key])

    planned = _plan_figures(out, records, metrics, specs, window)
    results = render_figures([job for _, _, _, job, _ in planned], write_csvs)
    sentences = summary(scenario, metrics, errors, records, params, master)
    d = Document(f"Scenario `{scenario.name}`")
    d.para(" ".join(sentences))
    d.para(f"Engine: `{engine}`; {_master_text(master, scenario)}; {scenario.t_end:g} s per run, "
           f"metrics over {scenario.metrics_from:g}..{scenario.t_end:g} s. Paper: {PAPER}.")
    if notes:
        d.heading("Notes")
        d.items([_one_line(n, 400) for n in notes])
    _metrics_section(d, metrics, errors, timings, window)
    d.heading("Figures")
    figures = _figures_section(d, planned, results)
    d.heading("Settings")
    d.code(json.dumps(_jsonable(scenario.settings()), indent=2), "json")
    doc["files"] = ["metrics.json", "report.md", "report.html"] + list(csv_names.values()) + \
        [f["file"] for f in figures]
    doc["figures"] = figures
    doc["summary"] = " ".join(sentences)
    (out / "metrics.json").write_text(json.dumps(_jsonable(doc), indent=2) + "\n")
    (out / "report.md").write_text(d.markdown())
    (out / "report.html").write_text(d.html())
    return doc


def _plan_figures(out: Path, records: dict, metrics: dict, specs: dict, window) -> list:
    """``(label, stem, caption, job, meta)`` of every figure, variant by variant."""
    groups: dict[str, dict] = {}
    for key in records:
        groups.setdefault(_label(key), {})[key] = records[key]
    return [(label, stem, caption, job, meta) for label, recs in groups.items()
            for stem, job, caption, meta in _figure_jobs(out, label, recs, metrics, specs, window)]


def _metrics_section(d: Document, metrics: dict, errors: dict, timings: dict, window) -> None:
    """The metrics table, their definitions, the ``auto`` choices and the errors."""
    d.heading("Metrics")
    header = ["run", "theta1 RMS err (mrad)", "theta1 max err (mrad)", "NRMSE vs true d",
              "NRMSE vs next estimate", "theta2 irregularity (rad)", "theta2 revolutions",
              "torque chatter", "torque step RMS (N m)", "saturated", "diverged", "wall time (s)"]
    d.table(header, [_metrics_row(key, m, timings.get(key)) for key, m in metrics.items()])
    d.heading("Definitions")
    d.para(f"Every metric is computed over the metrics window {window[0]:g} <= t <= {window[1]:g} s "
           f"(`harness/report/metrics.py`); d_fb1 is the value fed back, d_est1 the DOB estimate, "
           f"d_true1 the true disturbance of axis 1.")
    d.table(["column", "metrics.json key", "unit", "definition"], _definitions_rows())
    auto = [_auto_line(k, m["auto_embedding"]) for k, m in metrics.items()
            if "auto_embedding" in m]
    if auto:
        d.heading("Automatic embedding (predictor `auto`)")
        d.items(auto)
    if errors:
        d.heading("Errors")
        d.items([f"`{k}`: {_one_line(v, 1000)}" for k, v in errors.items()])


def _metrics_row(key: str, m: dict, wall) -> list:
    sat = _fmt(m.get("saturated"))
    if m.get("saturated") and _finite(m.get("saturation_fraction")):
        sat = f"yes ({_pct(m['saturation_fraction'])})"
    return [key, _fmt(m.get("theta1_rms_error"), 1e3), _fmt(m.get("theta1_max_error"), 1e3),
            _fmt(m.get("prediction_nrmse_true")), _fmt(m.get("prediction_nrmse_estimate")),
            _fmt(m.get("theta2_irregularity")), _fmt(m.get("theta2_revolutions")),
            _fmt(m.get("torque_chatter")), _fmt(m.get("torque_step_rms")), sat,
            _fmt(bool(m.get("diverged"))), f"{wall:.2f}" if _finite(wall) else "-"]


def _figures_section(d: Document, planned: list, results: list) -> list:
    """The figures that were drawn, numbered, under a heading per variant, and a list of
    those that could not be; return metrics.json's ``figures`` entries."""
    failed, figures = [], []
    last_label = None
    for (label, stem, caption, job, meta), res in zip(planned, results):
        if label and label != last_label:
            d.heading(f"Variant `{label}`", 3)
            last_label = label
        if isinstance(res, (str, type(None))) or not Path(res).is_file():
            failed.append(f"`{Path(job[1][-1]).name}` could not be drawn: {res}")
            continue
        d.figure(Path(res), caption, len(figures) + 1)
        figures.append({"file": Path(res).name, "variant": label, "figure": stem, **meta})
    if failed:
        d.items(failed)
    return figures
