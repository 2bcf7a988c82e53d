"""Fuzz suite of the three FMUs (plant DoublePendulum.fmu, controllers AttractorDOB.fmu and
AttractorDOB-native.fmu) through fmpy's low-level API.

What is checked, for every case (see tests/fuzz/README.md and fuzz_host.Recorder / driver.usability):
no crash, no hang (per-call limit), never fmi2Fatal, fmi2Discard only where FMI 2.0 allows it, every refused
call (fmi2Error / fmi2Discard / fmi2Instantiate = NULL) logs at least one message -- also on instances created
with loggingOn = False --, no marker file from a crafted pickle, finite outputs after every fmi2OK doStep, and
afterwards fmi2Reset (or a new instance) + a clean run reproduces a fresh instance's outputs bit for bit.

The cases run in driver.py subprocesses (fuzz_runner), restarted after a crash or hang from the next case.
Default: 1500 cases per FMU (a third per kind), the same for both controllers. Longer: ATTRACTOR_DOB_FUZZ_CASES=100000
(cases per FMU). Other knobs:
ATTRACTOR_DOB_FUZZ_SEED, ATTRACTOR_DOB_FUZZ_JOBS, ATTRACTOR_DOB_FUZZ_CALL_LIMIT (s), ATTRACTOR_DOB_FUZZ_MAX_RESTARTS,
ATTRACTOR_DOB_FUZZ_FMU_DIR (use the FMUs in that folder, e.g. dist, instead of building them for the session),
ATTRACTOR_DOB_FUZZ_REPORT (write the JSON summary there instead of pytest's tmp folder, which pytest prunes; the
case records go beside it as <stem>_cases.jsonl).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import fuzz_runner  # noqa: E402

pytestmark = pytest.mark.fmu
pytest.importorskip("fmpy")

FMUS = ("plant", "controller", "native")


@pytest.fixture(scope="session")
def fuzz_result(request, tmp_path_factory):
    fmu_dir = os.environ.get("ATTRACTOR_DOB_FUZZ_FMU_DIR")
    if fmu_dir:
        folder = Path(fmu_dir).resolve()
    else:
        folder = request.getfixturevalue("dist")  # tests/conftest.py: both FMUs built by the build step
    files = {k: folder / v for k, v in fuzz_runner.FMU_FILES.items()}
    for k, f in files.items():
        if not f.is_file():
            pytest.fail(f"{f} does not exist (run `attractor-dob build`, or unset ATTRACTOR_DOB_FUZZ_FMU_DIR)")
    work = tmp_path_factory.mktemp("fuzz")
    settings = fuzz_runner.Settings.from_env(files, work)
    result = fuzz_runner.run_all(settings)
    summary = result.summary()
    report = Path(os.environ.get("ATTRACTOR_DOB_FUZZ_REPORT") or work / "fuzz_summary.json")
    cases_file = fuzz_runner.write_reports(result, report)
    text = result.table() + f"\nsummary: {report}\nevery case: {cases_file}"
    request.config._adob_fuzz_summary = text  # printed by conftest.pytest_terminal_summary
    print("\n" + text)
    return {(g["fmu"], g["kind"]): g for g in summary["groups"]}


@pytest.mark.parametrize("kind", fuzz_runner.KINDS)
@pytest.mark.parametrize("fmu", FMUS)
def test_fuzz(fuzz_result, fmu, kind):
    g = fuzz_result[(fmu, kind)]
    assert g["cases"] > 0 or g["group_failures"], f"{fmu} / {kind}: no case ran"
    problems = g["failing_cases"] or g["group_failures"] or g["not_run"]
    assert not problems, fuzz_runner.group_failure_message(g)
