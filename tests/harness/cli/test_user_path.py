"""The user's path through the command line: no traceback and no silent surprise.

Each test is one finding of the review "a report that tells the story, and no traceback or
silent surprise on the way" (it failed before the fix): a diverged run, a bad --out, missing or
corrupt FMUs, an explicit engine that fell back, settings the scenario overrides, --workers 0
and --max-points, a re-used output folder, embed's recommendation and length rule, the default
metrics window, the sweep spec documentation, the packaging metadata and main.sh's timings.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
SHORT = ("--engine", "reference", "--set", "scenario.t_end=3.0", "--set", "scenario.metrics_from=1.5")


def cli(*args, timeout=300, env=None):
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True,
                          text=True, cwd=str(REPO), timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


def one_line_error(r) -> str:
    """The run failed with exit 2 and one line on stderr, no traceback."""
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    return r.stderr


# -- 1. a run whose modes all diverge ---------------------------------------------------------
def test_strict_fails_on_a_diverged_run(tmp_path):
    args = ("run", "paper", "--out", str(tmp_path / "o"), "--engine", "reference", "--modes", "none",
            "--set", "scenario.t_end=3.0", "--set", "scenario.metrics_from=1.0",
            "--set", "controller.kp1=1e9", "--set", "controller.kd1=0.0", "--set", "controller.tau_max1=1e9")
    plain = cli(*args)
    assert plain.returncode == 0 and "DIVERGED" in plain.stdout, plain.stdout + plain.stderr
    strict = cli(*args, "--strict")
    assert strict.returncode == 1, strict.stdout + strict.stderr


def test_a_diverged_run_writes_its_report_with_the_message(tmp_path):
    out = tmp_path / "o"
    r = cli("run", "paper", "--out", str(out), "--engine", "reference", "--modes", "none",
            "--set", "scenario.t_end=3.0", "--set", "scenario.metrics_from=1.0",
            "--set", "controller.kp1=1e9", "--set", "controller.kd1=0.0",
            "--set", "controller.tau_max1=1e9")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    msg = json.loads((out / "metrics.json").read_text())["errors"]["none"]
    assert msg and msg in r.stdout                          # the FMU's message, said at once
    report = (out / "report.md").read_text()
    assert report.splitlines()[2].startswith("No run finished its metrics window")
    assert msg in report.splitlines()[2]
    assert (out / "report.html").is_file() and (out / "none.csv").is_file()


# -- 2. --out, missing or corrupt FMUs: one line, exit 2, before any work ----------------------
def test_out_that_is_a_file_is_refused_before_any_work(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    t0 = time.perf_counter()
    err = one_line_error(cli("run", "paper", "--out", str(f), *SHORT))
    assert "is a file, not a folder" in err and time.perf_counter() - t0 < 60
    err = one_line_error(cli("embed", str(f), "--column", "d", "--out", str(f)))
    assert "is a file, not a folder" in err
    err = one_line_error(cli("run", "paper", "--out", str(f / "sub"), *SHORT))
    assert "is a file" in err
    assert f.read_text() == "x"


@pytest.mark.parametrize("engine", ["fmpy-ssp", "libcosim", "harness"])
def test_an_engine_without_fmus_is_refused_naming_the_build(tmp_path, engine):
    empty = tmp_path / "empty"
    empty.mkdir()
    err = one_line_error(cli("run", "paper", "--out", str(tmp_path / "o"), "--engine", engine,
                             "--dist", str(empty)))
    assert f"engine {engine}" in err and "attractor-dob build" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("engine", [None, "harness", "fmpy-ssp"])
def test_a_corrupt_fmu_is_refused_before_any_work(tmp_path, engine):
    dist = tmp_path / "dist"
    dist.mkdir()
    (dist / "AttractorDOB.fmu").write_bytes(b"PK\x03\x04 truncated")
    (dist / "DoublePendulum.fmu").write_bytes(b"not a zip file at all")
    args = ("run", "paper", "--out", str(tmp_path / "o"), "--dist", str(dist))
    err = one_line_error(cli(*args, *(("--engine", engine) if engine else ())))
    assert "is not a valid FMU" in err and "BadZipFile" in err and "attractor-dob build" in err
    assert not (tmp_path / "o").exists()


# -- 3. a --set the scenario's variants override ------------------------------------------------
def test_a_set_every_variant_overrides_is_refused(tmp_path):
    err = one_line_error(cli("run", "ts-sweep", "--out", str(tmp_path / "o"),
                             "--set", "controller.dob_cutoff=50"))
    assert "would change no run" in err and "every variant of ts-sweep" in err
    assert "Ts=1ms: 1000.0" in err
    assert not (tmp_path / "o").exists()


def test_a_set_some_runs_override_is_said_and_reported(tmp_path):
    out = tmp_path / "o"
    r = cli("run", "paper", "--out", str(out), *SHORT, "--modes", "estimate", "attractor_literal",
            "--set", "controller.N=12")
    assert r.returncode == 0, r.stderr
    assert "note: --set controller.N=12 does not apply where the scenario sets controller.N " \
           "itself (mode attractor_literal: 8)" in r.stderr
    assert "## Notes" in (out / "report.md").read_text()


# -- 4. an explicit engine is explicit; the default falls back and says so --------------------
def test_default_engine_falls_back_with_a_note_explicit_does_not(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = cli("run", "paper", "--out", str(tmp_path / "d"), "--dist", str(empty), "--modes", "estimate",
            "--set", "scenario.t_end=3.0", "--set", "scenario.metrics_from=1.5")
    assert r.returncode == 0, r.stderr
    assert "Using the reference engine" in r.stderr
    assert json.loads((tmp_path / "d" / "metrics.json").read_text())["engine"] == "reference"
    assert "Using the reference engine" in (tmp_path / "d" / "report.md").read_text()
    err = one_line_error(cli("run", "paper", "--out", str(tmp_path / "e"), "--dist", str(empty),
                             "--engine", "harness", "--modes", "estimate"))
    assert "attractor-dob build" in err and not (tmp_path / "e").exists()


# -- 5. --workers 0; --max-points limits ---------------------------------------------------------
SPEC = """
[sweep]
base = "paper"
modes = ["estimate", "attractor"]
engine = "reference"
t_end = 3.0
metrics_from = 1.5
[grid]
"controller.dob_cutoff" = [50.0, 100.0, 200.0]
"""


@pytest.mark.parametrize("option", ["--workers", "--max-points", "--batch"])
def test_sweep_refuses_zero_workers_points_batches(tmp_path, option):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    err = one_line_error(cli("sweep", str(spec), "--out", str(tmp_path / "o"), option, "0"))
    assert f"{option} 0: a whole number >= 1" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.dask
def test_max_points_limits_the_sweep_and_says_so(tmp_path):
    pytest.importorskip("distributed")
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    out = tmp_path / "o"
    r = cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--max-points", "4", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "limits this sweep to the first 2 points (4 runs)" in r.stderr
    assert r.stdout.startswith("4 rows")
    assert "Limited by --max-points 4" in (out / "report.md").read_text()
    r = cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--resume", timeout=600)
    assert r.returncode == 0 and "6 rows" in r.stdout and "2 new, 4 skipped" in r.stdout, r.stdout


def test_a_spec_beyond_the_default_guard_is_refused_naming_max_points(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.replace("[50.0, 100.0, 200.0]",
                                 "[" + ", ".join(f"{50.0 + i}" for i in range(2600)) + "]"))
    err = one_line_error(cli("sweep", str(spec), "--out", str(tmp_path / "o")))
    assert "5200 runs" in err and "--max-points 5200" in err


# -- 6. a re-used --out folder --------------------------------------------------------------------
def test_reused_out_folder_keeps_no_old_run_files(tmp_path):
    out = tmp_path / "o"
    assert cli("run", "paper", "--out", str(out), *SHORT, "--modes", "none", "estimate").returncode == 0
    (out / "mine.txt").write_text("keep")
    assert (out / "none.csv").is_file()
    r = cli("run", "paper", "--out", str(out), *SHORT, "--modes", "estimate")
    assert r.returncode == 0, r.stderr
    assert not (out / "none.csv").exists()
    assert (out / "estimate.csv").is_file() and (out / "mine.txt").read_text() == "keep"
    assert "none" not in (out / "report.md").read_text().split("## Metrics")[1].split("##")[0]


# -- 7. embed: a usable recommendation, progress, one length rule ----------------------------------
def _csv(path, n, Ts=0.01, period=0.5):
    t = np.arange(n) * Ts
    d = np.sin(2 * np.pi * t / period) + 0.3 * np.sin(4 * np.pi * t / period + 0.4)
    np.savetxt(path, np.column_stack([t, d]), delimiter=",", header="time,d_est1", comments="")
    return path


def test_embed_recommendation_is_a_scenario_and_the_printed_command_runs(tmp_path):
    from harness.scenario.scenarios import load_scenario
    csv_path = _csv(tmp_path / "run.csv", 1500)
    out = tmp_path / "embed"
    r = cli("embed", str(csv_path), "--column", "d_est1", "--out", str(out), "--max-dim", "4")
    assert r.returncode == 0, r.stderr
    assert "embed: 1500 samples of d_est1" in r.stderr and "embed: chose q = " in r.stderr
    sc = load_scenario(str(out / "recommendation.toml"))      # accepted as it is
    rec = json.loads((out / "recommendation.json").read_text())
    assert sc.controller["q"] == rec["choice"]["q"] and sc.controller["tau"] == rec["choice"]["tau"]
    assert sc.modes == ("estimate", "attractor")
    command = next(line for line in r.stdout.splitlines() if line.startswith("run it: "))[8:]
    assert command == f"attractor-dob run {out / 'recommendation.toml'} --out {out / 'run'}"
    run = cli(*command.split()[1:], "--engine", "reference", "--set", "scenario.t_end=4.0",
              "--set", "scenario.metrics_from=2.0")
    assert run.returncode == 0, run.stderr
    assert (out / "run" / "report.md").is_file()


def test_embed_length_rule_agrees_with_its_errors(tmp_path):
    from harness.embedding.io import min_samples
    need = min_samples()
    r = cli("embed", str(_csv(tmp_path / "short.csv", 16)), "--column", "d_est1",
            "--out", str(tmp_path / "e16"))
    err = one_line_error(r)
    assert f"at least {need} samples" in err and "max_lag" not in err
    err = one_line_error(cli("embed", str(_csv(tmp_path / "m1.csv", need - 1)), "--column",
                             "d_est1", "--out", str(tmp_path / "e1")))
    assert f"{need - 1} samples" in err and f"at least {need} samples" in err
    r = cli("embed", str(_csv(tmp_path / "m.csv", need, period=0.04)), "--column", "d_est1",
            "--out", str(tmp_path / "e2"))
    said = [int(n) for n in re.findall(r"at least (\d+) samples", r.stderr)]
    assert "max_lag" not in r.stderr and all(n > need for n in said), r.stderr
    assert r.returncode == 0 or said, r.stderr


# -- 8. the metrics window of a short run -------------------------------------------------------
def test_metrics_from_defaults_to_half_of_t_end_or_names_the_fix(tmp_path):
    from harness.scenario.scenarios import load_scenario
    f = tmp_path / "own.toml"
    f.write_text('[scenario]\nname = "own"\nt_end = 8.0\nmodes = ["estimate"]\n')
    assert load_scenario(str(f)).metrics_from == 4.0
    err = one_line_error(cli("run", "paper", "--out", str(tmp_path / "o"), "--engine", "reference",
                             "--set", "scenario.t_end=10"))
    assert "scenario.metrics_from = 30.0 must lie in [0, t_end = 10.0)" in err
    assert "--set scenario.metrics_from=5" in err


# -- 9. the sweep spec format is documented, and the documented spec parses ---------------------
def test_the_documented_sweep_spec_parses(tmp_path):
    from harness.sweep import expand, load_spec
    doc = (REPO / "docs" / "use" / "sweeps.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", doc, re.S)
    assert len(blocks) >= 3
    for b in blocks:
        tomllib.loads(b)
    spec = tmp_path / "my_sweep.toml"
    spec.write_text(blocks[0])
    tasks = expand(load_spec(spec))
    assert len(tasks) == 12 and {t.mode for t in tasks} == {"estimate", "attractor"}
    random = tmp_path / "r.toml"
    random.write_text('[sweep]\nbase = "paper"\nengine = "reference"\nmodes = ["estimate"]\n'
                      't_end = 4.0\nmetrics_from = 2.0\n' + blocks[2].replace("samples = 50", "samples = 3"))
    assert len(expand(load_spec(random))) == 3
    assert "docs/use/sweeps.md" in (REPO / "harness" / "cli" / "sweep.py").read_text()


# -- 10. a quiet set-up and the stage times of main.sh ---------------------------------------------
def test_packaging_metadata_gives_setuptools_nothing_to_warn_about():
    """Today's setuptools warns on a license table and on a data folder that is importable but
    not listed in packages (plant_model/c)."""
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert isinstance(meta["project"]["license"], str)
    build = meta["build-system"]["requires"]
    assert any(re.fullmatch(r"setuptools>=(\d+)", r) and int(r.split(">=")[1]) >= 77 for r in build)
    st = meta.get("tool", {}).get("setuptools")
    if st is None:  # the packages are declared by setup.py; what the wheel holds: tests/repo/test_install.py
        assert "packages=" in (REPO / "setup.py").read_text()
        return
    for pkg in st.get("package-data", {}):
        assert pkg in st["packages"], pkg
    dirs = {name: REPO / path for name, path in st["package-dir"].items()}
    for pkg in st["packages"]:
        top, *rest = pkg.split(".")
        folder = dirs[top].joinpath(*rest)
        for sub in folder.iterdir():
            if sub.is_dir() and sub.name.isidentifier() and any(
                    f.suffix in (".c", ".h") for f in sub.iterdir() if f.is_file()):
                assert f"{pkg}.{sub.name}" in st["packages"], sub   # data setuptools would install


def test_main_sh_says_how_long_each_stage_took(tmp_path):
    """main.sh with a stub set-up and a stub attractor-dob: one timing line per stage."""
    scripts = tmp_path / "harness" / "scripts"
    scripts.mkdir(parents=True)
    (scripts / "main.sh").write_text((REPO / "harness" / "scripts" / "main.sh").read_text())
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "attractor-dob").write_text("#!/bin/sh\necho \"stub $*\"\n")
    (bindir / "attractor-dob").chmod(0o755)
    (scripts / "env.sh").write_text(f'export PATH="{bindir}:$PATH"\ncd "{tmp_path}"\n')
    r = subprocess.run(["bash", str(scripts / "main.sh"), "out/x"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    for stage in ("set-up (.venv)", "build (dist/)", "run paper", "the whole job"):
        assert re.search(rf"main\.sh: {re.escape(stage)} took \d+\.\d s", r.stdout), (stage, r.stdout)
    assert "stub run paper --out out/x" in r.stdout


# -- an unexpected error is one line too --------------------------------------------------------
def test_an_unexpected_error_is_one_line(monkeypatch, capsys, tmp_path):
    import harness.cli
    import harness.pipeline

    def broken(*a, **k):
        raise RuntimeError("something\nnobody expected")
    monkeypatch.setattr(harness.pipeline, "run_scenario", broken)
    monkeypatch.delenv("ATTRACTOR_DOB_TRACEBACK", raising=False)
    rc = harness.cli.main(["run", "paper", "--out", str(tmp_path / "o"), *SHORT])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    line = [ln for ln in err.splitlines() if "unexpected error" in ln]
    assert line and "RuntimeError: something nobody expected" in line[0]
    assert "ATTRACTOR_DOB_TRACEBACK=1" in line[0]
