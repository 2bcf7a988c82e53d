"""`attractor-dob run`: an engine option the engine cannot honour is refused before any work; the SSP engines
default to what they are (Jacobi at the SSP's step)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True,
                          cwd=str(REPO), timeout=timeout)


@pytest.mark.parametrize("engine,master,needle", [
    ("reference", "jacobi", "engine 'reference' cannot run master = 'jacobi'"),
    ("fmpy-ssp", "gauss-seidel", "engine 'fmpy-ssp' cannot run master = 'gauss-seidel'"),
    ("libcosim", "gauss-seidel", "engine 'libcosim' cannot run master = 'gauss-seidel'"),
])
def test_an_option_the_engine_cannot_honour_exits_2_before_any_work(tmp_path, engine, master, needle):
    out = tmp_path / "out"
    r = cli("run", "paper", "--out", str(out), "--engine", engine, "--master", master, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert needle in r.stderr and r.stderr.count("\n") <= 2, r.stderr
    assert not out.exists()


def test_reference_engine_refuses_a_comm_divisor_it_ignores(tmp_path):
    r = cli("run", "paper", "--out", str(tmp_path / "o"), "--engine", "reference",
            "--set", "scenario.comm_divisor=10", timeout=60)
    assert r.returncode == 2 and "comm_divisor = 10" in r.stderr, r.stderr
