"""The loader FMU in a plain C host (dlopen + fmi2 calls), run with ``env -i``: no Python in the host."""
from __future__ import annotations

import math
import subprocess
import zipfile

import pytest

from ._support import FIXTURES, Fmu, build_controller_fmu, describe, fmpy_trace, parse_host_output, run_clean

pytestmark = pytest.mark.interop

ECHO_OUT = ["u", "gain", "y", "z", "root", "t_end"]


def _host_args(fmu: Fmu, n: int, h: float, start: dict, outputs: list[str], *extra: str) -> list[str]:
    args = [str(fmu.unzipped), fmu.ident, fmu.guid, str(n), repr(h)]
    for k, v in start.items():
        args += ["--set", f"{fmu.vr[k]}={v!r}"]
    args += ["--get", ",".join(str(fmu.vr[o]) for o in outputs), *extra]
    return args


def test_loader_binary_links_no_python(echo_fmu):
    so = echo_fmu.unzipped / "binaries" / "linux64" / f"{echo_fmu.ident}.so"
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True, text=True,
                               check=True).stdout
    assert "Py" not in undefined
    needed = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    assert "libpython" not in needed
    exported = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                              check=True).stdout.split()
    fmi2 = {s for s in exported if s.startswith("fmi2")}
    assert len(fmi2) == 34  # every FMI 2.0 common + Co-Simulation function
    assert {"fmi2GetFMUstate", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", "fmi2CancelStep",
            "fmi2GetDirectionalDerivative", "fmi2GetStringStatus"} <= fmi2


def test_pythonfmu_binary_alone_fails_in_c_host(c_host, echo_fmu):
    """The problem being solved: pythonfmu's own library cannot be dlopened by a C host."""
    r = run_clean([c_host, *_host_args(echo_fmu, 1, 0.1, {}, ["y"])[:1], f"{echo_fmu.ident}_pythonfmu",
                   echo_fmu.guid, "1", "0.1"])
    assert r.returncode == 4
    assert "undefined symbol" in r.stdout and "Py" in r.stdout


def test_c_host_1000_steps_equal_fmpy(c_host, echo_fmu):
    n, h, start = 1000, 0.001, {"u": 0.5, "gain": 3.0}
    r = run_clean([c_host, *_host_args(echo_fmu, n, h, start, ECHO_OUT, "--trace")])
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    assert out["done"]
    assert "types_platform default version 2.0" in r.stdout
    final = out["final"]["inst0"]
    assert final == [0.5, 3.0, 1.5, math.erf(0.5), math.sqrt(1000), 1.0]
    ref = fmpy_trace(echo_fmu, n, h, start, ECHO_OUT)
    assert out["trace"]["inst0"] == ref  # bit for bit, every step


def test_c_host_two_instances_and_state(c_host, echo_fmu):
    r = run_clean([c_host, *_host_args(echo_fmu, 40, 0.05, {"u": -1.25}, ECHO_OUT, "--instances", "3",
                                       "--state-check", "--logging")])
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    expected = [-1.25, 2.0, -2.5, math.erf(-1.25), math.sqrt(40), 2.0]
    assert [out["final"][f"inst{k}"] for k in range(3)] == [expected] * 3
    assert out["state_check"] == 1  # get/set and serialise/deserialise of FMU state through the loader
    started = [ln for ln in out["log"] if "started Python" in ln]
    assert len(started) == 3 and "recorded at build time" in started[0]


def test_c_host_threaded_instances(c_host, echo_fmu):
    """Instances stepped concurrently from worker threads (not the thread that started Python)."""
    r = run_clean([c_host, *_host_args(echo_fmu, 300, 0.01, {"u": 0.5}, ["y", "root", "t_end"], "--instances", "4",
                                       "--threaded")])
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    assert [out["final"][f"inst{k}"] for k in range(4)] == [[1.0, math.sqrt(300), 299 * 0.01 + 0.01]] * 4


@pytest.mark.parametrize("other", ["plain_pythonfmu", "loader"])
def test_c_host_beside_another_pythonfmu_fmu(c_host, echo_fmu, build_dir, plain_fmu, other):
    """A second pythonfmu FMU in the same C process: one built with the loader, or a plain pythonfmu FMU (which
    loads here only because the loader has already made libpython global)."""
    if other == "loader":
        path = build_controller_fmu(FIXTURES / "adob_interop_plain_slave.py", [], build_dir / "plain_loader")
    else:
        path = plain_fmu
    second = describe(path, build_dir / f"beside_{other}")
    also = f"{second.unzipped}:{second.ident}:{second.guid}:{second.vr['acc']}"
    r = run_clean([c_host, *_host_args(echo_fmu, 100, 0.01, {"u": 0.5}, ["y", "root"], "--instances", "2",
                                       "--also", also)])
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    assert out["final"]["inst0"] == out["final"]["inst1"] == [1.0, 10.0]
    acc = 0.0
    for _ in range(100):
        acc += 1.0 * 0.01
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("also ")]
    assert float(line.split()[2]) == acc


def test_c_host_ignores_foreign_python_variables(c_host, echo_fmu):
    """PYTHONHOME/PYTHONPATH of some other Python in the host's environment do not break the embedded one."""
    r = run_clean([c_host, *_host_args(echo_fmu, 4, 0.1, {"u": 1.0}, ["y", "root"])],
                  env={"PYTHONHOME": "/nonexistent/home", "PYTHONPATH": "/nonexistent/path"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert parse_host_output(r.stdout)["final"]["inst0"] == [2.0, 2.0]


def test_c_host_missing_python(c_host, echo_fmu):
    r = run_clean([c_host, *_host_args(echo_fmu, 3, 0.1, {}, ["y"])],
                  env={"ATTRACTOR_DOB_PYTHON": "/nonexistent/adob/bin/python"})
    assert r.returncode == 2, r.stdout + r.stderr  # instantiate returned NULL, host alive and exits normally
    assert "types_platform default version 2.0" in r.stdout  # works without Python
    assert "instantiate returned NULL" in r.stdout
    (msg,) = [ln for ln in r.stdout.splitlines() if ln.startswith("LOG")]
    assert "status=3" in msg  # fmi2Error
    assert "/nonexistent/adob/bin/python" in msg and "NOT FOUND" in msg
    assert "ATTRACTOR_DOB_PYTHON=" in msg  # says how to point it elsewhere


def test_c_host_bad_libpython_override(c_host, echo_fmu):
    r = run_clean([c_host, *_host_args(echo_fmu, 3, 0.1, {}, ["y"])],
                  env={"ATTRACTOR_DOB_LIBPYTHON": "/nonexistent/libpython3.11.so.1.0"})
    assert r.returncode == 2
    assert "/nonexistent/libpython3.11.so.1.0" in r.stdout and "from ATTRACTOR_DOB_LIBPYTHON" in r.stdout


def test_c_host_env_override_to_environment_dir(c_host, echo_fmu):
    """ATTRACTOR_DOB_PYTHON may name an environment directory; libpython is found from its pyvenv.cfg."""
    import sys
    from pathlib import Path

    r = run_clean([c_host, *_host_args(echo_fmu, 5, 0.1, {"u": 2.0}, ["y", "root"], "--logging")],
                  env={"ATTRACTOR_DOB_PYTHON": sys.prefix})
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    assert out["final"]["inst0"] == [4.0, math.sqrt(5)]
    assert "from ATTRACTOR_DOB_PYTHON" in r.stdout and str(Path(sys.prefix)) in r.stdout


def test_c_host_missing_module_is_reported(c_host, build_dir):
    path = build_controller_fmu(FIXTURES / "adob_interop_echo_slave.py", [], build_dir / "echo_badreq",
                                require=("numpy", "adob_no_such_module"))
    fmu = describe(path, build_dir / "echo_badreq_unzipped")
    r = run_clean([c_host, *_host_args(fmu, 3, 0.1, {}, ["y"])])
    assert r.returncode == 2, r.stdout + r.stderr
    assert "adob_no_such_module (ModuleNotFoundError" in r.stdout
    assert "ATTRACTOR_DOB_PYTHON" in r.stdout


def test_fmu_layout(echo_fmu):
    with zipfile.ZipFile(echo_fmu.path) as z:
        names = set(z.namelist())
        cfg = z.read("resources/attractor_dob_python.cfg").decode()
    assert f"binaries/linux64/{echo_fmu.ident}.so" in names
    assert f"binaries/linux64/{echo_fmu.ident}_pythonfmu.so" in names
    assert "resources/loader/attractor_dob_loader.c" in names
    import sys

    assert f"python_executable={sys.executable}" in cfg and "require=scipy" in cfg


# ---------------------------------------------------------------------------------------------------------------
# the project's controller (built from fmu_src/attractor_dob_fmu.py when present)


def _controller_io(fmu: Fmu):
    inputs = {k: v for k, v in {"theta1": 0.05, "theta2": -0.02, "omega1": 0.0, "omega2": 0.0}.items()
              if k in fmu.vr}
    outputs = [o for o in ["tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2", "ref1", "ref2"] if o in fmu.vr]
    return inputs, outputs


@pytest.mark.slow
def test_controller_in_c_host_equals_fmpy(c_host, controller_fmu):
    inputs, outputs = _controller_io(controller_fmu)
    assert "tau1" in outputs
    n, h = 1000, 0.001
    r = run_clean([c_host, *_host_args(controller_fmu, n, h, inputs, outputs, "--trace")], timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    trace = parse_host_output(r.stdout)["trace"]["inst0"]
    assert len(trace) == n and all(math.isfinite(x) for row in trace for x in row)
    assert trace == fmpy_trace(controller_fmu, n, h, inputs, outputs)
