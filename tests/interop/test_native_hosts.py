"""AttractorDOB-native.fmu in the hosts the pythonfmu controller is tested in, against the pythonfmu controller in
the same host: the C host (tests/interop/c_host/host.c, under ``env -i``: nothing inherited), OSP libcosim's C
API (cosim_host.c), and the closed loop ``ClosedLoop.ssp`` with the native controller in ecos (CLI and Python
API), libcosim (libcosimpy) and fmpy's SSP runner. Each host must give the same numbers with either controller:
bit for bit (the ecos CLI: the same 6-decimal CSV), since both run the same kernel with the same configuration.
"""
from __future__ import annotations

import numpy as np
import pytest

from harness.engine.ssp import paper_parameters, write_ssp_for

from . import _external_hosts as xh
from ._pythons import CONTROLLER_OUT, CONTROLLER_START, host_args
from ._support import describe, parse_host_output, run_clean

pytestmark = [pytest.mark.interop, pytest.mark.fmu, pytest.mark.cosim]

T_END = 30.0
N, H = 600, 0.01


@pytest.fixture(scope="module")
def native(dist, tmp_path_factory):
    return describe(dist / "AttractorDOB-native.fmu", tmp_path_factory.mktemp("native_unzipped"))


@pytest.fixture(scope="module")
def python(dist, tmp_path_factory):
    return describe(dist / "AttractorDOB.fmu", tmp_path_factory.mktemp("python_unzipped"))


def test_c_host_from_an_empty_environment(c_host, native, python):
    """host.c with nothing in the environment (no PATH, no PYTHON*, no LD_*): the native FMU needs nothing; its
    trace equals the pythonfmu FMU's, two instances agree, and the state round trip replays exactly."""
    out = {}
    for kind, fmu in (("native", native), ("python", python)):
        r = run_clean([c_host, *host_args(fmu, N, H, CONTROLLER_START, CONTROLLER_OUT, "--trace", "--instances", "2",
                                          "--state-check")])
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr
        out[kind] = parse_host_output(r.stdout)
        assert out[kind]["state_check"] == 1
        assert out[kind]["trace"]["inst0"] == out[kind]["trace"]["inst1"]
    assert out["native"]["trace"] == out["python"]["trace"]
    assert any(abs(row[1]) > 0 for row in out["native"]["trace"]["inst0"])  # the torque moved


def test_libcosim_c_api(cosim_host, native, python):
    """libcosim's own loader (cosim_host.c, through libcosimc): the same final values with either controller."""
    finals = {}
    for kind, fmu in (("native", native), ("python", python)):
        sets = [a for k, v in CONTROLLER_START.items() for a in ("--set", f"{fmu.vr[k]}={v!r}")]
        r = run_clean([cosim_host, str(fmu.path), str(N), repr(H), *sets, "--get",
                       ",".join(str(fmu.vr[o]) for o in CONTROLLER_OUT)])
        assert r.returncode == 0 and "done" in r.stdout, r.stdout[-2000:] + r.stderr
        finals[kind] = [line for line in r.stdout.splitlines() if line.startswith("final")]
    assert finals["native"] == finals["python"] and finals["native"]


@pytest.fixture(scope="module")
def ssps(dist, tmp_path_factory):
    """The paper's closed loop (attractor) as an SSP at Ts / 10, once with each controller."""
    from harness.engine.select import native_dist

    d = tmp_path_factory.mktemp("native_ssps")
    c, p, _ = paper_parameters("attractor")
    step = 0.001
    return {kind: write_ssp_for(d / f"{kind}.ssp", folder, c, p, t_end=T_END, step=step, set_name="paper-attractor")
            for kind, folder in (("python", dist), ("native", native_dist(dist)))}


def _same(a: dict, b: dict, columns=("theta1", "theta2", "tau1", "d_est1", "d_fb1")):
    for col in columns:
        x, y = np.asarray(a[col]), np.asarray(b[col])
        assert x.shape == y.shape and len(x) > 1000, col
        assert np.array_equal(x, y), f"{col}: max difference {np.max(np.abs(x - y)):.3g}"


def test_libcosim_ssp(ssps):
    pytest.importorskip("libcosimpy")
    from harness.engine.ssp_runners import run_ssp_libcosim
    _same(run_ssp_libcosim(ssps["native"], T_END), run_ssp_libcosim(ssps["python"], T_END))


def test_fmpy_simulate_ssp(ssps):
    from harness.engine.ssp_runners import run_ssp_fmpy
    _same(run_ssp_fmpy(ssps["native"], T_END), run_ssp_fmpy(ssps["python"], T_END))


def test_ecos_cli(ssps, tmp_path):
    exe = xh.ecos_cli(tmp_path)
    a, b = (xh.run_ecos_cli(exe, ssps[k], T_END, tmp_path / k) for k in ("native", "python"))
    assert a["predictor"] == b["predictor"] == ["attractor"]
    _same(a["record"], b["record"])


def test_ecos_python_api(ssps, tmp_path):
    xh.import_ecospy()
    a, b = (xh.run_ecos_api(ssps[k], T_END, tmp_path / k) for k in ("native", "python"))
    _same(a["record"], b["record"])


def test_fmutool_check(dist):
    """fmu-manipulation-toolbox's checkers (FMI 2.0 schema + semantics): compliant, no warning."""
    import subprocess

    r = subprocess.run([str(xh.venv_tool("fmutool")), "-input", str(dist / "AttractorDOB-native.fmu"), "-check"],
                       capture_output=True, text=True, timeout=300)
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    assert "This FMU seems to be compliant with FMI-2.0." in log and "No semantic error" in log, log
    assert not [ln for ln in log.splitlines() if ln.startswith(("WARNING", "ERROR", "CRITICAL"))], log


def test_c_host_threaded_instances(c_host, native):
    """Four instances stepped concurrently, each in its own thread (host.c --threaded): each ends where one
    instance stepped alone ends."""
    alone = run_clean([c_host, *host_args(native, N, H, CONTROLLER_START, CONTROLLER_OUT)])
    threaded = run_clean([c_host, *host_args(native, N, H, CONTROLLER_START, CONTROLLER_OUT, "--instances", "4",
                                             "--threaded")])
    assert alone.returncode == 0 and threaded.returncode == 0, threaded.stdout[-2000:]
    one = parse_host_output(alone.stdout)["final"]["inst0"]
    finals = parse_host_output(threaded.stdout)["final"]
    assert len(finals) == 4 and all(v == one for v in finals.values())
