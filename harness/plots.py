"""Figures of a scenario run (matplotlib, Agg backend): the paper's Figs. 3-4 and 6-9 and a
metrics bar chart. Each function takes the per-mode records and writes one PNG."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dobcore.embedding import delay_embed  # noqa: E402

__all__ = ["plot_angles", "plot_disturbance", "plot_attractor", "plot_metric_bars"]

_COLORS = {"none": "tab:gray", "estimate": "tab:blue", "linear": "tab:red",
           "attractor": "tab:green", "attractor_literal": "tab:olive", "auto": "tab:purple"}
_OTHER = "tab:brown"  # a mode the table does not name (a scenario's own [modes.<name>])


def _color(mode):
    return _COLORS.get(mode.split("/")[-1], _OTHER)


def plot_angles(records: dict, path: Path, *, window: tuple[float, float] | None = None) -> Path:
    """theta1 (with its reference) and theta2 against time, one row per mode (Figs. 6-7)."""
    modes = list(records)
    fig, axes = plt.subplots(len(modes), 2, figsize=(12, 2.1 * len(modes) + 0.6), sharex=True,
                             squeeze=False)
    for row, mode in enumerate(modes):
        d = records[mode]
        t = d["time"]
        sel = np.ones_like(t, bool) if window is None else (t >= window[0]) & (t <= window[1])
        a1, a2 = axes[row]
        a1.plot(t[sel], d["ref1"][sel], "k--", lw=0.8, label="ref1")
        a1.plot(t[sel], d["theta1"][sel], color=_color(mode), lw=1.0, label="theta1")
        a1.set_ylabel(f"{mode}\nrad")
        a2.plot(t[sel], d["theta2"][sel], color=_color(mode), lw=1.0)
        if row == 0:
            a1.set_title("theta1 and its reference (Fig. 6)")
            a2.set_title("theta2, passive joint (Fig. 7)")
            a1.legend(loc="upper right", fontsize=7)
    for a in axes[-1]:
        a.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_disturbance(records: dict, path: Path, *, modes=("attractor", "linear"),
                     window: tuple[float, float]) -> Path:
    """Fed-back (predicted) vs DOB estimate vs true disturbance on axis 1 (Figs. 8-9), for
    the proposed and the conventional predictor; for every run when neither was run."""
    modes = [m for m in records if m.split("/")[-1] in modes] or list(records)
    fig, axes = plt.subplots(len(modes), 1, figsize=(11, 2.8 * len(modes) + 0.4), squeeze=False)
    for ax, mode in zip(axes[:, 0], modes):
        d = records[mode]
        t = d["time"]
        sel = (t >= window[0]) & (t <= window[1])
        ax.step(t[sel], d["d_true1"][sel], where="post", color="k", lw=1.2,
                label="true (mean over the next interval)")
        ax.step(t[sel], d["d_est1"][sel], where="post", color="tab:blue", lw=0.9,
                label="DOB estimate d_est1")
        ax.step(t[sel], d["d_fb1"][sel], where="post", color=_color(mode), lw=0.9, ls="--",
                label="fed back d_fb1 (prediction)")
        ax.set_title(f"{mode}: predicted vs estimated vs true disturbance on axis 1")
        ax.set_ylabel("N m")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_attractor(series: np.ndarray, lag: int, path: Path, *, title: str) -> Path:
    """The reconstructed attractor: delay vectors [d(k), d(k-L), d(k-2L)] in 3-D (Figs. 3-4)."""
    X = delay_embed(np.asarray(series, float), 3, lag)
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    c = np.linspace(0, 1, len(X))
    ax.scatter(X[:, 0], X[:, 1], X[:, 2], c=c, cmap="viridis", s=1.5)
    ax.set_xlabel("d(k)")
    ax.set_ylabel(f"d(k-{lag})")
    ax.set_zlabel(f"d(k-{2 * lag})")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_metric_bars(metrics: dict, path: Path) -> Path:
    """Bar chart of theta1 RMS error (mrad, log), prediction NRMSE and torque chatter."""
    modes = list(metrics)
    panels = [("theta1_rms_error", "theta1 RMS error (mrad)", 1e3, True),
              ("prediction_nrmse_true", "prediction NRMSE vs true d", 1.0, True),
              ("torque_chatter", "torque chatter", 1.0, True)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
    for ax, (key, label, scale, log) in zip(axes, panels):
        vals = [metrics[m].get(key, np.nan) * scale for m in modes]
        ax.bar(range(len(modes)), vals, color=[_color(m) for m in modes])
        ax.set_xticks(range(len(modes)), modes, rotation=30, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
        if log:
            ax.set_yscale("log")
        for i, v in enumerate(vals):
            if np.isfinite(v):
                ax.text(i, v, f"{v:.3g}", ha="center", va="bottom", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
