"""The single-FMU reference results checked with ``attractor-dob check`` on what other hosts
give: the plain C host (tests/interop/c_host/host.c, raw float64 inputs, no Python) driving the
plant and the native controller from the reference folders' input files, and fmpy's own
``simulate_fmu`` reading the controller's input CSV with fmpy's CSV reader. The closed loop's
reference is checked on the ecos, libcosim, fmpy-SSP and container records in
test_external_hosts.py."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from harness.crosscheck import REFERENCE_DIR
from harness.crosscheck.check import check_result
from harness.crosscheck.models import model_named
from harness.crosscheck.table import read_table, write_table

from ._support import describe, parse_host_output, run_clean

pytestmark = [pytest.mark.interop, pytest.mark.fmu]


def _step_inputs(model, h: float) -> tuple[int, np.ndarray, list[str]]:
    """(steps, rows, names): the input file's value at the start of each step (the last row at
    or before it: a step written as two rows takes the value after it)."""
    table = read_table(REFERENCE_DIR / model.name / f"{model.name}_in.csv")
    n = int(round(model.stop_time / h))
    t = np.arange(n) * h
    idx = np.searchsorted(table.time, t + 1e-9 * h, side="right") - 1
    names = table.names
    return n, np.column_stack([table.columns[c][idx] for c in names]), names


def _reals(model) -> tuple[str, ...]:
    """The signals the C host reads (it reads Reals only; predictor_ready is a Boolean)."""
    return tuple(s for s in model.signals if s != "predictor_ready")


def _host_result(c_host, fmu, model, h, tmp_path):
    n, rows, names = _step_inputs(model, h)
    raw = tmp_path / "inputs.f8"
    raw.write_bytes(b"".join(struct.pack(f"<{len(names)}d", *r) for r in rows))
    vrs = ",".join(str(fmu.vr[s]) for s in _reals(model))
    r = run_clean([c_host, fmu.unzipped, fmu.ident, fmu.guid, n, repr(h), "--get", vrs, "--trace",
                   "--inputs", f"{','.join(str(fmu.vr[c]) for c in names)}={raw}"])
    out = parse_host_output(r.stdout)
    assert r.returncode == 0 and out["done"], r.stdout[-2000:] + r.stderr
    trace = np.array(next(iter(out["trace"].values())))
    return write_table(tmp_path / "result.csv", trace[:, 0],
                       {s: trace[:, 1 + j] for j, s in enumerate(_reals(model))})


@pytest.mark.parametrize("name, fmu_file", [("DoublePendulum", "DoublePendulum.fmu"),
                                            ("AttractorDOB", "AttractorDOB-native.fmu")])
def test_c_host_result_passes_the_check(c_host, dist, tmp_path, name, fmu_file):
    model = model_named(name)
    fmu = describe(dist / fmu_file, tmp_path / "unzipped")
    result = _host_result(c_host, fmu, model, model.step, tmp_path)
    # the host writes a row after each step, none at t = 0
    report = check_result(result, name, window=(model.step, model.stop_time), signals=_reals(model))
    assert report.passed, report.lines()
    # without the window: t = 0 is not covered
    assert not check_result(result, name, signals=_reals(model)).passed


def test_fmpy_result_of_the_python_controller_passes_and_a_late_one_fails(dist, tmp_path):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv
    model = model_named("AttractorDOB")
    inputs = read_csv(str(REFERENCE_DIR / model.name / f"{model.name}_in.csv"))
    out = simulate_fmu(str(dist / model.artefact), stop_time=model.stop_time, step_size=model.step,
                       output_interval=model.output_interval, input=inputs, output=list(model.signals))
    cols = {s: out[s].astype(float) for s in model.signals}
    assert check_result(write_table(tmp_path / "fmpy.csv", out["time"], cols), model.name).passed
    late = check_result(write_table(tmp_path / "late.csv", out["time"] + 2 * model.step, cols), model.name)
    assert not late.passed and {d.signal for d in late.deviations} >= {"tau1", "d_est1"}
