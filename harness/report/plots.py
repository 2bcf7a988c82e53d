"""Figures of a scenario run (matplotlib, Agg backend): the paper's Figs. 3-4 and 6-9, the
tracking error, the torque and a metrics bar chart. Each function takes the per-mode records
(``{run key: {column: array}}``) and writes one PNG; every axis carries its unit, rows of one
figure share their scales, and a record that is empty, cut short or not finite (a diverged
run) is drawn as far as it goes or said to be empty, never an error.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dobcore.embedding import delay_embed  # noqa: E402

__all__ = ["plot_angles", "plot_disturbance", "plot_attractor", "plot_metric_bars",
           "plot_tracking_error", "plot_torque", "rolling_rms"]

_COLORS = {"none": "tab:gray", "estimate": "tab:blue", "linear": "tab:red",
           "attractor": "tab:green", "attractor_literal": "tab:olive", "auto": "tab:purple"}
_OTHER = "tab:brown"  # a mode the table does not name (a scenario's own [modes.<name>])
_DPI = 110


def _color(mode):
    return _COLORS.get(mode.split("/")[-1], _OTHER)


def _mode(key: str) -> str:
    return key.split("/")[-1]


def _col(d: dict, name: str) -> np.ndarray:
    return np.asarray(d.get(name, ()), dtype=float)


def _empty_note(ax, text="no finite samples (the run stopped before it)"):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=8,
            color="0.35")


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return Path(path)


def _shade_window(ax, window):
    if window is not None:
        ax.axvspan(window[0], window[1], color="0.93", zorder=0, lw=0)


def rolling_rms(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving RMS of ``x`` over ``n`` samples (fewer at the ends); NaN stays NaN."""
    x = np.asarray(x, float)
    n = max(1, int(n))
    if x.size == 0:
        return x
    sq = np.where(np.isfinite(x), x * x, 0.0)
    ok = np.isfinite(x).astype(float)
    c = np.concatenate(([0.0], np.cumsum(sq)))
    k = np.concatenate(([0.0], np.cumsum(ok)))
    i = np.arange(x.size)
    lo = np.clip(i - n // 2, 0, x.size)
    hi = np.clip(i - n // 2 + n, 0, x.size)
    cnt = k[hi] - k[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt((c[hi] - c[lo]) / cnt)
    out[~np.isfinite(x)] = np.nan
    return out


def plot_tracking_error(records: dict, path: Path, *, window: tuple[float, float] | None = None,
                        period: float | None = None) -> Path:
    """|e1| = |ref1 - theta1| in mrad against time, one row per mode on one shared log axis
    (the errors of the modes differ by up to two decades), with its RMS over one reference
    period (``period`` s) drawn over it; the metrics window is shaded."""
    keys = list(records)
    fig, axes = plt.subplots(len(keys), 1, figsize=(10, 1.55 * len(keys) + 1.0), sharex=True,
                             sharey=True, squeeze=False)
    axes = axes[:, 0]
    lows, highs = [], []
    drawn = []
    for ax, key in zip(axes, keys):
        d = records[key]
        t = _col(d, "time")
        e = np.abs(_col(d, "ref1") - _col(d, "theta1")) * 1e3 if len(t) else np.zeros(0)
        _shade_window(ax, window)
        ax.set_ylabel(f"{_mode(key)}\n|e1| (mrad)", fontsize=8)
        fin = np.isfinite(e) & (e > 0)
        if not fin.any():
            _empty_note(ax)
            continue
        Ts = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
        n = max(1, int(round((period or 1.0) / Ts)))
        r = rolling_rms(np.where(np.isfinite(e), e, np.nan), n)
        ax.plot(t[fin], e[fin], color=_color(key), lw=0.5, alpha=0.55)
        ax.plot(t, r, color="k", lw=1.1)
        if window is not None and t[-1] < window[1] - 2 * Ts:
            ax.axvline(t[-1], color="tab:red", lw=1.0)
            ax.text(t[-1], 0.5, f" the record ends at t = {t[-1]:g} s (diverged)",
                    color="tab:red", fontsize=7.5, transform=ax.get_xaxis_transform())
        drawn.append(ax)
        in_w = (t >= window[0]) if window is not None else np.ones_like(t, bool)
        good_r = r[in_w & np.isfinite(r) & (r > 0)]
        if good_r.size:
            lows.append(float(np.min(good_r)))
        highs.append(float(np.max(e[fin])))
        if window is not None:
            sel = (t >= window[0]) & np.isfinite(e)
            if sel.any():
                ax.text(0.995, 0.93, f"RMS over the window {np.sqrt(np.mean(e[sel] ** 2)):.3g} mrad",
                        ha="right", va="top", transform=ax.transAxes, fontsize=7.5,
                        bbox=dict(fc="w", ec="none", alpha=0.8, pad=1))
    if drawn:
        lo = max(min(lows) / 10 if lows else min(highs) / 1e3, max(highs) * 1e-6)
        for ax in axes:
            ax.set_yscale("log")
        axes[0].set_ylim(lo, max(highs) * 2)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Tracking error of axis 1, |ref1 - theta1| (mrad, log scale shared by the rows); "
                 "black: RMS over one reference period; shaded: the metrics window", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_torque(records: dict, path: Path, *, window: tuple[float, float],
                tau_max: dict | None = None) -> Path:
    """The torque tau1 (N m) over ``window``, one row per mode on one shared scale, with the
    torque limit +-``tau_max[key]`` drawn (or said to be off the scale)."""
    keys = list(records)
    tau_max = tau_max or {}
    fig, axes = plt.subplots(len(keys), 1, figsize=(10, 1.5 * len(keys) + 1.0), sharex=True,
                             sharey=True, squeeze=False)
    axes = axes[:, 0]
    peak = max([float(np.max(np.abs(u[sel]))) for u, sel in
                (_torque_in(records[k], window) for k in keys) if sel.any()], default=0.0)
    limits = [v for v in (tau_max.get(k) for k in keys) if v is not None and math.isfinite(v)]
    show_limit = bool(limits) and (peak == 0 or max(limits) <= 3 * max(peak, 1e-12))
    span = max([peak] + (limits if show_limit else [])) or 1.0
    for ax, key in zip(axes, keys):
        t = _col(records[key], "time")
        u, sel = _torque_in(records[key], window)
        ax.set_ylabel(f"{_mode(key)}\ntau1 (N m)", fontsize=8)
        _torque_limit(ax, tau_max.get(key), show_limit, window[0])
        if not sel.any():
            _empty_note(ax, "no finite samples in this window")
            continue
        ax.step(t[sel], u[sel], where="post", color=_color(key), lw=0.8)
    axes[0].set_ylim(-1.15 * span, 1.15 * span)
    axes[0].set_xlim(*window)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Torque of axis 1 over {window[0]:g}..{window[1]:g} s (N m, one scale for "
                 f"all rows); red dashed: the torque limit", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def _torque_in(d: dict, window) -> tuple[np.ndarray, np.ndarray]:
    """tau1 and the mask of its finite samples inside ``window``."""
    t, u = _col(d, "time"), _col(d, "tau1")
    return u, (t >= window[0]) & (t <= window[1]) & np.isfinite(u)


def _torque_limit(ax, lim, show: bool, t0: float) -> None:
    """The limit +-lim as red dashed lines, or a note that it is off the scale."""
    if lim is None:
        return
    if math.isfinite(lim) and show:
        for s in (1, -1):
            ax.axhline(s * lim, color="tab:red", ls="--", lw=0.9)
        ax.text(t0, lim, f" limit ±{lim:g} N m", color="tab:red", fontsize=7,
                va="top", ha="left")
    else:
        ax.text(0.995, 0.93, f"limit ±{lim:g} N m (off the scale)", ha="right", va="top",
                transform=ax.transAxes, fontsize=7, color="tab:red")


def plot_angles(records: dict, path: Path, *, window: tuple[float, float] | None = None) -> Path:
    """theta1 (with its reference) and theta2 against time in rad, one row per mode (Figs.
    6-7); each column shares its scale."""
    modes = list(records)
    fig, axes = plt.subplots(len(modes), 2, figsize=(12, 2.1 * len(modes) + 0.6), sharex=True,
                             sharey="col", squeeze=False)
    for row, mode in enumerate(modes):
        d = records[mode]
        t = _col(d, "time")
        sel = np.ones_like(t, bool) if window is None else (t >= window[0]) & (t <= window[1])
        a1, a2 = axes[row]
        if not sel.any():
            _empty_note(a1)
            _empty_note(a2)
        else:
            a1.plot(t[sel], _col(d, "ref1")[sel], "k--", lw=0.8, label="ref1")
            a1.plot(t[sel], _col(d, "theta1")[sel], color=_color(mode), lw=1.0, label="theta1")
            a2.plot(t[sel], _col(d, "theta2")[sel], color=_color(mode), lw=1.0)
        a1.set_ylabel(f"{_mode(mode)}\ntheta1 (rad)", fontsize=8)
        a2.set_ylabel("theta2 (rad)", fontsize=8)
        if row == 0:
            a1.set_title("theta1 and its reference ref1 (rad; Fig. 6)", fontsize=9)
            a2.set_title("theta2, the passive joint, relative to link 1 (rad; Fig. 7)",
                         fontsize=9)
            if sel.any():
                a1.legend(loc="upper right", fontsize=7)
    for a in axes[-1]:
        a.set_xlabel("time (s)")
    fig.tight_layout()
    return _save(fig, path)


def _steepest(t, d, window, width):
    """A zoom window of ``width`` s inside ``window`` centred on the steepest part of ``d``."""
    sel = (t >= window[0]) & (t <= window[1]) & np.isfinite(d)
    if sel.sum() < 3:
        return window[0], min(window[1], window[0] + width)
    ts, ds = t[sel], d[sel]
    i = int(np.argmax(np.abs(np.diff(ds))))
    c = min(max(ts[i], window[0] + width / 2), window[1] - width / 2)
    return c - width / 2, c + width / 2


def plot_disturbance(records: dict, path: Path, *, modes=("estimate", "attractor", "linear"),
                     window: tuple[float, float], zoom: float = 0.25) -> Path:
    """True vs DOB-estimated vs fed-back disturbance on axis 1 (N m; Figs. 8-9) for the DOB
    alone and the two predictors (every run when none of them ran): left ``window`` on one
    scale for all rows, right a ``zoom`` s close-up of the steepest part, where the one-sample
    lag of the estimate shows."""
    keys = _in_order(records, modes)
    fig, axes = plt.subplots(len(keys), 2, figsize=(12, 2.6 * len(keys) + 0.6), squeeze=False,
                             gridspec_kw={"width_ratios": [2.3, 1]})
    ref_key = next((k for k in keys if _mode(k) == "estimate"), keys[0])
    t_ref, d_ref = _col(records[ref_key], "time"), _col(records[ref_key], "d_true1")
    z = _steepest(t_ref, d_ref, window, zoom)
    lo_all, hi_all = [], []
    for row, key in enumerate(keys):
        d = records[key]
        for col, w in enumerate((window, z)):
            vals = _disturbance_panel(axes[row, col], key, d, w)
            if col == 0 and vals is not None and vals.size:
                lo_all.append(vals.min())
                hi_all.append(vals.max())
        axes[row, 0].set_ylabel(f"{_mode(key)}\nd1 (N m)", fontsize=8)
        axes[row, 0].set_title(f"{key}: true, estimated and fed-back disturbance on axis 1, "
                               f"{window[0]:g}..{window[1]:g} s", fontsize=9)
        axes[row, 1].set_title(f"zoom {z[0]:.2f}..{z[1]:.2f} s (own scale)", fontsize=9)
        if axes[row, 0].get_legend_handles_labels()[0]:
            axes[row, 0].legend(loc="upper right", fontsize=7)
    if lo_all:  # the left column on one scale
        pad = 0.08 * (max(hi_all) - min(lo_all) or 1.0)
        for row in range(len(keys)):
            axes[row, 0].set_ylim(min(lo_all) - pad, max(hi_all) + pad)
    for a in axes[-1]:
        a.set_xlabel("time (s)")
    fig.tight_layout()
    return _save(fig, path)


def _in_order(records: dict, modes) -> list:
    """The run keys whose mode is one of ``modes``, in that order (every key when none is)."""
    keys = [k for k in records if _mode(k) in modes] or list(records)
    order = {m: i for i, m in enumerate(modes)}
    return sorted(keys, key=lambda k: order.get(_mode(k), len(order)))


def _disturbance_panel(a, key: str, d: dict, w) -> np.ndarray | None:
    """One panel of :func:`plot_disturbance` over ``w``: true, estimated and fed-back d1;
    returns the finite values drawn (None: nothing to draw, said in the panel)."""
    t = _col(d, "time")
    sel = (t >= w[0]) & (t <= w[1])
    if not sel.any() or not np.isfinite(_col(d, "d_true1")[sel]).any():
        _empty_note(a)
        return None
    a.step(t[sel], _col(d, "d_true1")[sel], where="post", color="k", lw=1.3,
           label="true d1 (mean over the interval it acts on)")
    a.step(t[sel], _col(d, "d_est1")[sel], where="post", color="tab:blue", lw=1.0,
           label="DOB estimate d_est1")
    fb_label = ("fed back d_fb1 = d_est1 (no predictor)" if _mode(key) == "estimate"
                else "fed back d_fb1 (one-step prediction)")
    a.step(t[sel], _col(d, "d_fb1")[sel], where="post", color=_color(key), lw=1.0,
           ls="--", label=fb_label)
    a.set_xlim(*w)
    vals = np.concatenate([_col(d, c)[sel] for c in ("d_true1", "d_est1", "d_fb1")])
    return vals[np.isfinite(vals)]


def plot_attractor(series: np.ndarray, lag: int, path: Path, *, title: str,
                   time: np.ndarray | None = None) -> Path:
    """The reconstructed attractor: delay vectors [d(k), d(k-L), d(k-2L)] in 3-D (Figs. 3-4),
    coloured by the time of d(k) (s) with a colour bar."""
    x = np.asarray(series, float)
    lag = max(1, int(lag))
    fig = plt.figure(figsize=(7.2, 5.8))
    ax = fig.add_subplot(projection="3d")
    ok = x.size > 2 * lag + 2 and np.isfinite(x).all()
    if ok:
        X = delay_embed(x, 3, lag)
        t = (np.asarray(time, float)[-len(X):] if time is not None and len(time) >= len(X)
             else np.arange(len(X), dtype=float))
        sc = ax.scatter(X[:, 0], X[:, 1], X[:, 2], c=t, cmap="viridis", s=1.5)
        bar = fig.colorbar(sc, ax=ax, shrink=0.7, pad=0.12)
        bar.set_label("time of d(k) (s)" if time is not None else "sample k")
    else:
        ax.text2D(0.5, 0.5, "too few finite samples to embed", ha="center",
                  transform=ax.transAxes, fontsize=9, color="0.35")
    ax.set_xlabel("d_est1(k) (N m)", fontsize=8)
    ax.set_ylabel(f"d_est1(k-{lag}) (N m)", fontsize=8)
    ax.set_zlabel(f"d_est1(k-{2 * lag}) (N m)", fontsize=8)
    fig.suptitle(title, fontsize=9, wrap=True)
    fig.tight_layout()
    return _save(fig, path)


def plot_metric_bars(metrics: dict, path: Path) -> Path:
    """Bar chart of theta1 RMS error (mrad), prediction NRMSE vs true d and torque chatter
    (both without unit), each on a log axis; a run without a value says why."""
    modes = list(metrics)
    panels = [("theta1_rms_error", "theta1 RMS error (mrad)", 1e3),
              ("prediction_nrmse_true", "prediction NRMSE vs true d (no unit)", 1.0),
              ("torque_chatter", "torque chatter (no unit)", 1.0)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 3.8))
    for ax, (key, label, scale) in zip(axes, panels):
        raw = [metrics[m].get(key) for m in modes]
        vals = np.array([v * scale if isinstance(v, (int, float)) and v is not None
                         and math.isfinite(v) else np.nan for v in raw], float)
        good = np.isfinite(vals) & (vals > 0)
        heights = np.where(good, vals, 0.0)
        ax.bar(range(len(modes)), heights, color=[_color(m) for m in modes])
        ax.set_xticks(range(len(modes)), [_mode(m) for m in modes], rotation=30, ha="right",
                      fontsize=8)
        ax.set_title(label, fontsize=9)
        if good.any():
            ax.set_yscale("log")
            lo, hi = vals[good].min(), vals[good].max()
            ax.set_ylim(lo / 3, hi * 3)
            base = lo / 3
        else:
            base = 0.0
            ax.set_yticks([])
        for i, v in enumerate(vals):
            if good[i]:
                ax.text(i, v, f"{v:.3g}", ha="center", va="bottom", fontsize=7)
            else:
                why = "diverged" if metrics[modes[i]].get("diverged") else "n/a"
                ax.text(i, base if base > 0 else 0.5, why, ha="center", va="bottom", fontsize=7,
                        color="tab:red", rotation=90,
                        transform=ax.transData if base > 0 else ax.get_xaxis_transform())
    fig.tight_layout()
    return _save(fig, path)
