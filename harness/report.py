"""Writes a scenario's outputs: metrics.json, one CSV per run, figures, report.md and
report.html.

The report opens with a paragraph made from the metrics (:func:`summary`): which run tracks
best, its theta1 RMS error against the DOB estimate alone and against no compensation, over
which window, why (the one-sample delay of the DOB estimate that a predictor removes) and the
caveats that apply (saturation, chatter, a diverged run with the FMU's message, a Jacobi
master). Then the metrics table, the definition of every metric in it (from the docstring of
:mod:`harness.metrics`), the paper, the figures with their captions, and the settings.

Figures are drawn per variant of the scenario from its runs' own RunSpecs (Ts, tau, q, the
torque limit): :func:`run_specs`; metrics.json's ``figures`` records what each was drawn with. A figure that cannot be drawn is named in the report
with the reason; it never stops the report.

``report.md`` and ``report.html`` are rendered from one list of blocks (:class:`Document`);
the HTML is one self-contained file, every figure embedded as a base64 PNG.

Re-using an output folder: the run removes the files the previous run there wrote (listed in
its metrics.json under ``files``; for a folder of an older version, the CSVs of the runs its
metrics.json names and the figure names a run writes) and nothing else, so a folder never
mixes two runs' outputs while a user's own files in it stay.
"""
from __future__ import annotations

import base64
import csv
import html
import json
import math
import multiprocessing
import os
import re
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from . import plots

__all__ = ["write_csv", "write_outputs", "render_figures", "master_of", "summary",
           "run_settings", "run_specs", "Document", "PAPER", "FIGURE_STEMS", "previous_outputs",
           "html_image_problems"]

#: The paper the scenarios reproduce.
PAPER = ("K. Bando and Y. Hori, *Disturbance observer with nonlinear disturbance predictor "
         "based on reconstructed attractor*")

#: The figures of one variant, in the order the report shows them.
FIGURE_STEMS = ("tracking_error", "disturbance", "torque", "attractor", "metrics", "angles")

#: Predictor kinds that feed back a one-step prediction (the rest: none, estimate).
_PREDICTING = ("attractor", "attractor_literal", "linear")


# ---------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------
def write_csv(data: dict, path: Path) -> Path:
    """The per-sample record as CSV, time first (as fmpy writes results)."""
    names = ["time"] + [k for k in data if k != "time"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        cols = [np.asarray(data[k]) for k in names]
        for row in zip(*cols):
            w.writerow([repr(float(v)) for v in row])
    return Path(path)


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating,)):
        return _jsonable(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _fmt(v, scale=1.0):
    if isinstance(v, bool):
        return "yes" if v else "no"
    if not _finite(v):
        return "-"
    return f"{v * scale:.3g}"


#: two theta1 RMS errors closer than this factor are called a tie in the summary
TIE = 1.05


def _apart(a: float, b: float) -> str:
    """How far apart two nearly equal errors are, e.g. ``0.4% apart``."""
    return f"{abs(b / a - 1) * 100:.2g}% apart"


def _x(a: float, b: float) -> str:
    """``b / a`` as a factor, e.g. ``3.6x``."""
    r = b / a
    return f"{r:.2g}x" if r < 10 else f"{r:.0f}x"


def _pct(frac: float) -> str:
    """A fraction as a percentage: 31%, 4.2%, 0.05%."""
    v = frac * 100
    return f"{v:.0f}%" if v >= 10 else f"{v:.2g}%"


def _mode(key: str) -> str:
    return key.rsplit("/", 1)[-1]


def _label(key: str) -> str:
    return key.rsplit("/", 1)[0] if "/" in key else ""


def _suffix(label: str) -> str:
    return f"_{label.replace('=', '').replace('/', '_')}" if label else ""


def _one_line(text: str, most: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= most else text[:most] + "..."


def _auto_line(key: str, a: dict) -> str:
    """One report line on the embedding an ``auto`` run chose (harness.auto_embedding)."""
    if "error" in a:
        return f"`{key}`: failed: {a['error']}"
    return (f"`{key}`: q = {a['q']}, tau = {a['tau']:g} s, N = {a['N']}, ridge = "
            f"{a['ridge']:g}, chosen on d_est1 over {a['segment_s'][0]:g}..{a['segment_s'][1]:g}"
            f" s of a {a['warmup_s']:g} s warm-up with predictor estimate"
            + (f"; {a['reason']}" if a.get("reason") else ""))


# ---------------------------------------------------------------------------------------------
# Per-run settings
# ---------------------------------------------------------------------------------------------
def run_specs(scenario, controls: dict | None = None, specs: dict | None = None) -> dict:
    """``{run key: RunSpec}``: each run's own spec (its variant's Ts, tau, q, torque limit,
    ...). ``specs`` maps run keys to the specs that ran (``LoopResult.spec``: an ``auto`` run's
    with its chosen embedding); runs it lacks take ``scenario.runs()``'s, with the controller
    values of ``controls`` (run key -> values that ran) where it has them."""
    out = {}
    for spec in scenario.runs():
        key = spec.key
        if specs and key in specs:
            out[key] = specs[key]
        elif controls and key in controls:
            out[key] = spec.replace(controller=dict(controls[key]))
        else:
            out[key] = spec
    return out


def run_settings(scenario, controls: dict | None = None, specs: dict | None = None) -> dict:
    """``{run key: ControllerParams}`` of :func:`run_specs` (an ``auto`` predictor read as
    ``attractor``)."""
    from dobcore.fmu_variables import params_from_values
    out = {}
    for key, spec in run_specs(scenario, controls, specs).items():
        try:
            out[key] = spec.params()
        except Exception:   # a run the scenario check let through always converts; be safe
            out[key] = params_from_values({})
    return out


# ---------------------------------------------------------------------------------------------
# The first paragraph
# ---------------------------------------------------------------------------------------------
def _stop_time(records: dict, key: str) -> float | None:
    t = np.asarray(records.get(key, {}).get("time", ()), float)
    return float(t[-1]) if t.size else None


def _diverged_text(key, m, errors, records) -> str:
    err = errors.get(key)
    t = _stop_time(records, key)
    where = f" (its record ends at t = {t:g} s)" if t is not None else " (no sample recorded)"
    if err:
        return f"`{key}` diverged{where}: {_one_line(err, 240)}"
    return f"`{key}` diverged{where}: a non-finite value or a record that stopped early"


def _kind(params, key) -> str:
    p = params.get(key)
    return p.predictor if p is not None else _mode(key)


def _finished(keys, metrics) -> dict:
    """``{key: theta1 RMS error}`` of the runs of ``keys`` that finished with a value."""
    return {k: metrics[k]["theta1_rms_error"] for k in keys
            if _finite(metrics[k].get("theta1_rms_error")) and not metrics[k].get("diverged")}


def _group_result(keys, metrics, params, window, short: bool = False) -> tuple[str, dict]:
    """The result clause of one group of runs (a variant) and what it found: the winner and
    the runs of the DOB estimate alone and of no compensation."""
    ok = _finished(keys, metrics)
    est = next((k for k in keys if _kind(params, k) == "estimate"), None)
    none = next((k for k in keys if _kind(params, k) == "none"), None)
    found = {"winner": None, "estimate": est, "none": none, "group": keys}
    if not ok:
        return "no run finished", found
    win = min(ok, key=ok.get)
    found["winner"] = win
    v = ok[win] * 1e3
    if short:
        text = f"`{_mode(win)}` best, {v:.3g} mrad"
    else:
        text = (f"`{_mode(win)}` tracks best, with a theta1 RMS error of {v:.3g} mrad over "
                f"{window[0]:g}..{window[1]:g} s")
    parts = [_against(ok, win, ref, what, short, found)
             for ref, what in ((est, "the DOB estimate alone"), (none, "no compensation"))
             if ref is not None and ref != win]
    if _kind(params, win) in ("estimate", "none"):
        parts += _best_predictor(ok, win, params, found)
    if parts:
        text += ", " + " and ".join(parts)
    elif est is None and none is None and not short:
        text += " (neither the DOB estimate alone nor no compensation was run to compare with)"
    return text, found


def _against(ok: dict, win: str, ref: str, what: str, short: bool, found: dict) -> str:
    """How the winner compares with ``ref`` (the DOB estimate alone or no compensation)."""
    if ref not in ok:
        return f"`{_mode(ref)}` diverged" if short else f"{what} (`{_mode(ref)}`) diverged"
    e = ok[ref] * 1e3
    if ok[ref] < TIE * ok[win]:
        found["tie"] = found.get("tie") or ref == found["estimate"]
        return (f"a tie with `{_mode(ref)}` ({e:.3g}, {_apart(ok[win], ok[ref])})" if short else
                f"about the same as {what} (`{_mode(ref)}`, {e:.3g} mrad, "
                f"{_apart(ok[win], ok[ref])})")
    return (f"{_x(ok[win], ok[ref])} below `{_mode(ref)}` ({e:.3g})" if short else
            f"{_x(ok[win], ok[ref])} smaller than {what} (`{_mode(ref)}`, {e:.3g} mrad)")


def _best_predictor(ok: dict, win: str, params, found: dict) -> list[str]:
    """When no predictor won: how the best predicting run compares (a tie or how much worse)."""
    preds = {k: e for k, e in ok.items() if _kind(params, k) in _PREDICTING}
    if not preds:
        return []
    b = min(preds, key=preds.get)
    if preds[b] < TIE * ok[win]:
        found["tie"] = True
        return [f"the best predictor, `{_mode(b)}`, ties with it ({preds[b] * 1e3:.3g} "
                f"mrad, {_apart(ok[win], preds[b])})"]
    return [f"the best predictor, `{_mode(b)}`, {preds[b] * 1e3:.3g} mrad, is "
            f"{_x(ok[win], preds[b])} worse"]


def _why(win, found, metrics, params) -> str:
    """One sentence on why the winner wins (or why no predictor did)."""
    kind = _kind(params, win)
    est = found.get("estimate")
    p = params.get(win)
    Ts = f"Ts = {p.Ts * 1e3:g} ms" if p is not None else "one sample"
    nr_w = metrics[win].get("prediction_nrmse_true")
    nr_e = metrics[est].get("prediction_nrmse_true") if est else None
    cmp = ""
    if _finite(nr_w) and _finite(nr_e) and est != win:
        cmp = (f": the value it feeds back is {nr_w:.2g} of the disturbance's standard deviation "
               f"away from the true disturbance (prediction NRMSE), against {nr_e:.2g} for the "
               f"one-sample-late estimate")
    if kind in ("attractor", "attractor_literal"):
        a = p.attractor
        auto = ", chosen by `auto`" if "auto_embedding" in metrics[win] else ""
        how = (f"a one-step prediction from the reconstructed attractor of the estimate's past "
               f"(q = {a.q}, tau = {a.tau:g} s, N = {a.N}{auto})")
    elif kind == "linear":
        how = "a first-order extrapolation 2 d(k) - d(k-1) of the estimate (eq. 10)"
    else:
        how = None
    if found.get("tie"):
        return (f"The DOB's estimate d_est1(k) is formed from the measurements up to t_k and so "
                f"compensates one sample ({Ts}) late; here feeding back a one-step prediction "
                f"instead makes no real difference (the two errors are within "
                f"{(TIE - 1) * 100:.0f}%){cmp}.")
    if how is not None:
        return (f"Why: the DOB's estimate d_est1(k) is formed from the measurements up to t_k, "
                f"so it describes the disturbance of the interval before and, fed back as it is, "
                f"compensates one sample ({Ts}) late; `{_mode(win)}` feeds back {how} instead, "
                f"which removes that delay{cmp}.")
    if kind == "estimate":
        return ("No predictor's one-step prediction beat the one-sample-late DOB estimate "
                "here.")
    return ""


def _caveat_items(keys, metrics, params, errors, records) -> tuple[list[str], list[dict]]:
    """(the divergences, with the FMU's message; saturation and chatter per run)."""
    diverged, other = [], []
    est = next((k for k in keys if _kind(params, k) == "estimate"), None)
    ch_e = metrics[est].get("torque_chatter") if est else None
    for k in keys:
        m = metrics[k]
        if m.get("diverged"):
            diverged.append(_diverged_text(k, m, errors, records))
            continue
        item = _caveat_item(k, m, params.get(k), est, ch_e)
        if item["sat"] is not None or item["chatter"] is not None:
            other.append(item)
    return diverged, other


def _caveat_item(k: str, m: dict, p, est: str | None, ch_e) -> dict:
    """Run ``k``'s saturation (fraction of the window) and chatter (when it is above 0.5 and
    over three times the DOB estimate's ``ch_e``), None where there is nothing to say."""
    ch = m.get("torque_chatter")
    chatters = _finite(ch) and ch > 0.5 and (not _finite(ch_e) or ch > 3 * ch_e)
    return {"key": k, "mode": _mode(k), "label": _label(k),
            "lim": p.tau_max1 if p is not None else None,
            "sat": m.get("saturation_fraction") if m.get("saturated") else None,
            "chatter": ch if chatters else None,
            "ref": (ch_e if k != est else None), "est": _mode(est) if est else None}


def _caveat_texts(items: list[dict], per_variant: bool, n_groups: int = 1) -> list[str]:
    """One caveat per mode; with variants, the variants it applies to in brackets."""
    by_mode: dict[str, list[dict]] = {}
    for it in items:
        by_mode.setdefault(it["mode"], []).append(it)
    out = []
    for mode, its in by_mode.items():
        sat = [i for i in its if i["sat"] is not None]
        ch = [i for i in its if i["chatter"] is not None]
        said = ([_saturation_text(sat, per_variant)] if sat else []) + \
            ([_chatter_text(ch, per_variant, n_groups)] if ch else [])
        out.append(f"`{mode}` " + " and ".join(said))
    return out


def _saturation_text(sat: list[dict], per_variant: bool) -> str:
    lims = sorted({i["lim"] for i in sat if i["lim"] is not None})
    lim = f" ±{'/'.join(f'{v:g}' for v in lims)} N m" if lims else ""
    if per_variant:
        where = ", ".join(f"{i['label']} {_pct(i['sat'])}" if _finite(i["sat"])
                          else i["label"] for i in sat)
        return f"reached the torque limit{lim} ({where} of the samples)"
    f = sat[0]["sat"]
    return (f"reached the torque limit{lim} in {_pct(f)} of the window's samples" if _finite(f)
            else f"reached the torque limit{lim}")


def _chatter_text(ch: list[dict], per_variant: bool, n_groups: int) -> str:
    vals = [i["chatter"] for i in ch]
    v = f"{vals[0]:.3g}" if len(vals) == 1 else f"{min(vals):.3g}..{max(vals):.3g}"
    where = ("" if not per_variant else " in every variant" if len(ch) == n_groups
             else f" in {', '.join(i['label'] for i in ch)}")
    refs = [i["ref"] for i in ch if _finite(i["ref"])]
    ref = f", against {refs[0]:.2g} for `{ch[0]['est']}`" if refs and not per_variant else ""
    alt = "; 2 is a torque that changes sign every sample" if max(vals) > 1 else ""
    return f"chatters{where} (torque chatter {v}{ref}{alt})"


def _master_caveat(master: dict | None, params) -> str | None:
    if master is None:
        return None
    text = None
    if master.get("ordering") == "jacobi":
        M = master.get("comm_divisor", 1)
        p = next(iter(params.values()), None)
        step = f" = {p.Ts / M * 1e3:g} ms" if p is not None and len(
            {q.Ts for q in params.values()}) == 1 else ""
        text = (f"the master was Jacobi ({master.get('engine', 'this engine')}): the plant "
                f"receives each torque one communication step (Ts/{M}{step}) after the "
                f"controller computed it, a delay the paper's sampled loop does not have and "
                f"that these numbers include")
    if "requested" in master:
        r = master["requested"]
        extra = (f"the scenario's master `{r['ordering']}` at comm_divisor {r['comm_divisor']} "
                 f"was not applied (this engine cannot run it)")
        text = f"{text}; {extra}" if text else extra
    return text


def _result_sentence(results: list, window, multi: bool) -> str:
    """The first sentence: the result, per variant when there are several."""
    if multi:
        return (f"Theta1 RMS error over {window[0]:g}..{window[1]:g} s, per variant: "
                + "; ".join(f"{label}: {text}" for label, _, text, _ in results) + ".")
    text = results[0][2]
    return (text[0].upper() + text[1:] if not text.startswith("`") else text) + "."


def _why_sentence(results: list, metrics: dict, params: dict, multi: bool) -> str:
    """Why, for the first variant whose winner predicts (else the first with a winner)."""
    ranked = [r for r in results if r[3]["winner"] is not None]
    pick = next((r for r in ranked if _kind(params, r[3]["winner"]) in _PREDICTING), ranked[0])
    why = _why(pick[3]["winner"], pick[3], metrics, params)
    return why.replace("Why: ", f"Why ({pick[0]}): ", 1) if why and multi else why


def summary(scenario, metrics: dict, errors: dict, records: dict, params: dict,
            master: dict | None) -> list[str]:
    """The report's first paragraph, as a list of sentences made from the metrics: the
    result (per variant when the scenario has variants), why, and the caveats."""
    window = (scenario.metrics_from, scenario.t_end)
    groups: dict[str, list] = {}
    for key in metrics:
        groups.setdefault(_label(key), []).append(key)
    multi = len(groups) > 1
    results = []
    for label, keys in groups.items():
        text, found = _group_result(keys, metrics, params, window, short=multi)
        results.append((label, keys, text, found))
    div, items = [], []
    for label, keys, _, _ in results:
        dv, it = _caveat_items(keys, metrics, params, errors, records)
        div += dv
        items += it
    if all(found["winner"] is None for *_, found in results):
        return [f"No run finished its metrics window ({window[0]:g}..{window[1]:g} s): "
                + "; ".join(div) + "."]
    sentences = [_result_sentence(results, window, multi)]
    why = _why_sentence(results, metrics, params, multi)
    if why:
        sentences.append(why)
    cav = div + _caveat_texts(items, multi, len(groups))
    mc = _master_caveat(master, params)
    if mc:
        cav.append(mc)
    if cav:
        sentences.append("Caveats: " + "; ".join(cav) + ".")
    return sentences


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------------------------
_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")
_EM = re.compile(r"(?<![*\w])\*([^*]+)\*(?![*\w])")


def _inline_html(text: str) -> str:
    parts = _CODE.split(text)
    out = []
    for i, part in enumerate(parts):
        if i % 2:
            out.append(f"<code>{html.escape(part)}</code>")
        else:
            s = html.escape(part, quote=False)
            s = _BOLD.sub(r"<strong>\1</strong>", s)
            s = _EM.sub(r"<em>\1</em>", s)
            out.append(s)
    return "".join(out)


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


class Document:
    """A report as blocks, rendered to Markdown (:meth:`markdown`) and to one self-contained
    HTML file (:meth:`html`). Inline text uses `code`, **bold** and *emphasis*."""

    def __init__(self, title: str):
        self.title = title
        self.blocks: list[tuple] = []

    def heading(self, text: str, level: int = 2):
        self.blocks.append(("h", level, text))

    def para(self, text: str):
        self.blocks.append(("p", text))

    def items(self, items: list[str]):
        if items:
            self.blocks.append(("ul", list(items)))

    def table(self, header: list[str], rows: list[list[str]]):
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def figure(self, path: Path, caption: str, number: int):
        self.blocks.append(("fig", Path(path), caption, number))

    def code(self, text: str, lang: str = ""):
        self.blocks.append(("code", text, lang))

    def markdown(self) -> str:
        lines = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                lines += ["#" * b[1] + " " + b[2], ""]
            elif kind == "p":
                lines += [b[1], ""]
            elif kind == "ul":
                lines += [f"- {i}" for i in b[1]] + [""]
            elif kind == "table":
                lines.append("| " + " | ".join(_md_cell(h) for h in b[1]) + " |")
                lines.append("|" + "---|" * len(b[1]))
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b[2]]
                lines.append("")
            elif kind == "fig":
                lines += [f"![{b[1].stem}]({b[1].name})", "",
                          f"*Figure {b[3]}.* {b[2]}", ""]
            elif kind == "code":
                lines += [f"```{b[2]}", b[1].rstrip("\n"), "```", ""]
        return "\n".join(lines)

    def html(self) -> str:
        body = [f"<h1>{_inline_html(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                body.append(f"<h{b[1]}>{_inline_html(b[2])}</h{b[1]}>")
            elif kind == "p":
                body.append(f"<p>{_inline_html(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{_inline_html(h)}</th>" for h in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in r) + "</tr>"
                               for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif kind == "fig":
                data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                body.append(f'<figure><img src="data:image/png;base64,{data}" '
                            f'alt="{html.escape(b[1].stem)}"><figcaption><strong>Figure '
                            f'{b[3]}.</strong> {_inline_html(b[2])}</figcaption></figure>')
            elif kind == "code":
                body.append(f"<pre><code>{html.escape(b[1])}</code></pre>")
        style = ("body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;"
                 "margin:2em auto;padding:0 1em;line-height:1.45;color:#222}"
                 "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}"
                 "th,td{border:1px solid #ccc;padding:0.25em 0.5em;text-align:left;vertical-align:top}"
                 "th{background:#f3f3f3}code{background:#f4f4f4;padding:0 0.2em}"
                 "pre{background:#f7f7f7;padding:0.7em;overflow:auto;font-size:0.85em}pre code{background:none;padding:0}"
                 "figure{margin:1.5em 0}img{max-width:100%;height:auto;border:1px solid #eee}"
                 "figcaption{font-size:0.9em;color:#444;margin-top:0.3em}")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title.replace('`', ''))}</title>"
                f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


_IMG = re.compile(r"<img\b[^>]*>", re.I)
_SRC = re.compile(r"""\bsrc\s*=\s*(?:"([^"]*)"|'([^']*)'|([^\s>]+))""", re.I)
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def html_image_problems(text: str) -> tuple[int, list[str]]:
    """(number of <img> tags, problems): every image of a self-contained report is a
    ``data:image/png;base64,`` URI that decodes to a PNG; anything else (an external or
    relative reference, an empty or undecodable source) is a problem. CSS ``url(...)``
    references are problems too."""
    problems = []
    tags = _IMG.findall(text)
    for i, tag in enumerate(tags):
        m = _SRC.search(tag)
        src = next((g for g in m.groups() if g is not None), "") if m else ""
        head = src[:60]
        if not src.startswith("data:image/png;base64,"):
            problems.append(f"image {i + 1}: src {head!r} is not an embedded PNG")
            continue
        try:
            data = base64.b64decode(src.split(",", 1)[1], validate=True)
        except (ValueError, base64.binascii.Error) as exc:
            problems.append(f"image {i + 1}: base64 does not decode ({exc})")
            continue
        if not data.startswith(_PNG_MAGIC) or len(data) < 100:
            problems.append(f"image {i + 1}: the data is not a PNG")
    for m in re.finditer(r"url\(\s*['\"]?([^)'\"]*)", text):
        if not m.group(1).startswith("data:"):
            problems.append(f"CSS url({m.group(1)[:60]!r}) is an external reference")
    for m in re.finditer(r"<(?:link|script)\b[^>]*(?:href|src)\s*=", text, re.I):
        problems.append(f"external resource: {m.group(0)[:80]!r}")
    return len(tags), problems


def _definitions_rows(show_wall: bool = True) -> list[list[str]]:
    from .metrics import metric_definitions
    d = metric_definitions()
    rows = [
        ("theta1 RMS err, theta1 max err", "mrad (rad in metrics.json)",
         ("theta1_rms_error", "theta1_max_error")),
        ("NRMSE vs true d", "none", ("prediction_nrmse_true",)),
        ("NRMSE vs next estimate", "none", ("prediction_nrmse_estimate",)),
        ("theta2 irregularity", "rad", ("theta2_irregularity",)),
        ("theta2 revolutions", "revolutions", ("theta2_revolutions",)),
        ("torque chatter", "none", ("torque_chatter",)),
        ("torque step RMS", "N m (torque_variation_rate: N m/s)",
         ("torque_step_rms", "torque_variation_rate")),
        ("saturated", "% of the samples", ("saturated", "saturation_fraction")),
        ("diverged", "yes / no", ("diverged",)),
    ]
    out = []
    for label, unit, keys in rows:
        out.append([label, ", ".join(f"`{k}`" for k in keys), unit, d.get(keys[0], "")])
    if show_wall:
        out.append(["wall time", "`wall_time_s`", "s", "Wall-clock time of the run (for an "
                    "`auto` run including its warm-up and the embedding selection)."])
    return out


def _master_text(master: dict | None, scenario) -> str:
    if master is None:
        return f"master: `{scenario.master}` (as the scenario asks; engine unknown to harness.engines)"
    text = (f"master: `{master['ordering']}`, {master['comm_divisor']} communication step(s) per "
            f"controller sample ({master['loop']})")
    if "requested" in master:
        r = master["requested"]
        text += (f"; the scenario's master `{r['ordering']}`, comm_divisor {r['comm_divisor']} "
                 f"was not applied: this engine cannot run it")
    return text


def master_of(engine: str, scenario) -> dict | None:
    """The master ``engine`` actually ran ``scenario`` with (:meth:`harness.engines.Engine.master_record`:
    the fmpy-ssp and libcosim engines are Jacobi masters, the reference engine is its own
    sampled loop); None for an engine :data:`harness.engines.ENGINES` does not know."""
    from .engines import ENGINES
    e = ENGINES.get(engine)
    return e.master_record(scenario.master, scenario.comm_divisor) if e is not None else None


# ---------------------------------------------------------------------------------------------
# Files of a run folder
# ---------------------------------------------------------------------------------------------
_SAFE_NAME = re.compile(r"[^/\\]+")


def previous_outputs(out: Path) -> list[Path]:
    """The files the previous run wrote into ``out``: those its metrics.json lists under
    ``files``; for a metrics.json of an older version (no ``files``), the CSVs of the runs it
    names and every figure name a run writes, with the reports. Only plain file names inside
    ``out`` are returned."""
    out = Path(out)
    try:
        doc = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(doc, dict):
        return []
    names = doc.get("files")
    if not isinstance(names, list):
        names = _older_outputs(doc)
    safe = [n for n in names if isinstance(n, str) and _SAFE_NAME.fullmatch(n)
            and n not in (".", "..")]
    return [out / n for n in safe if (out / n).is_file() or (out / n).is_symlink()]


def _older_outputs(doc: dict) -> list[str]:
    """What a run of an older version (its metrics.json has no ``files``) wrote: the CSVs of
    the runs it names, every figure name a run writes, the reports."""
    keys = list(doc.get("modes") or {}) if isinstance(doc.get("modes"), dict) else []
    labels = {_label(k) for k in keys} | {""}
    names = [f"{k.replace('/', '_')}.csv" for k in keys]
    names += [f"{stem}{_suffix(lb)}.png" for lb in labels for stem in FIGURE_STEMS]
    return names + ["report.md", "report.html", "metrics.json"]


# ---------------------------------------------------------------------------------------------
# The outputs
# ---------------------------------------------------------------------------------------------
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
           f"(`harness/metrics.py`); d_fb1 is the value fed back, d_est1 the DOB estimate, "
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
