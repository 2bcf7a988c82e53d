"""``attractor-dob run --controller native``: the report of the native controller equals the pythonfmu one's."""
from __future__ import annotations

import json
import subprocess
import sys


def _run(dist, out, *extra):
    cmd = [sys.executable, "-m", "harness.cli", "run", "paper", "--modes", "attractor", "linear", "--set",
           "scenario.t_end=20", "--set", "scenario.metrics_from=10", "--dist", str(dist), "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def test_run_controller_native_equals_python(dist, tmp_path):
    a, b = _run(dist, tmp_path / "py"), _run(dist, tmp_path / "native", "--controller", "native")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ma, mb = (json.loads((tmp_path / d / "metrics.json").read_text())["modes"] for d in ("py", "native"))
    assert ma == mb
    assert "AttractorDOB-native.fmu" in (tmp_path / "native" / "report.md").read_text()


def test_run_controller_native_refused_on_reference_engine(dist, tmp_path):
    r = _run(dist, tmp_path / "ref", "--controller", "native", "--engine", "reference")
    assert r.returncode == 2 and "needs an FMU engine" in r.stderr
