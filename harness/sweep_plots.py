"""Figures and report.md of a sweep (matplotlib, Agg backend).

Two swept settings: a heat map of theta1_rms_error per mode, and of the ratio attractor /
estimate (< 1: the attractor predictor wins). One: lines per mode. Monte Carlo: histograms per
mode.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib import patheffects  # noqa: E402
import numpy as np  # noqa: E402

METRIC = "theta1_rms_error"


def _ok(df):
    return df[df["status"] == "ok"]


def _pivot(df, mode, x, y):
    d = _ok(df[df["mode"] == mode])
    xs = sorted(df[x].dropna().unique())
    ys = sorted(df[y].dropna().unique())
    z = np.full((len(ys), len(xs)), np.nan)
    for _, r in d.iterrows():
        z[ys.index(r[y]), xs.index(r[x])] = r[METRIC]
    return xs, ys, z


def _heat(ax, xs, ys, z, title, x, y, cmap="viridis", center=None):
    kw = {}
    if center is not None and np.isfinite(z).any():
        lim = np.nanmax(np.abs(np.log2(z[np.isfinite(z)]))) or 1.0
        z = np.log2(z)
        kw = {"vmin": -lim, "vmax": lim}
    im = ax.imshow(z, origin="lower", aspect="auto", cmap=cmap, **kw)
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title, fontsize=9)
    for i in range(len(ys)):
        for j in range(len(xs)):
            v = z[i, j]
            txt = "x" if not math.isfinite(v) else (f"{2 ** v:.2f}" if center is not None
                                                     else f"{v * 1e3:.2f}")
            ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="k",
                    path_effects=[patheffects.withStroke(linewidth=2, foreground="w")])
    bar = plt.colorbar(im, ax=ax)
    bar.set_label("log2 of the ratio" if center is not None else "theta1 RMS error (rad)")


def write_plots_and_report(spec, df, out: Path, summary: dict) -> list[str]:
    out = Path(out)
    modes = list(spec.modes)
    figs = []
    grid_keys = [keys[0] for keys, _ in spec.grid.values()]
    if spec.random:
        keys = list(spec.random)
        fig, ax = plt.subplots(figsize=(6, 4))
        for mode in modes:
            v = _ok(df[df["mode"] == mode])[METRIC].dropna() * 1e3
            if len(v):
                ax.hist(v, bins=min(30, max(5, len(v) // 3)), alpha=0.5, label=mode)
        ax.set_xlabel(f"{METRIC} (mrad)")
        ax.set_ylabel("points")
        ax.set_title(f"Monte Carlo over {', '.join(keys)}", fontsize=9)
        ax.legend()
        figs.append(_save(fig, out / "hist_theta1_rms_error.png"))
    elif len(grid_keys) == 2:
        x, y = grid_keys
        fig, axes = plt.subplots(1, len(modes), figsize=(4.5 * len(modes), 3.6), squeeze=False)
        for ax, mode in zip(axes[0], modes):
            xs, ys, z = _pivot(df, mode, x, y)
            _heat(ax, xs, ys, z, f"{mode}: {METRIC} (mrad; x = not ok)", x, y)
        figs.append(_save(fig, out / "heatmap_theta1_rms_error.png"))
        if "attractor" in modes and "estimate" in modes:
            xs, ys, za = _pivot(df, "attractor", x, y)
            _, _, ze = _pivot(df, "estimate", x, y)
            fig, ax = plt.subplots(figsize=(5.5, 4))
            _heat(ax, xs, ys, za / ze, "attractor / estimate (< 1: attractor wins)", x, y,
                  cmap="RdBu_r", center=1.0)
            figs.append(_save(fig, out / "heatmap_ratio_attractor_estimate.png"))
    elif len(grid_keys) == 1:
        x = grid_keys[0]
        fig, ax = plt.subplots(figsize=(6, 4))
        for mode in modes:
            d = _ok(df[df["mode"] == mode]).sort_values(x)
            ax.plot(d[x], d[METRIC] * 1e3, "o-", label=mode)
        ax.set_xlabel(x)
        ax.set_ylabel(f"{METRIC} (mrad)")
        ax.set_yscale("log")
        ax.legend()
        figs.append(_save(fig, out / "lines_theta1_rms_error.png"))
    _report(spec, df, out, summary, figs)
    return figs


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _report(spec, df, out: Path, summary: dict, figs):
    counts = df.groupby(["mode", "status"]).size().unstack(fill_value=0)
    lines = [f"# Sweep {Path(spec.path).name}", "",
             f"Base scenario `{Path(spec.base).name}`, engine `{spec.engine}`, modes "
             f"{', '.join(spec.modes)}; t_end = {spec.t_end}, metrics_from = "
             f"{spec.metrics_from}; seed {spec.seed}.", "",
             f"{summary['rows']} rows ({summary['new']} new, {summary['skipped']} from an "
             f"earlier run); this run took {summary['elapsed']:.1f} s "
             f"({summary['rate']:.2f} rows/s).", "", "## Status per mode", "",
             "| mode | " + " | ".join(counts.columns) + " |",
             "|---" * (len(counts.columns) + 1) + "|"]
    for mode, r in counts.iterrows():
        lines.append(f"| {mode} | " + " | ".join(str(int(v)) for v in r) + " |")
    settings = [k for ks, _ in spec.grid.values() for k in ks] + list(spec.random)
    if not spec.random:
        lines += ["", f"## {METRIC} (mrad) per point", "",
                  "| " + " | ".join(settings + list(spec.modes)) + " | best |",
                  "|---" * (len(settings) + len(spec.modes) + 1) + "|"]
        for _, g in df.groupby("point"):
            r0 = g.iloc[0]
            vals = {}
            for mode in spec.modes:
                m = g[g["mode"] == mode]
                vals[mode] = (float(m[METRIC].iloc[0]) if len(m) and m["status"].iloc[0] == "ok"
                              else math.nan)
            fin = {k: v for k, v in vals.items() if math.isfinite(v)}
            best = min(fin, key=fin.get) if fin else "-"
            lines.append("| " + " | ".join(f"{r0[k]}" for k in settings) + " | "
                         + " | ".join(f"{v * 1e3:.3f}" if math.isfinite(v) else
                                      "fail" for v in vals.values()) + f" | {best} |")
    else:
        lines += ["", f"## {METRIC} (mrad) over the draws", "", "| mode | ok | median | p90 |",
                  "|---|---|---|---|"]
        for mode in spec.modes:
            v = _ok(df[df["mode"] == mode])[METRIC].dropna() * 1e3
            lines.append(f"| {mode} | {len(v)} | {v.median():.3f} | {v.quantile(0.9):.3f} |"
                         if len(v) else f"| {mode} | 0 | - | - |")
    bad = df[df["status"] != "ok"]
    if len(bad):
        lines += ["", "## Failed points", ""]
        for _, r in bad.head(50).iterrows():
            lines.append(f"- point {r['point']} {r['mode']}: {r['status']}: {r['error']}")
    if figs:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figs]
    lines += ["", "Re-run any point alone with `attractor-dob run BASE --engine ENGINE --set ...` "
              "using its `assignments` column (a JSON list; plus `scenario.modes=[\"MODE\"]`).", ""]
    (out / "report.md").write_text("\n".join(lines))
