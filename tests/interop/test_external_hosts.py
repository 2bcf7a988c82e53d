"""The FMUs in other vendors' tools: their checkers, and the closed loop ``ClosedLoop.ssp`` in
ecos (CLI and Python API), OSP libcosim (libcosimpy), fmpy's SSP runner and a container built
by fmucontainer and run in fmpy, against the harness's own Jacobi master.

Every host runs 120 s at the SSP's default communication step (Ts / 10 = 1 ms); metrics are
the harness's (:func:`harness.report.metrics.compute_metrics`, window from the paper scenario's
``metrics_from`` = 30 s) on the signals each host recorded. The figures each host gave are
printed (``HOSTS`` lines) whether the tests pass or not.

Not tested here: the FMU Compliance Checker and the Reference-FMUs' ``fmusim`` (neither is on
PyPI or in Debian), PyFMI (PyPI has only a 2018 source release, which does not build).
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness.engine.connections import COMPONENTS
from harness.engine.ssp import SSP_COMM_DIVISOR, SSP_NAME, paper_parameters, write_ssp_for

from . import _external_hosts as xh

pytestmark = [pytest.mark.interop, pytest.mark.fmu, pytest.mark.cosim]

T_END = 120.0
REL_TOL = 0.01           # hosts agree on the theta1 RMS error within 1 %
ATTRACTOR_MAX = 0.35e-3  # rad
MODES = ("attractor", "linear", "estimate", "none")

#: {host: {mode: {"rms": rad, "saturated": bool, "wall_s": s, ...}}}, filled as the tests run
FIGURES: dict[str, dict[str, dict]] = {}


def _metrics_from() -> float:
    from harness.scenario.scenarios import load_scenario
    return float(load_scenario("paper").metrics_from)


def _report(capsys, host: str, mode: str, m: dict, wall: float | None, extra: str = ""):
    FIGURES.setdefault(host, {})[mode] = {"rms": m["theta1_rms_error"], "saturated": m["saturated"],
                                          "diverged": m["diverged"], "wall_s": wall,
                                          "nrmse_true": m["prediction_nrmse_true"]}
    with capsys.disabled():
        w = f"{wall:6.1f} s" if wall is not None else "      -"
        print(f"\nHOSTS {host:<22} {mode:<10} theta1 RMS error {m['theta1_rms_error'] * 1e3:.5f} mrad  "
              f"NRMSE vs true d {m['prediction_nrmse_true']:.4f}  saturated {m['saturated']}  "
              f"wall {w} {extra}")


@pytest.fixture(scope="module")
def ssp(dist) -> Path:
    """dist/ClosedLoop.ssp; its default communication step is Ts / 10."""
    path = dist / SSP_NAME
    Ts = float(xh.controller_values(path)["Ts"])
    assert SSP_COMM_DIVISOR == 10 and xh.ssp_step(path) == pytest.approx(Ts / 10, rel=1e-12)
    return path


@pytest.fixture(scope="module")
def window() -> float:
    """The metrics window's start of the paper scenario (harness/scenario_files/paper.toml)."""
    return _metrics_from()


@pytest.fixture(scope="module")
def harness_jacobi(dist, tmp_path_factory):
    """``attractor-dob run paper --engine harness --master jacobi --set scenario.comm_divisor=10``
    over 120 s, every mode of :data:`MODES`: {mode: metrics}, and the attractor's record."""
    out = tmp_path_factory.mktemp("harness_jacobi")
    cmd = [sys.executable, "-m", "harness.cli", "run", "paper", "--out", str(out), "--dist", str(dist),
           "--engine", "harness", "--master", "jacobi", "--set", f"scenario.comm_divisor={SSP_COMM_DIVISOR}",
           "--set", f"scenario.t_end={T_END!r}", "--modes", *MODES, "--strict"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["master"]["ordering"] == "jacobi" and metrics["master"]["comm_divisor"] == SSP_COMM_DIVISOR
    import csv
    with open(out / "attractor.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    trace = {k: np.array([float(r[k]) for r in rows]) for k in ("time", "theta1", "tau1")}
    return {"modes": metrics["modes"], "trace": trace, "wall_s": wall,
            "run_s": metrics.get("wall_time_s", {})}


def _agree(host: str, got: dict, want: dict, mode: str):
    rel = abs(got["theta1_rms_error"] / want["theta1_rms_error"] - 1)
    assert rel <= REL_TOL, (host, mode, got["theta1_rms_error"], want["theta1_rms_error"], rel)


def _check_attractor(host: str, m: dict):
    assert not m["diverged"], host
    assert m["theta1_rms_error"] <= ATTRACTOR_MAX, (host, m["theta1_rms_error"])
    assert not m["saturated"] and m["saturation_fraction"] == 0.0, (host, m["saturation_fraction"])


def _trace_gap(record: dict, harness_jacobi) -> float:
    tr = harness_jacobi["trace"]
    n = min(len(record["theta1"]), len(tr["theta1"]))
    return float(np.max(np.abs(np.asarray(record["theta1"][:n]) - tr["theta1"][:n])))


# --- checkers -------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmu", [c.fmu for c in COMPONENTS])
def test_fmutool_check(dist, fmu, capsys):
    """fmu-manipulation-toolbox's checkers (FMI 2.0 schema + semantic checks): no error, no warning."""
    exe = xh.venv_tool("fmutool")
    r = subprocess.run([str(exe), "-input", str(dist / fmu), "-check"], capture_output=True, text=True,
                       timeout=300)
    log = r.stdout + r.stderr
    with capsys.disabled():
        print(f"\nHOSTS fmutool -check {fmu}: exit {r.returncode}; "
              + "; ".join(ln.split("|", 1)[-1].strip() for ln in log.splitlines() if "compliant" in ln
                          or "semantic" in ln.lower()))
    assert r.returncode == 0, log
    assert "This FMU seems to be compliant with FMI-2.0." in log, log
    assert "No semantic error against the FMI-2 standard." in log, log
    bad = [ln for ln in log.splitlines() if ln.startswith(("WARNING", "ERROR", "CRITICAL"))]
    assert not bad, bad


@pytest.mark.parametrize("fmu", [c.fmu for c in COMPONENTS])
def test_fmpy_validate(dist, fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(dist / fmu)) == []


# --- the closed loop in each host ---------------------------------------------------------------

def test_harness_jacobi_paper_ordering(harness_jacobi, capsys):
    """The reference figures: the harness's Jacobi master at Ts/10, and the paper's ordering there
    (attractor best, then the DOB alone, then no DOB; linear extrapolation does not chatter at
    this step but stays behind the attractor)."""
    m = harness_jacobi["modes"]
    for mode in MODES:
        _report(capsys, "harness jacobi", mode, m[mode], harness_jacobi["run_s"].get(mode))
    _check_attractor("harness", m["attractor"])
    rms = {k: m[k]["theta1_rms_error"] for k in MODES}
    assert rms["attractor"] < rms["linear"] and rms["attractor"] < rms["estimate"] < rms["none"], rms
    assert not m["estimate"]["saturated"]


def _check_reference(host: str, record: dict) -> None:
    """The host's record of ClosedLoop.ssp as it is passes ``attractor-dob check`` against the
    shipped ClosedLoop reference (harness/crosscheck/references)."""
    import tempfile

    from harness.crosscheck.check import check_result
    from harness.crosscheck.models import model_named
    from harness.crosscheck.table import write_table
    signals = model_named("ClosedLoop").signals
    with tempfile.TemporaryDirectory() as tmp:
        path = write_table(Path(tmp) / "result.csv", record["time"], {n: record[n] for n in signals})
        report = check_result(path, "ClosedLoop")
    assert report.passed, (host, report.lines())


def _check_host(capsys, host: str, record: dict, ssp: Path, window: float, harness_jacobi, wall: float,
                mode: str = "attractor", trace_tol: float | None = 1e-9) -> dict:
    """Metrics of ``record`` (printed), within 1 % of the harness's for ``mode``; the attractor
    run within its bound and unsaturated; theta1 within ``trace_tol`` of the harness's record."""
    m = xh.metrics_of(record, ssp, window, T_END)
    extra, gap = "", None
    if trace_tol is not None:
        gap = _trace_gap(record, harness_jacobi)
        extra = f"max|dtheta1| vs harness {gap:.1e} rad"
    _report(capsys, host, mode, m, wall, extra)
    if mode == "attractor":
        _check_attractor(host, m)
        _check_reference(host, record)
    _agree(host, m, harness_jacobi["modes"][mode], mode)
    if gap is not None:
        assert gap < trace_tol, (host, gap)
    return m


def test_ecos_cli(ssp, harness_jacobi, window, tmp_path, capsys):
    """``ecos simulate`` (a host that does not run Python: the controller's loader starts the
    Python recorded in the FMU), with the SSD's parameter set by name."""
    exe = xh.ecos_cli(tmp_path)
    r = xh.run_ecos_cli(exe, ssp, T_END, tmp_path / "run")
    assert r["predictor"] == ["attractor"], r["predictor"]
    _check_host(capsys, "ecos CLI", r["record"], ssp, window, harness_jacobi, r["wall_s"],
                trace_tol=2e-6)  # its CSV has 6 decimals


def test_ecos_python_api_modes(ssp, dist, harness_jacobi, window, tmp_path, capsys):
    """ecospy's Python API in this process: ClosedLoop.ssp as it is, and the same system with the
    controller's predictor switched (one SSP per mode, as ``run --engine libcosim`` writes them)."""
    xh.import_ecospy()
    rms = {}
    for mode in MODES:
        if mode == "attractor":
            path = ssp
        else:
            c, p, _ = paper_parameters(mode)
            path = write_ssp_for(tmp_path / f"{mode}.ssp", dist, c, p, t_end=T_END,
                                 step=xh.ssp_step(ssp), set_name=f"paper-{mode}")
        r = xh.run_ecos_api(path, T_END, tmp_path / mode)
        assert r["predictor"] == [mode], (mode, r["predictor"])
        m = _check_host(capsys, "ecos Python API", r["record"], path, window, harness_jacobi, r["wall_s"],
                        mode=mode, trace_tol=1e-9 if mode == "attractor" else None)
        rms[mode] = m["theta1_rms_error"]
    assert rms["attractor"] < rms["linear"] and rms["attractor"] < rms["estimate"] < rms["none"], rms


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def test_libcosim(ssp, harness_jacobi, window, capsys):
    """OSP libcosim through libcosimpy (``CosimExecution.from_ssp_file``, the SSP's step)."""
    pytest.importorskip("libcosimpy")
    from harness.engine.ssp_runners import run_ssp_libcosim
    rec, wall = _timed(run_ssp_libcosim, ssp, T_END)
    _check_host(capsys, "libcosim (libcosimpy)", rec, ssp, window, harness_jacobi, wall)


def test_fmpy_simulate_ssp(ssp, harness_jacobi, window, capsys):
    """fmpy's SSP runner (``fmpy.ssp.simulation.simulate_ssp``, the SSP's step)."""
    from harness.engine.ssp_runners import run_ssp_fmpy
    rec, wall = _timed(run_ssp_fmpy, ssp, T_END)
    _check_host(capsys, "fmpy simulate_ssp", rec, ssp, window, harness_jacobi, wall)


def test_fmucontainer_in_fmpy(ssp, harness_jacobi, window, tmp_path, capsys):
    """A container FMU made by ``fmucontainer`` from the two FMUs (the SSP's links, its parameter
    values as start values, its step inside, Jacobi order), checked by ``fmutool -check`` and
    run by fmpy's ``simulate_fmu``."""
    exe = xh.venv_tool("fmucontainer")
    built = xh.build_container(exe, ssp, tmp_path / "container")
    errors = [ln for ln in built["log"].splitlines() if ln.startswith(("ERROR", "CRITICAL"))]
    assert not errors, built["log"]
    check = subprocess.run([str(xh.venv_tool("fmutool")), "-input", str(built["fmu"]), "-check"],
                           capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    r = xh.run_container_fmpy(built["fmu"], ssp, T_END)
    _check_host(capsys, "fmucontainer in fmpy", r["record"], ssp, window, harness_jacobi, r["wall_s"])


def test_hosts_agree(harness_jacobi, capsys):
    """Every host that ran agrees with every other on the attractor's theta1 RMS error within 1 %."""
    att = {h: v["attractor"]["rms"] for h, v in FIGURES.items() if "attractor" in v}
    if len(att) < 2:
        pytest.skip("fewer than two hosts ran")
    with capsys.disabled():
        print("\nHOSTS summary, theta1 RMS error of mode attractor over "
              f"{_metrics_from():g}..{T_END:g} s (mrad): "
              + ", ".join(f"{h} {v * 1e3:.5f}" for h, v in att.items()))
    lo, hi = min(att.values()), max(att.values())
    assert hi / lo - 1 <= REL_TOL, att
