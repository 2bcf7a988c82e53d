"""The plant FMU against a hostile C host (tests/support/plant_hostile_host.c, compiled with the FMU's own
sources): other instances' and freed FMU-state handles, a double free, states left at fmi2FreeInstance,
crafted state blobs, steps at large t, Model Exchange derivatives that overflow, and a state moved between
the ME and CS instances, two threads on one instance's states. Each scenario checks every answer in C (fmi2Error with a message naming the
problem; the instance usable afterwards) and prints PASS; the same program under AddressSanitizer and
UBSan (with LeakSanitizer: states left at fmi2FreeInstance are freed with it) must be clean.

Before the state handles were checked, the same program corrupted the heap (foreign_handles, double_free:
glibc aborts), accepted crafted blobs, skipped steps at t = 1e7 s and returned infinite derivatives with
fmi2OK (issue 23, findings 1, 4, 8, 9, 16). two_threads guards what the plant survived before (finding 12).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from plant_model.build import write_sources

pytestmark = pytest.mark.fmu

HOST = Path(__file__).resolve().parents[1] / "support" / "plant_hostile_host.c"
SCENARIOS = ("foreign_handles", "double_free", "teardown", "me_derivatives", "crafted_blobs", "me_cs_move",
             "large_time", "two_threads")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")


def _compile(tmp: Path, name: str, *flags: str) -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    sources = tmp / "sources"
    if not sources.is_dir():
        write_sources(sources)  # the FMU's sources/, as attractor-dob build writes them
    exe = tmp / name
    r = subprocess.run(["gcc", "-std=c99", "-g", "-D_DEFAULT_SOURCE", "-Wall", "-Wextra", *flags, f"-I{sources}",
                        str(HOST), "-o", str(exe), "-lm", "-lpthread"], capture_output=True, text=True)
    if r.returncode != 0 and "-fsanitize" in " ".join(flags) and "sanitize" in r.stderr:
        pytest.skip(f"gcc cannot build with the sanitizers here: {r.stderr[-300:]}")
    assert r.returncode == 0, r.stderr
    return exe


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    return _compile(tmp_path_factory.mktemp("hostile"), "host", "-O2")


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_plant_refuses_what_a_hostile_host_does(host, scenario):
    run = subprocess.run([str(host), scenario], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stdout.strip().endswith(f"PASS {scenario}"), \
        f"exit {run.returncode}\n{run.stdout}{run.stderr[-2000:]}"
    assert "FAIL" not in run.stdout


def test_the_hostile_scenarios_are_clean_under_asan_and_ubsan(tmp_path):
    exe = _compile(tmp_path, "host_asan", "-O1", *SANITIZE)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0", UBSAN_OPTIONS="print_stacktrace=1")
    run = subprocess.run([str(exe), "all"], capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, f"exit {run.returncode}\n{run.stdout}{run.stderr[-4000:]}"
    assert [line.split()[-1] for line in run.stdout.splitlines() if line.startswith("PASS")] == list(SCENARIOS)
    assert "ERROR: AddressSanitizer" not in run.stderr and "runtime error" not in run.stderr
