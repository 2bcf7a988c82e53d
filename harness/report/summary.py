"""The report's first paragraph, made from the metrics (:func:`summary`), the per-run settings
and the small formatting helpers of the report."""
from __future__ import annotations

import math

import numpy as np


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
    """One report line on the embedding an ``auto`` run chose (harness.engine.auto)."""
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
    from dobcore.fmu.variables import params_from_values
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
