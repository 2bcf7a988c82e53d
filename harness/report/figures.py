"""The figures of a run folder: one job per figure (:mod:`harness.report.plots`), drawn in forked
processes while the CSVs are written (:func:`render_figures`)."""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from harness.report import plots
from harness.report.summary import _mode, _one_line, _suffix


def _call(job):
    """Run one figure job; never raise (a figure that cannot be drawn is reported)."""
    fn, args, kwargs = job
    try:
        return fn(*args, **kwargs)
    except Exception as exc:  # noqa: BLE001 - the report names it
        return f"{type(exc).__name__}: {_one_line(exc, 200)}"


def render_figures(jobs: list, while_rendering=None) -> list:
    """Run the figure jobs ``(plot function, args, kwargs)``; return, in order, each one's
    path or, for a figure that failed, the reason as a string.

    On a machine with more than one core they are drawn in forked worker processes (at most
    two, the heaviest first), and ``while_rendering()`` runs in this process meanwhile (the CSV
    files); otherwise, or in a daemonic process (a Dask worker), one after the other.
    """
    parallel = (len(jobs) > 1 and (os.cpu_count() or 1) > 1 and not multiprocessing.current_process().daemon
                and "fork" in multiprocessing.get_all_start_methods())
    if not parallel:
        if while_rendering is not None:
            while_rendering()
        return [_call(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("fork")) as pool:
        futures = [pool.submit(_call, j) for j in jobs]
        if while_rendering is not None:
            while_rendering()
        out = []
        for f in futures:
            try:
                out.append(f.result())
            except Exception as exc:  # noqa: BLE001 - a worker that died
                out.append(f"{type(exc).__name__}: {_one_line(exc, 200)}")
        return out


def _attractor_run(recs: dict, params: dict):
    """The run whose attractor a variant's figure shows: an attractor predictor, the mode
    ``attractor`` or ``auto`` first; None when the variant has none."""
    att = [k for k in recs if k in params and params[k].predictor == "attractor"]
    return next((k for k in att if _mode(k) in ("attractor", "auto")), None) or \
        next(iter(att), None)


def _attractor_job(out: Path, suffix: str, recs: dict, spec, lo: float):
    """``(stem, job, caption, meta)`` of the reconstructed attractor of ``spec``'s run, drawn
    at that run's own lag round(tau / Ts) (``meta`` records it: run, Ts, tau, q, lag)."""
    lag, key = spec.lag, spec.key
    d = recs[key]
    t = np.asarray(d.get("time", ()), float)
    sel = t >= lo
    more = (f"; the predictor embeds q = {spec.q} coordinates, the first three are drawn"
            if spec.q > 3 else f"; the predictor embeds q = {spec.q}" if spec.q < 3 else "")
    title = (f"Reconstructed attractor of d_est1 ({key})\nTs = {spec.Ts * 1e3:g} ms, tau = "
             f"{spec.tau:g} s = {lag} samples, q = {spec.q}")
    job = (plots.plot_attractor, (np.asarray(d.get("d_est1", ()), float)[sel], lag,
                                  out / f"attractor{suffix}.png"), {"title": title, "time": t[sel]})
    caption = (f"Reconstructed attractor (Figs. 3-4) of the DOB estimate d_est1 of "
               f"`{key}` over the metrics window: delay vectors [d(k), d(k-{lag}), "
               f"d(k-{2 * lag})] at this run's Ts = {spec.Ts * 1e3:g} ms and tau = "
               f"{spec.tau:g} s ({lag} samples){more}; every axis in N m, colour: "
               f"the time of d(k) in s (colour bar).")
    meta = {"run": key, "Ts": spec.Ts, "tau": spec.tau, "q": spec.q, "lag": lag}
    return "attractor", job, caption, meta


def _figure_jobs(out: Path, label: str, recs: dict, metrics: dict, specs: dict, window) -> list:
    """``(stem, job, caption, meta)`` for the figures of one variant, each from its runs' own
    RunSpecs (``specs``: run key -> RunSpec); ``meta`` is what metrics.json's ``figures``
    records of the settings a figure was drawn with."""
    params = {k: s.params() for k, s in specs.items()}
    suffix = _suffix(label)
    lo, hi = window
    first = params.get(next(iter(recs)))
    period = 1.0 / first.ref_freq1 if first is not None and first.ref_freq1 > 0 else 1.0
    zoom_w = (lo, min(hi, lo + 3.0))
    torque_w = (lo, min(hi, lo + 2.0))
    of = f" ({label})" if label else ""
    limits = {k: params[k].tau_max1 for k in recs if k in params}
    jobs = [("tracking_error", (plots.plot_tracking_error, (recs, out / f"tracking_error{suffix}.png"),
                                {"window": window, "period": period}),
             f"Tracking error of axis 1{of}, |ref1 - theta1| in mrad on a log scale shared by "
             f"all rows, against time in s; thin: every sample, black: its RMS over one "
             f"reference period ({period:.3g} s); shaded: the metrics window {lo:g}..{hi:g} s.",
             {"period": period}),
            ("disturbance", (plots.plot_disturbance, (recs, out / f"disturbance{suffix}.png"),
                             {"window": zoom_w}),
             f"Disturbance on axis 1{of} in N m (Figs. 8-9 of the paper): the true disturbance "
             f"tau1 - Jn1 alpha1 averaged over the sample interval it acts on (black), the "
             f"DOB estimate d_est1 (blue) and the value fed back d_fb1 (dashed), for the DOB "
             f"alone and the predictors, over {zoom_w[0]:g}..{zoom_w[1]:g} s on one scale; "
             f"right, a zoom where the one-sample lag of the estimate shows.", {}),
            ("torque", (plots.plot_torque, (recs, out / f"torque{suffix}.png"),
                        {"window": torque_w, "tau_max": limits}),
             f"Torque tau1{of} in N m over {torque_w[0]:g}..{torque_w[1]:g} s, one scale for "
             f"all rows, with the torque limit ±tau_max1 (red dashed; "
             f"{', '.join(sorted({f'{v:g}' for v in limits.values()}))} N m).",
             {"tau_max": limits})]
    att = _attractor_run(recs, params)
    if att is not None:
        jobs.append(_attractor_job(out, suffix, recs, specs[att], lo))
    jobs.append(("metrics", (plots.plot_metric_bars, ({k: metrics[k] for k in recs},
                                                      out / f"metrics{suffix}.png"), {}),
                 f"Metrics over {lo:g}..{hi:g} s{of}, log scales: theta1 RMS error in mrad, "
                 f"prediction NRMSE vs the true disturbance and torque chatter (no unit; see the "
                 f"definitions).", {}))
    jobs.append(("angles", (plots.plot_angles, (recs, out / f"angles{suffix}.png"), {}),
                 f"Joint angles{of} in rad against time in s (Figs. 6-7): theta1 with its "
                 f"reference ref1 (dashed), and theta2, the passive joint relative to link 1; "
                 f"each column on one scale. At this scale the tracking errors (see the first "
                 f"figure) do not show.", {}))
    return jobs
