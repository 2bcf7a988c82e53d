"""Figures and report.md of a sweep (matplotlib, Agg backend).

Two swept settings: a heat map of theta1_rms_error per mode, and of the ratio attractor /
estimate (< 1: the attractor predictor wins). One: lines per mode. Monte Carlo: histograms per
mode. Every figure and report.md state the window the metrics score (metrics_from..t_end of the
runs: the rows' ``window_from`` and ``window_to``, s).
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


def _axis_label(key: str) -> str:
    """A setting's name with its unit, from the FMUs' variable tables (``controller.Ts (s)``)."""
    section, _, name = key.partition(".")
    unit = None
    try:
        if section == "controller":
            from dobcore.fmu.variables import BY_NAME
            unit = getattr(BY_NAME.get(name), "unit", None)
        elif section == "plant":
            from plant_model.variables import VARIABLES
            unit = next((v.unit for v in VARIABLES if v.name == name), None)
    except ImportError:   # the variable tables are not importable: a label without its unit
        unit = None
    return f"{key} ({unit})" if unit else key


def window_text(spec, df) -> str:
    """The scored window in words, e.g. ``"scored over 15..30 s"``: from the rows'
    ``window_from`` / ``window_to`` (s), else from the spec, else the base scenario's."""
    def finite(v):
        return isinstance(v, (int, float)) and math.isfinite(v)
    pairs = set()
    if "window_from" in df and "window_to" in df:
        pairs = {(a, b) for a, b in zip(df["window_from"], df["window_to"])
                 if finite(a) and finite(b)}
    if not pairs and spec.metrics_from is not None and spec.t_end is not None:
        pairs = {(spec.metrics_from, spec.t_end)}
    if len(pairs) == 1:
        (a, b), = pairs
        return f"scored over {a:g}..{b:g} s"
    if pairs:
        return (f"scored over metrics_from..t_end of each run ({len(pairs)} windows: see "
                f"window_from, window_to)")
    return "scored over the base scenario's metrics window"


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


def _heat(ax, xs, ys, z, title, x, y, *, norm, cmap="viridis", fmt="{:.2f}"):
    """One heat map panel: the cells coloured on ``norm`` (shared by the panels of a figure)
    and labelled with ``fmt`` in the colour bar's unit; "x" marks a point that is not ok."""
    im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap, norm=norm)
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
    ax.set_xlabel(_axis_label(x))
    ax.set_ylabel(_axis_label(y))
    ax.set_title(title, fontsize=9)
    for i in range(len(ys)):
        for j in range(len(xs)):
            v = z[i, j]
            txt = "x" if not math.isfinite(v) else fmt.format(v)
            ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="k",
                    path_effects=[patheffects.withStroke(linewidth=2, foreground="w")])
    return im


def _log_norm(values, center: float | None = None):
    """A LogNorm over the finite positive ``values``; with ``center``, symmetric about it in
    log scale (so the colour map's middle is ``center``)."""
    from matplotlib.colors import LogNorm
    v = np.asarray([a for a in np.ravel(values) if math.isfinite(a) and a > 0])
    if not v.size:
        return LogNorm(vmin=1e-3, vmax=1.0) if center is None else LogNorm(vmin=0.5, vmax=2.0)
    if center is None:
        lo, hi = float(v.min()), float(v.max())
        if hi <= lo:
            lo, hi = lo / 2, hi * 2
        return LogNorm(vmin=lo, vmax=hi)
    lim = float(np.max(np.abs(np.log(v / center)))) or math.log(2)
    return LogNorm(vmin=center * math.exp(-lim), vmax=center * math.exp(lim))


def write_plots_and_report(spec, df, out: Path, summary: dict) -> list[str]:
    """Write the figures that fit the spec (a histogram for [random], heat maps for two grid
    axes, lines for one) and report.md into ``out``; return the figure file names."""
    out = Path(out)
    grid_keys = [keys[0] for keys, _ in spec.grid.values()]
    window = window_text(spec, df)
    if spec.random:
        figs = [_histogram(spec, df, out, window)]
    elif len(grid_keys) == 2:
        figs = _heat_maps(spec, df, out, window, *grid_keys)
    elif len(grid_keys) == 1:
        figs = [_lines(spec, df, out, window, grid_keys[0])]
    else:
        figs = []
    _report(spec, df, out, summary, figs)
    return figs


def _histogram(spec, df, out: Path, window: str) -> str:
    fig, ax = plt.subplots(figsize=(6, 4))
    for mode in spec.modes:
        v = _ok(df[df["mode"] == mode])[METRIC].dropna() * 1e3
        if len(v):
            ax.hist(v, bins=min(30, max(5, len(v) // 3)), alpha=0.5, label=mode)
    ax.set_xlabel(f"{METRIC} (mrad)")
    ax.set_ylabel("points")
    ax.set_title(f"Monte Carlo over {', '.join(spec.random)}; {window}", fontsize=9)
    ax.legend(title=window, title_fontsize=7)
    return _save(fig, out / "hist_theta1_rms_error.png")


def _heat_maps(spec, df, out: Path, window: str, x: str, y: str) -> list[str]:
    """The error per mode on one colour scale (mrad), and the ratio attractor / estimate."""
    modes = list(spec.modes)
    pivots = {mode: _pivot(df, mode, x, y) for mode in modes}
    mrad = {mode: z * 1e3 for mode, (_, _, z) in pivots.items()}
    norm = _log_norm(np.concatenate([z.ravel() for z in mrad.values()]))
    fig, axes = plt.subplots(1, len(modes), figsize=(4.3 * len(modes) + 1.2, 3.8),
                             squeeze=False, layout="constrained")
    for ax, mode in zip(axes[0], modes):
        xs, ys, _ = pivots[mode]
        im = _heat(ax, xs, ys, mrad[mode], f"{mode}: theta1 RMS error (mrad; x = not ok)",
                   x, y, norm=norm, fmt="{:.3g}")
    bar = fig.colorbar(im, ax=list(axes[0]), shrink=0.95)
    bar.set_label("theta1 RMS error (mrad, log scale)")
    _ratio_ticks(bar, [m * 10.0 ** e for e in range(-3, 4) for m in (1, 2, 5)])
    fig.suptitle(f"theta1 RMS error per mode (mrad), {window}; one colour scale for all "
                 f"panels", fontsize=10)
    figs = [_save(fig, out / "heatmap_theta1_rms_error.png", tight=False)]
    if "attractor" in modes and "estimate" in modes:
        figs.append(_ratio_map(pivots, out, window, x, y))
    return figs


def _ratio_map(pivots: dict, out: Path, window: str, x: str, y: str) -> str:
    xs, ys, za = pivots["attractor"]
    _, _, ze = pivots["estimate"]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = za / ze
    fig, ax = plt.subplots(figsize=(6.2, 4.2), layout="constrained")
    im = _heat(ax, xs, ys, ratio, f"theta1 RMS error, attractor / estimate, {window}\n"
               "(< 1: the attractor predictor wins)", x, y,
               norm=_log_norm(ratio, center=1.0), cmap="RdBu_r", fmt="{:.2f}")
    bar = fig.colorbar(im, ax=ax)
    bar.set_label("ratio attractor / estimate (log scale, 1 = a tie)")
    _ratio_ticks(bar)
    return _save(fig, out / "heatmap_ratio_attractor_estimate.png", tight=False)


def _lines(spec, df, out: Path, window: str, x: str) -> str:
    fig, ax = plt.subplots(figsize=(6, 4))
    for mode in spec.modes:
        d = _ok(df[df["mode"] == mode]).sort_values(x)
        ax.plot(d[x], d[METRIC] * 1e3, "o-", label=mode)
    ax.set_xlabel(_axis_label(x))
    ax.set_ylabel("theta1 RMS error (mrad)")
    ax.set_title(f"theta1 RMS error per mode, {window}", fontsize=9)
    if ax.get_lines() and any(np.any(np.isfinite(ln.get_ydata()) & (ln.get_ydata() > 0))
                              for ln in ax.get_lines()):
        ax.set_yscale("log")
        ax.legend(title=window, title_fontsize=7)
    else:
        ax.text(0.5, 0.5, "no point finished", ha="center", transform=ax.transAxes)
    return _save(fig, out / "lines_theta1_rms_error.png")


def _ratio_ticks(bar, ticks=(0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1, 2, 4, 10, 20, 50, 100)) -> None:
    """Colour bar ticks at plain numbers (by default ratios 0.1, 0.25, 0.5, 1, 2, 4, 10, ...)
    inside its range, written as they are (no powers of ten)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator
    lo, hi = bar.norm.vmin, bar.norm.vmax
    ticks = [t for t in ticks if lo <= t <= hi]
    bar.ax.yaxis.set_major_locator(FixedLocator(ticks))
    bar.ax.yaxis.set_minor_locator(NullLocator())
    bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))


def _save(fig, path: Path, tight: bool = True) -> str:
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _report(spec, df, out: Path, summary: dict, figs) -> None:
    """report.md: what ran, the window, the status per mode, the metric per point (or over
    the draws), the points that are not ok, the figures."""
    lines = _report_head(spec, df, summary) + _status_table(df)
    lines += _draw_table(spec, df) if spec.random else _point_table(spec, df)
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


def _report_head(spec, df, summary: dict) -> list[str]:
    lines = [f"# Sweep {Path(spec.path).name}", "",
             f"Base scenario `{Path(spec.base).name}`, engine `{spec.engine}`, modes "
             f"{', '.join(spec.modes)}; seed {spec.seed}.", "",
             f"**Window:** every metric is {window_text(spec, df)} of each run "
             f"(metrics_from..t_end; the columns window_from, window_to).", "",
             f"{summary['rows']} rows ({summary['new']} new, {summary['skipped']} from an "
             f"earlier run); this run took {summary['elapsed']:.1f} s "
             f"({summary['rate']:.2f} rows/s).", ""]
    lim = summary.get("limited")
    if lim:
        lines += [f"**Limited by --max-points {lim['max_points']}:** the spec gives "
                  f"{lim['points']} points ({lim['runs']} runs); this sweep ran the first "
                  f"{lim['ran_points']} ({lim['ran_runs']} runs). `--resume` with a larger "
                  f"`--max-points` adds the rest.", ""]
    return lines


def _status_table(df) -> list[str]:
    counts = df.groupby(["mode", "status"]).size().unstack(fill_value=0)
    lines = ["## Status per mode", "",
             "| mode | " + " | ".join(counts.columns) + " |",
             "|---" * (len(counts.columns) + 1) + "|"]
    for mode, r in counts.iterrows():
        lines.append(f"| {mode} | " + " | ".join(str(int(v)) for v in r) + " |")
    return lines


def _point_values(spec, g) -> dict:
    """The metric of each mode at one point (NaN where that row is not ok)."""
    vals = {}
    for mode in spec.modes:
        m = g[g["mode"] == mode]
        vals[mode] = (float(m[METRIC].iloc[0]) if len(m) and m["status"].iloc[0] == "ok"
                      else math.nan)
    return vals


def _point_table(spec, df) -> list[str]:
    settings = [k for ks, _ in spec.grid.values() for k in ks]
    lines = ["", f"## {METRIC} (mrad) per point", "",
             "| " + " | ".join(settings + list(spec.modes)) + " | best |",
             "|---" * (len(settings) + len(spec.modes) + 1) + "|"]
    for _, g in df.groupby("point"):
        r0 = g.iloc[0]
        vals = _point_values(spec, g)
        fin = {k: v for k, v in vals.items() if math.isfinite(v)}
        best = min(fin, key=fin.get) if fin else "-"
        lines.append("| " + " | ".join(f"{r0[k]}" for k in settings) + " | "
                     + " | ".join(f"{v * 1e3:.3f}" if math.isfinite(v) else
                                  "fail" for v in vals.values()) + f" | {best} |")
    return lines


def _draw_table(spec, df) -> list[str]:
    lines = ["", f"## {METRIC} (mrad) over the draws", "", "| mode | ok | median | p90 |",
             "|---|---|---|---|"]
    for mode in spec.modes:
        v = _ok(df[df["mode"] == mode])[METRIC].dropna() * 1e3
        lines.append(f"| {mode} | {len(v)} | {v.median():.3f} | {v.quantile(0.9):.3f} |"
                     if len(v) else f"| {mode} | 0 | - | - |")
    return lines
