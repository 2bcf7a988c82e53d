"""The report of a run (harness/report/__init__.py, harness/report/plots.py) and of a sweep (harness/sweep/report.py),
on synthetic records (no co-simulation): the first paragraph made from the metrics, the
definitions, the figures drawn with each variant's own settings and with their units and shared
scales, report.html self-contained, a diverged run reported instead of crashing, and an
output folder re-used without leftovers."""
from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pytest

from harness import report
from harness.report import plots
from harness.report.document import html_image_problems
from harness.report.figures import _figure_jobs
from harness.report.outputs import previous_outputs
from harness.report.summary import FIGURE_STEMS, run_settings, run_specs
from harness.report.metrics import METRIC_KEYS, compute_metrics, metric_definitions
from harness.engine.record import COLUMNS
from harness.scenario.scenarios import load_scenario

PNG = b"\x89PNG\r\n\x1a\n"


def record(Ts: float, t_end: float, err: float, *, chatter: float = 0.0, lag: int = 1,
           tau_max: float = 30.0, stop: float | None = None) -> dict:
    """A plausible closed-loop record: tracking error of amplitude ``err`` rad, a smooth
    disturbance, an estimate ``lag`` samples late, a torque with ``chatter`` added."""
    t = np.arange(int(round(t_end / Ts)) + 1) * Ts
    if stop is not None:
        t = t[t <= stop]
    w = 2 * np.pi * 0.7
    ref = 0.3 * np.sin(w * t)
    d = 8 * np.sin(w * t + 0.3) + 2 * np.sin(2 * w * t)
    est = np.concatenate([np.full(lag, d[0]), d[:-lag]]) if len(d) > lag else d.copy()
    tau = 3 * np.sin(w * t) + chatter * np.where(np.arange(t.size) % 2, 1.0, -1.0)
    tau = np.clip(tau, -tau_max, tau_max)
    out = {c: np.zeros(t.size) for c in COLUMNS}
    out.update(time=t, ref1=ref, theta1=ref - err * math.sqrt(2) * np.sin(w * t + 1.0),
               theta2=1.2 * np.sin(w * t - 0.5), tau1=tau, d_true1=d, d_est1=est, d_fb1=est,
               predictor_ready=np.ones(t.size))
    return out


def metrics_of(rec, sc, tau_max=30.0, error=None):
    return compute_metrics(rec, metrics_from=sc.metrics_from, t_end=sc.t_end, ref_freq=0.7,
                           tau_max=tau_max, error=error)


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    """A paper-like run: none 17 mrad, estimate 1.0 mrad, linear 19 mrad (saturating and
    chattering), attractor 0.28 mrad (its fed-back value on time)."""
    sc = load_scenario("paper", ["scenario.t_end=12.0", "scenario.metrics_from=6.0"])
    recs = {"none": record(0.01, 12, 0.017), "estimate": record(0.01, 12, 1.0e-3),
            "linear": record(0.01, 12, 0.019, chatter=40.0),
            "attractor": record(0.01, 12, 0.28e-3), "attractor_literal": record(0.01, 12, 0.8e-3)}
    recs["attractor"]["d_fb1"] = recs["attractor"]["d_true1"].copy()
    recs["none"]["d_fb1"] = np.zeros_like(recs["none"]["time"])
    ms = {k: metrics_of(v, sc) for k, v in recs.items()}
    out = tmp_path_factory.mktemp("paper")
    doc = report.write_outputs(out, sc, recs, ms, {}, engine="reference",
                               timings={k: 0.1 for k in recs})
    return sc, out, doc


def test_first_paragraph_tells_the_result_why_and_caveats(paper_out):
    _, out, doc = paper_out
    md = (out / "report.md").read_text().splitlines()
    first = md[2]
    assert first == doc["summary"]
    assert first.startswith("`attractor` tracks best, with a theta1 RMS error of")
    assert "over 6..12 s" in first
    assert re.search(r"0\.2\d+ mrad over 6\.\.12 s, 3\.\dx smaller than the DOB estimate alone "
                     r"\(`estimate`, (1|1\.0\d*|0\.9\d*) mrad\) and 6\dx smaller than no compensation "
                     r"\(`none`, 1[67]\.\d mrad\)", first), first
    assert "one sample (Ts = 10 ms) late" in first and "removes that delay" in first
    assert re.search(r"`linear` reached the torque limit ±30 N m in \d+% of the window's samples "
                     r"and chatters \(torque chatter 2", first), first


def test_report_defines_every_metric_and_cites_the_paper(paper_out):
    _, out, _ = paper_out
    text = (out / "report.md").read_text()
    assert "Bando and Y. Hori" in text and "reconstructed attractor" in text
    defs = text.split("## Definitions", 1)[1].split("## ", 1)[0]
    for key in ("theta1_rms_error", "theta1_max_error", "prediction_nrmse_true",
                "prediction_nrmse_estimate", "theta2_irregularity", "theta2_revolutions",
                "torque_chatter", "saturated", "diverged", "wall_time_s"):
        assert f"`{key}`" in defs, key
    d = metric_definitions()
    assert set(d) == set(METRIC_KEYS) - {"samples"}
    assert "RMS of the first difference of tau1" in d["torque_chatter"]
    assert ":func:" not in " ".join(d.values())


def test_every_figure_has_a_caption_with_units(paper_out):
    _, out, doc = paper_out
    text = (out / "report.md").read_text()
    for stem in FIGURE_STEMS:
        assert f"![{stem}]({stem}.png)" in text, stem
        i = text.index(f"![{stem}]({stem}.png)")
        caption = text[i:].split("\n\n", 2)[1]
        assert caption.startswith("*Figure "), caption
        assert re.search(r"\b(mrad|rad|N m|s)\b", caption), caption
        assert (out / f"{stem}.png").read_bytes()[:8] == PNG
        assert f"{stem}.png" in doc["files"]


def test_report_html_is_self_contained(paper_out):
    """Every <img> of report.html is a data: URI that decodes to a PNG; nothing external."""
    _, out, _ = paper_out
    html = (out / "report.html").read_text()
    n, problems = html_image_problems(html)
    assert n == len(FIGURE_STEMS) and problems == []
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert len(srcs) == n
    for src in srcs:
        head, data = src.split(",", 1)
        assert head == "data:image/png;base64"
        assert base64.b64decode(data, validate=True)[:8] == PNG
    assert "<link" not in html and "<script" not in html and "http" not in html.split("<body>")[0]
    # the checker itself catches what the test guards against
    assert html_image_problems('<img src="tracking_error.png">')[1]
    assert html_image_problems('<img src="data:image/png;base64,AAAA">')[1]
    assert html_image_problems('<img src="https://example.org/x.png">')[1]


def test_attractor_of_each_variant_uses_its_own_sample_time(tmp_path):
    """ts-sweep's Ts = 1 ms variant embeds at lag 80 (tau = 0.08 s), not the base's 8."""
    sc = load_scenario("ts-sweep", ["scenario.t_end=4.0", "scenario.metrics_from=2.0"])
    recs, ms = {}, {}
    for label, Ts in (("Ts=1ms", 0.001), ("Ts=10ms", 0.01)):
        for mode in sc.modes:
            recs[f"{label}/{mode}"] = record(Ts, 4.0, 1e-3)
    sc = load_scenario("ts-sweep", ["scenario.t_end=4.0", "scenario.metrics_from=2.0"])
    recs = {k: v for k, v in recs.items()}
    ms = {k: metrics_of(v, sc) for k, v in recs.items()}
    params = run_settings(sc)
    assert params["Ts=1ms/attractor"].Ts == 0.001 and params["Ts=10ms/attractor"].Ts == 0.01
    report.write_outputs(tmp_path, sc, recs, ms, {}, engine="reference", timings={})
    text = (tmp_path / "report.md").read_text()
    assert "[d(k), d(k-80), d(k-160)] at this run's Ts = 1 ms" in text
    assert "[d(k), d(k-8), d(k-16)] at this run's Ts = 10 ms" in text
    assert (tmp_path / "attractor_Ts1ms.png").is_file() and (tmp_path / "attractor_Ts10ms.png").is_file()
    assert "### Variant `Ts=1ms`" in text


def test_each_variant_attractor_figure_records_and_uses_its_own_lag(tmp_path):
    """metrics.json's ``figures`` says which lag each variant's attractor was drawn with; it is
    that variant's own round(tau / Ts) from the scenario file's tables (80 at Ts = 1 ms, 8 at
    10 ms), and it is the lag the plot job embeds with."""
    sc = load_scenario("ts-sweep", ["scenario.t_end=4.0", "scenario.metrics_from=2.0"])
    tau = sc.controller["tau"]
    want = {v.label: round(tau / v.controller["Ts"]) for v in sc.variants}
    assert want["Ts=1ms"] == 80 and want["Ts=10ms"] == 8
    recs = {s.key: record(s.Ts, 4.0, 1e-3) for s in sc.runs()}
    ms = {k: metrics_of(v, sc) for k, v in recs.items()}
    doc = report.write_outputs(tmp_path, sc, recs, ms, {}, engine="reference", timings={})
    drawn = {f["variant"]: f for f in doc["figures"] if f["figure"] == "attractor"}
    assert set(drawn) == set(want)
    for label, lag in want.items():
        f = drawn[label]
        assert f["lag"] == lag and f["run"] == f"{label}/attractor", f
        assert f["Ts"] == next(v.controller["Ts"] for v in sc.variants if v.label == label)
        assert (tmp_path / f["file"]).is_file()
    on_disk = json.loads((tmp_path / "metrics.json").read_text())["figures"]
    assert [f["lag"] for f in on_disk if f["figure"] == "attractor"] == \
        [drawn[v.label]["lag"] for v in sc.variants]
    specs = run_specs(sc)
    for v in sc.variants:
        group = {k: r for k, r in recs.items() if k.startswith(v.label + "/")}
        jobs = _figure_jobs(tmp_path, v.label, group, ms, specs, (2.0, 4.0))
        (fn, args, _), = [job for stem, job, _, _ in jobs if stem == "attractor"]
        assert fn is plots.plot_attractor and args[1] == want[v.label]


def _capture(monkeypatch):
    figs = []

    def keep(fig, path):
        figs.append(fig)
        fig.savefig(path, dpi=40)
        return path
    monkeypatch.setattr(plots, "_save", keep)
    return figs


def test_figures_have_units_shared_scales_and_the_torque_limit(monkeypatch, tmp_path):
    figs = _capture(monkeypatch)
    recs = {"estimate": record(0.01, 8, 1e-3), "attractor": record(0.01, 8, 0.3e-3),
            "linear": record(0.01, 8, 0.02, chatter=40.0)}
    plots.plot_tracking_error(recs, tmp_path / "e.png", window=(4.0, 8.0), period=1 / 0.7)
    plots.plot_torque(recs, tmp_path / "t.png", window=(4.0, 6.0),
                      tau_max={k: 30.0 for k in recs})
    plots.plot_angles(recs, tmp_path / "a.png")
    err, torque, angles = figs
    axes = err.axes
    assert all(a.get_yscale() == "log" for a in axes)
    assert len({a.get_ylim() for a in axes}) == 1                 # one scale for every mode
    assert all("mrad" in a.get_ylabel() for a in axes)
    lo, hi = axes[0].get_ylim()
    assert lo < 0.3 * 0.5 and hi > 20                             # 0.3 and 20 mrad both visible
    for a in torque.axes:
        ys = sorted(round(ln.get_ydata()[0], 6) for ln in a.get_lines()
                    if ln.get_linestyle() == "--")
        assert ys == [-30.0, 30.0] and "N m" in a.get_ylabel()   # the limit drawn on each row
    assert len({a.get_ylim() for a in torque.axes}) == 1
    labels = [a.get_ylabel() for a in angles.axes]
    assert all("(rad)" in lb for lb in labels)
    assert any("theta2 (rad)" in lb for lb in labels)


def test_a_diverged_run_is_reported_with_its_message(tmp_path):
    """Every mode stopped before metrics_from: the report is written, with the FMU's message;
    no figure raises (today: 'Data cannot be log-scaled')."""
    sc = load_scenario("paper", ["scenario.t_end=3.0", "scenario.metrics_from=1.0",
                                 'scenario.modes=["none", "estimate"]'])
    recs = {"none": record(0.01, 3, 0.01, stop=0.02), "estimate": record(0.01, 3, 0.01, stop=0.0)}
    recs["none"]["theta1"][-1] = np.nan
    msg = "plant fmi2DoStep at t = 0.03 s: state out of bounds"
    errs = {"none": msg, "estimate": "controller: fmi2Error"}
    ms = {k: metrics_of(v, sc, error=errs[k]) for k, v in recs.items()}
    doc = report.write_outputs(tmp_path, sc, recs, ms, errs, engine="reference", timings={})
    text = (tmp_path / "report.md").read_text()
    first = text.splitlines()[2]
    assert first.startswith("No run finished its metrics window (1..3 s)") and msg in first
    assert "## Errors" in text and msg in text
    assert html_image_problems((tmp_path / "report.html").read_text())[1] == []
    assert json.loads((tmp_path / "metrics.json").read_text())["modes"]["none"]["diverged"]
    assert doc["summary"] == first


def _boom(*a, **k):   # module level: the figure jobs are pickled to forked workers
    raise ValueError("Data cannot be log-scaled")


def test_a_figure_that_fails_is_named_not_fatal(tmp_path, monkeypatch):
    monkeypatch.setattr(plots, "plot_metric_bars", _boom)
    sc = load_scenario("paper", ["scenario.t_end=4.0", "scenario.metrics_from=2.0",
                                 'scenario.modes=["estimate"]'])
    recs = {"estimate": record(0.01, 4, 1e-3)}
    report.write_outputs(tmp_path, sc, recs, {"estimate": metrics_of(recs["estimate"], sc)}, {},
                         engine="reference", timings={})
    text = (tmp_path / "report.md").read_text()
    assert "`metrics.png` could not be drawn: ValueError: Data cannot be log-scaled" in text
    assert not (tmp_path / "metrics.png").exists()


def test_jacobi_master_is_a_caveat(tmp_path):
    sc = load_scenario("paper", ["scenario.t_end=4.0", "scenario.metrics_from=2.0",
                                 "scenario.master=jacobi", "scenario.comm_divisor=10",
                                 'scenario.modes=["estimate", "attractor"]'])
    recs = {"estimate": record(0.01, 4, 1e-3), "attractor": record(0.01, 4, 3e-4)}
    ms = {k: metrics_of(v, sc) for k, v in recs.items()}
    doc = report.write_outputs(tmp_path, sc, recs, ms, {}, engine="fmpy-ssp", timings={})
    assert "the master was Jacobi" in doc["summary"] and "Ts/10 = 1 ms" in doc["summary"]
    assert "gauss-seidel" not in doc["summary"]


def test_reusing_an_output_folder_removes_only_the_last_runs_files(tmp_path):
    sc = load_scenario("paper", ["scenario.t_end=4.0", "scenario.metrics_from=2.0",
                                 'scenario.modes=["estimate", "attractor"]'])
    recs = {"estimate": record(0.01, 4, 1e-3), "attractor": record(0.01, 4, 3e-4)}
    ms = {k: metrics_of(v, sc) for k, v in recs.items()}
    report.write_outputs(tmp_path, sc, recs, ms, {}, engine="reference", timings={})
    (tmp_path / "my_notes.txt").write_text("mine")
    assert (tmp_path / "attractor.csv").is_file() and (tmp_path / "attractor.png").is_file()
    sc1 = load_scenario("paper", ["scenario.t_end=4.0", "scenario.metrics_from=2.0",
                                  'scenario.modes=["estimate"]'])
    report.write_outputs(tmp_path, sc1, {"estimate": recs["estimate"]}, {"estimate": ms["estimate"]},
                         {}, engine="reference", timings={})
    assert not (tmp_path / "attractor.csv").exists() and not (tmp_path / "attractor.png").exists()
    assert (tmp_path / "estimate.csv").is_file() and (tmp_path / "my_notes.txt").read_text() == "mine"
    files = json.loads((tmp_path / "metrics.json").read_text())["files"]
    assert sorted(files) == sorted(p.name for p in tmp_path.iterdir() if p.name != "my_notes.txt")


def test_a_folder_of_an_older_version_is_cleared_of_its_run_files(tmp_path):
    """A metrics.json without "files" (written before this version): its runs' CSVs and the
    figure names a run writes go; other files stay."""
    (tmp_path / "metrics.json").write_text(json.dumps({"modes": {"linear": {}, "none": {}}}))
    for name in ("linear.csv", "none.csv", "angles.png", "report.md", "keep.csv"):
        (tmp_path / name).write_text("old")
    gone = {p.name for p in previous_outputs(tmp_path)}
    assert gone == {"linear.csv", "none.csv", "angles.png", "report.md", "metrics.json"}


# -- sweeps -------------------------------------------------------------------------------------
def test_band_heat_maps_share_one_colour_scale_in_mrad(monkeypatch, tmp_path):
    pd = pytest.importorskip("pandas")
    from harness.sweep import report as sweep_plots
    from harness.sweep import load_spec
    figs = []

    def keep(fig, path, tight=True):
        figs.append(fig)
        fig.savefig(path, dpi=40)
        return path.name
    monkeypatch.setattr(sweep_plots, "_save", keep)
    spec_path = tmp_path / "s.toml"
    spec_path.write_text('[sweep]\nbase = "paper"\nmodes = ["estimate", "linear", "attractor"]\n'
                         'engine = "reference"\nt_end = 6.0\nmetrics_from = 3.0\n[grid]\n'
                         '"controller.dob_cutoff" = [50.0, 100.0]\n"controller.Ts" = [0.005, 0.01]\n')
    spec = load_spec(spec_path)
    rows = []
    errs = {"estimate": 1e-3, "linear": 20e-3, "attractor": 0.3e-3}
    for i, (g, ts) in enumerate([(50.0, 0.005), (100.0, 0.005), (50.0, 0.01), (100.0, 0.01)]):
        for mode, e in errs.items():
            rows.append({"point": i, "mode": mode, "status": "ok", "error": "",
                         "controller.dob_cutoff": g, "controller.Ts": ts,
                         "theta1_rms_error": e * (1 + i)})
    df = pd.DataFrame(rows)
    sweep_plots.write_plots_and_report(spec, df, tmp_path,
                                       {"rows": 12, "new": 12, "skipped": 0, "elapsed": 1.0, "rate": 1.0})
    heat, ratio = figs
    images = [a.images[0] for a in heat.axes if a.images]
    assert len(images) == 3
    assert len({(im.norm.vmin, im.norm.vmax) for im in images}) == 1    # one scale for all panels
    assert images[0].norm.vmin == pytest.approx(0.3) and images[0].norm.vmax == pytest.approx(80.0)
    bars = [a for a in heat.axes if not a.images]
    assert len(bars) == 1 and "mrad" in bars[0].get_ylabel()
    cells = [t.get_text() for t in heat.axes[0].texts]
    assert "1" in cells and "4" in cells                               # cells in mrad too
    assert "controller.Ts (s)" in heat.axes[0].get_ylabel()
    rim = ratio.axes[0].images[0]
    assert math.isclose(math.sqrt(rim.norm.vmin * rim.norm.vmax), 1.0)  # centred on a tie
    assert "ratio" in ratio.axes[1].get_ylabel()
    assert "0.30" in [t.get_text() for t in ratio.axes[0].texts]


def test_a_near_tie_is_called_a_tie_not_1x(tmp_path):
    sc = load_scenario("paper", ["scenario.t_end=4.0", "scenario.metrics_from=2.0",
                                 'scenario.modes=["estimate", "attractor"]'])
    recs = {"estimate": record(0.01, 4, 1.00e-3), "attractor": record(0.01, 4, 0.99e-3)}
    ms = {k: metrics_of(v, sc) for k, v in recs.items()}
    doc = report.write_outputs(tmp_path, sc, recs, ms, {}, engine="reference", timings={})
    assert "about the same as the DOB estimate alone (`estimate`" in doc["summary"]
    assert "1x" not in doc["summary"] and "removes that delay" not in doc["summary"]
    assert "makes no real difference" in doc["summary"]
