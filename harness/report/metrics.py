"""Metrics of one closed-loop run, from its per-sample record (a LoopResult).

All metrics use the samples with ``metrics_from <= t`` (the settled part). Units are SI (rad,
N m); the report shows angles in mrad.

theta1_rms_error, theta1_max_error
    RMS and max of |ref1 - theta1| (rad).
prediction_nrmse_true
    RMS(d_fb1(k) - d_true1(k)) / std(d_true1), where d_true1(k) is the true disturbance of
    axis 1 averaged over [t_k, t_k+1) (the interval the fed-back value acts on).
prediction_nrmse_estimate
    RMS(d_fb1(k) - d_est1(k+1)) / std(d_est1): how well the fed-back value anticipates the
    DOB's own next estimate.
theta2_rms, theta2_max
    RMS and max of |theta2| (rad).
theta2_revolutions
    (max theta2 - min theta2) / (2 pi) over the window: 0 for a swinging link, >= 1 when it
    turns over.
theta2_irregularity
    Standard deviation (rad) of theta2 sampled once per reference period (linear interpolation
    at t = metrics_from + n / ref_freq1): 0 for a motion with the reference's period.
torque_rms, torque_peak
    RMS and max of |tau1| (N m).
torque_chatter
    RMS of the first difference of tau1 over RMS of tau1 (no unit): about 0.1 for the smooth
    torque of the paper's settings, 2 for a torque that changes sign every sample.
torque_step_rms
    Chatter in N m: RMS of the sample-to-sample change of the torque, tau1(k+1) - tau1(k), over
    the window. A sampled sine of amplitude A and frequency f gives sqrt(2) A sin(pi f Ts); a
    torque that alternates +-A every sample, 2 A.
torque_variation_rate
    Chatter in N m/s: total variation of tau1 per second, sum |tau1(k+1) - tau1(k)| / (number
    of differences x Ts). A sampled sine of amplitude A and frequency f gives (over many periods
    at an incommensurate phase) 4 A sin(pi f Ts) / (pi Ts), which tends to 4 A f as Ts -> 0.
saturation_fraction, saturated
    Fraction of samples with |tau1| at the torque limit (within 1e-9); saturated = > 0.
diverged
    The run stopped early (an FMU error, a state out of bounds) or produced a non-finite value
    in any column, Booleans (``predictor_ready``, 0.0 / 1.0) included: an engine records every
    column or fails the run with an error saying which it cannot record
    (the SSP engines of :mod:`harness.engine`), it never fills one with NaN.

Beside them, :func:`window_metrics` gives each run of a scenario the keys :data:`WINDOW_KEYS`
(metrics.json, and the columns of a sweep's rows), so that the steady window is not the only one reported:

learning_from, steady_from
    Start of the learning window, the end of the reference ramp-in (``ref_ramp``, s), and of
    the steady window (``metrics_from``, s): the learning window is learning_from <= t <
    steady_from, the window of the metrics above steady_from <= t.
theta1_rms_error_learning, theta1_max_error_learning, torque_chatter_learning
    theta1_rms_error, theta1_max_error (rad) and torque_chatter (no unit) over the learning
    window: the predictor's library is still filling there.
torque_step_rms_learning, torque_variation_rate_learning
    torque_step_rms (N m) and torque_variation_rate (N m/s) over the learning window.
predictor_ready_from
    First sample time (s) with predictor_ready = 1 (NaN: never).
predictor_helps_from, predictor_baseline
    For a run that is not its variant's ``estimate`` run (predictor_baseline, the key of that
    run; None without one): the first time t (s, >= learning_from + one reference period) from
    which on the running theta1 RMS error of this run (trailing window of one reference period,
    1 / ref_freq1) stays below the baseline's at every sample to the end of the run. NaN when it
    is not below at the end, or there is no baseline.
"""
from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["compute_metrics", "chatter", "METRIC_KEYS", "metric_definitions", "window_metrics", "WINDOW_KEYS",
           "running_rms", "helps_from"]

METRIC_KEYS = ("theta1_rms_error", "theta1_max_error", "prediction_nrmse_true",
               "prediction_nrmse_estimate", "theta2_rms", "theta2_max", "theta2_revolutions",
               "theta2_irregularity", "torque_rms", "torque_peak", "torque_chatter",
               "saturation_fraction", "saturated", "diverged", "samples", "torque_step_rms",
               "torque_variation_rate")


def metric_definitions() -> dict[str, str]:
    """Each metric's definition as this module's docstring gives it, one line of text per key
    (a docstring entry that names two keys, e.g. ``theta1_rms_error, theta1_max_error``,
    defines both); the report's definitions table is made from it."""
    out: dict[str, str] = {}
    names: list[str] = []
    text: list[str] = []

    def flush():
        for n in names:
            out[n] = re.sub(r":(?:func|class|mod|meth|data):`", "`", " ".join(text)).replace("``", "`")
    for line in (__doc__ or "").splitlines():
        head = line.strip()
        if line and not line[0].isspace() and head and all(
                part.strip() in METRIC_KEYS for part in head.split(",")):
            flush()
            names, text = [part.strip() for part in head.split(",")], []
        elif names and line.startswith("    ") and head:
            text.append(head)
        elif names and not head and text:
            flush()
            names, text = [], []
    flush()
    return out


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def chatter(u, Ts: float) -> tuple[float, float]:
    """The chatter figures of a sampled torque ``u`` (N m, every ``Ts`` s): (RMS of its first
    difference in N m, its total variation per second in N m/s); NaN for fewer than 2 samples
    or a Ts that is not a positive number."""
    u = np.asarray(u, dtype=float)
    if u.size < 2 or not (Ts > 0):
        return math.nan, math.nan
    du = np.diff(u)
    return _rms(du), float(np.mean(np.abs(du)) / Ts)


def compute_metrics(data: dict, *, metrics_from: float, t_end: float, ref_freq: float,
                    tau_max: float, error: str | None = None) -> dict:
    """Metrics of one run. ``data`` maps column names to per-sample arrays (LoopResult.data);
    ``t_end`` is the intended end time (a shorter record counts as diverged)."""
    t = np.asarray(data["time"], dtype=float)
    Ts = float(t[1] - t[0]) if len(t) > 1 else math.nan
    finished = len(t) > 0 and t[-1] >= t_end - 1.5 * Ts
    cols = {k: np.asarray(v, dtype=float) for k, v in data.items()}
    finite = all(np.all(np.isfinite(v)) for v in cols.values())
    diverged = bool(error) or not finished or not finite
    m = t >= metrics_from - 1e-9 * max(Ts, 1e-12) if len(t) else np.zeros(0, bool)
    out = {k: math.nan for k in METRIC_KEYS}
    out["diverged"] = diverged
    out["samples"] = int(m.sum())
    if m.sum() < 3:
        out["saturated"] = False
        return out
    e = cols["ref1"][m] - cols["theta1"][m]
    out["theta1_rms_error"] = _rms(e)
    out["theta1_max_error"] = float(np.max(np.abs(e)))
    fb, dt, de = cols["d_fb1"][m], cols["d_true1"][m], cols["d_est1"][m]
    sd = float(np.std(dt))
    out["prediction_nrmse_true"] = _rms(fb - dt) / sd if sd > 0 else math.nan
    sde = float(np.std(de))
    out["prediction_nrmse_estimate"] = _rms(fb[:-1] - de[1:]) / sde if sde > 0 else math.nan
    th2 = cols["theta2"][m]
    out["theta2_rms"] = _rms(th2)
    out["theta2_max"] = float(np.max(np.abs(th2)))
    out["theta2_revolutions"] = float((th2.max() - th2.min()) / (2 * math.pi))
    if ref_freq > 0:
        tm = t[m]
        period = 1.0 / ref_freq
        probes = np.arange(tm[0], tm[-1] + 1e-12, period)
        out["theta2_irregularity"] = float(np.std(np.interp(probes, tm, th2))) if len(probes) > 1 else math.nan
    u = cols["tau1"][m]
    out["torque_rms"] = _rms(u)
    out["torque_peak"] = float(np.max(np.abs(u)))
    out["torque_chatter"] = _rms(np.diff(u)) / out["torque_rms"] if out["torque_rms"] > 0 else math.nan
    out["torque_step_rms"], out["torque_variation_rate"] = chatter(u, Ts)
    sat = np.abs(u) >= tau_max * (1 - 1e-9)
    out["saturation_fraction"] = float(np.mean(sat))
    out["saturated"] = bool(sat.any())
    return out


# -- the learning window and when the predictor starts to help ------------------------------------
#: keys :func:`window_metrics` adds (see the module docstring)
WINDOW_KEYS = ("learning_from", "steady_from", "theta1_rms_error_learning",
               "theta1_max_error_learning", "torque_chatter_learning", "predictor_ready_from",
               "predictor_helps_from", "predictor_baseline", "torque_step_rms_learning",
               "torque_variation_rate_learning")
#: the baseline a predictor is compared with: the DOB's own estimate, one sample late
BASELINE_MODE = "estimate"


def running_rms(e, window: int) -> np.ndarray:
    """Trailing RMS of ``e`` over ``window`` samples: element i is the RMS of e[i - window + 1
    .. i] (NaN for i < window - 1)."""
    e = np.asarray(e, dtype=float)
    out = np.full(len(e), math.nan)
    if window < 1 or len(e) < window:
        return out
    c = np.concatenate(([0.0], np.cumsum(e * e)))
    out[window - 1:] = np.sqrt(np.maximum(c[window:] - c[:-window], 0.0) / window)
    return out


def helps_from(t, run_rms, base_rms, start: float) -> float:
    """The first ``t[i] >= start`` from which on ``run_rms < base_rms`` at every sample to the
    end (NaN when it is not below at the last sample, or a value is missing there)."""
    t, a, b = (np.asarray(v, dtype=float) for v in (t, run_rms, base_rms))
    n = min(len(t), len(a), len(b))
    t, a, b = t[:n], a[:n], b[:n]
    keep = t >= start
    if not keep.any():
        return math.nan
    t, below = t[keep], (a[keep] < b[keep])   # NaN compares False: not below
    if not below[-1]:
        return math.nan
    not_below = np.flatnonzero(~below)
    return float(t[not_below[-1] + 1] if not_below.size else t[0])


def window_metrics(records: dict, controls: dict, *, metrics_from: float) -> dict:
    """:data:`WINDOW_KEYS` for every run of a scenario: ``records`` and ``controls`` map a run
    key (``mode`` or ``label/mode``) to its record (LoopResult.data) and controller values
    (ref_ramp, ref_freq1 and Ts from them, defaults where absent); returns key -> dict."""
    from dobcore.fmu.variables import params_from_values

    def params(ctrl):
        ctrl = dict(ctrl)
        if ctrl.get("predictor") == "auto":
            ctrl["predictor"] = "attractor"
        return params_from_values(ctrl)

    def split(key):
        label, _, mode = key.rpartition("/")
        return label, mode
    out, running = {}, {}
    for key, data in records.items():
        p = params(controls.get(key, {}))
        t = np.asarray(data["time"], dtype=float)
        e = np.asarray(data["ref1"], dtype=float) - np.asarray(data["theta1"], dtype=float)
        u = np.asarray(data["tau1"], dtype=float)
        lo, hi = float(p.ref_ramp), float(metrics_from)
        m = (t >= lo - 1e-9 * p.Ts) & (t < hi - 1e-9 * p.Ts)
        row = {k: math.nan for k in WINDOW_KEYS}
        row.update(learning_from=lo, steady_from=hi, predictor_baseline=None)
        if m.sum() >= 3:
            row["theta1_rms_error_learning"] = _rms(e[m])
            row["theta1_max_error_learning"] = float(np.max(np.abs(e[m])))
            ur = _rms(u[m])
            row["torque_chatter_learning"] = _rms(np.diff(u[m])) / ur if ur > 0 else math.nan
            row["torque_step_rms_learning"], row["torque_variation_rate_learning"] = \
                chatter(u[m], p.Ts)
        ready = np.flatnonzero(np.asarray(data["predictor_ready"], dtype=float) == 1.0)
        if ready.size:
            row["predictor_ready_from"] = float(t[ready[0]])
        period = max(1, int(round(1.0 / (p.ref_freq1 * p.Ts)))) if p.ref_freq1 > 0 else \
            max(1, int(round(1.0 / p.Ts)))
        running[key] = (t, running_rms(e, period), lo + period * p.Ts)
        out[key] = row
    for key, row in out.items():
        label, mode = split(key)
        base = f"{label}/{BASELINE_MODE}" if label else BASELINE_MODE
        if mode == BASELINE_MODE or base not in running:
            continue
        t, r, start = running[key]
        row["predictor_baseline"] = base
        if len(t) == len(running[base][0]):  # a run (or baseline) that stopped early: NaN
            row["predictor_helps_from"] = helps_from(t, r, running[base][1], start)
    return out
