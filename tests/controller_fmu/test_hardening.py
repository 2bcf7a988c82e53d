"""The controller FMU as an untrusted-input component: one test per finding of the hardening review.

Each case runs in a subprocess of its own (tests/support/hardening_cases.py) through fmpy's low-level
API on the built dist/AttractorDOB.fmu, so that a crash or a hang is a failed test, not a dead test
run. A case prints one JSON line with what it saw; the assertions are here.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.fmu

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "tests" / "support" / "hardening_cases.py"
DIST = REPO / "dist"
ERROR, FATAL = 3, 4


def run_case(name: str, tmp_path: Path, timeout: float = 60.0) -> dict:
    fmu = DIST / "AttractorDOB.fmu"
    if not fmu.is_file():
        pytest.skip("dist/AttractorDOB.fmu not built (attractor-dob build)")
    try:
        res = subprocess.run([sys.executable, str(CASES), name, str(fmu), str(tmp_path)], capture_output=True,
                             text=True, timeout=timeout, cwd=str(tmp_path))
    except subprocess.TimeoutExpired:
        pytest.fail(f"case {name} hung (no result within {timeout} s)")
    assert res.returncode == 0, f"case {name} died with {res.returncode}:\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    assert lines, res.stdout + res.stderr
    return json.loads(lines[-1])


def test_1_a_pickle_state_blob_runs_no_code(tmp_path):
    r = run_case("pickle_blob", tmp_path)
    assert not r["marker_exists"], "the blob ran code in the host"
    assert r["status"] == ERROR and r["messages"], r
    assert r["usable"], r


def test_2_a_kernel_image_with_bad_indices_is_refused_not_a_crash(tmp_path):
    r = run_case("bad_kernel_image", tmp_path, timeout=120)
    assert r["cases"] >= 20
    assert r["refused"] >= r["cases"] // 2, r  # out-of-range counters and indices refused ...
    assert r["with_message"] == r["refused"], r  # ... each with a message
    assert r["accepted_bad"] == 0, r  # an accepted image runs with finite outputs (or refuses a step)
    assert r["usable"], r


def test_3_host_mistakes_are_errors_never_fatal_even_thousands(tmp_path):
    r = run_case("host_mistakes", tmp_path, timeout=180)
    assert r["statuses"] and set(r["statuses"].values()) == {ERROR}, r["statuses"]
    assert all(r["messages"].values()), r["messages"]
    assert r["repeated"] >= 5000 and r["repeated_fatal"] == 0
    assert r["usable"], r


def test_4_huge_or_non_finite_steps_return_at_once(tmp_path):
    r = run_case("hangs", tmp_path, timeout=30)
    assert r["statuses"] == {"1e308": ERROR, "nan": ERROR, "inf": ERROR}, r
    assert r["seconds"] < 5.0, r
    assert r["usable"], r


def test_5_nan_times_are_refused(tmp_path):
    r = run_case("nan_time", tmp_path)
    assert r["setup_nan"] == ERROR and r["dostep_nan_t"] == ERROR, r
    assert r["usable"], r


def test_6_values_that_would_overflow_are_refused_by_name(tmp_path):
    r = run_case("overflow", tmp_path)
    for name in ("omega1", "Jn1", "ref_freq1", "ref_amp1"):
        status, message = r["refused"][name]
        assert status == ERROR and name in message and "within" in message, (name, status, message)
    assert r["outputs_finite"], r
    assert r["usable"], r


def test_7_instantiate_with_bad_arguments_returns_null_and_says_why(tmp_path):
    r = run_case("instantiate", tmp_path)
    for case in ("missing_resources", "null_name", "empty_name", "wrong_guid", "model_exchange"):
        assert r[case]["null"], (case, r[case])
        assert r[case]["messages"], (case, r[case])
    assert r["null_callbacks"]["null"], r


def test_8_instantiate_free_cycles_do_not_leak(tmp_path):
    r = run_case("leak", tmp_path, timeout=300)
    # before: ~50 KB a cycle (a new slave class each time) -> ~100 MB for 2000 cycles
    assert r["growth_kib"] < 5 * 1024, r


def test_9_the_fmi_state_machine_is_enforced(tmp_path):
    r = run_case("state_machine", tmp_path)
    for call, status in r["statuses"].items():
        assert status == ERROR, (call, status)
    assert all(r["messages"].values()), r["messages"]
    assert r["error_logged_with_logging_off"], r
    assert r["usable"], r
