"""One controller FMU, every CPython 3.9-3.13 (shared builds): nothing of it depends on the Python that built it.

- the compiled kernel is one ``_ckernel.abi3.so`` (stable ABI of 3.9) that every version imports;
- a C host under ``env -i`` with ``ATTRACTOR_DOB_PYTHON`` naming the version's interpreter, or a venv of it with
  no packages at all, runs the FMU bit for bit as fmpy does in this process (the loader's one, version-independent
  initialisation), FMU states included;
- an older CPython (3.8) is refused at fmi2Instantiate with its version and the supported range, not started;
- a Python host (fmpy) in a venv of that version with only fmpy and numpy runs it the same, in its own
  interpreter, and logs that an ``ATTRACTOR_DOB_PYTHON`` of its environment is ignored.

The versions are found by tests/interop/_pythons.py (skipped with the reason when missing or not shared).
"""
from __future__ import annotations

import subprocess
import zipfile
import pytest

from ._pythons import (CONTROLLER_OUT, CONTROLLER_START, MINORS, bare_env, find_python, fmpy_env, fmu_spec,
                       host_args, run_fmpy)
from ._support import fmpy_trace, parse_host_output, run_clean

pytestmark = [pytest.mark.interop, pytest.mark.slow]

N, H = 600, 0.001
_KERNEL = "_ckernel.abi3.so"


@pytest.fixture(scope="module")
def reference(controller_fmu):
    """The experiment through fmpy in this process (the build's Python)."""
    return fmpy_trace(controller_fmu, N, H, CONTROLLER_START, CONTROLLER_OUT)


def _build_python_version(controller_fmu) -> str:
    cfg = (controller_fmu.unzipped / "resources" / "attractor_dob_python.cfg").read_text()
    (line,) = [ln for ln in cfg.splitlines() if ln.startswith("python_version=")]
    return line.split("=", 1)[1]


def test_fmu_has_one_kernel_for_every_version(controller_fmu):
    """Only the stable-ABI kernel, no extension built for one Python version, no byte-code of the build."""
    with zipfile.ZipFile(controller_fmu.path) as z:
        names = z.namelist()
    so = [n for n in names if n.endswith(".so") and n.startswith("resources/")]
    assert len(so) == 1 and so[0].endswith("/dobcore/" + _KERNEL), so
    assert not [n for n in names if "cpython-3" in n or n.endswith(".pyc") or "__pycache__" in n]
    # the loader links no Python and was compiled without Python's headers: no version recorded in it
    loader = (controller_fmu.unzipped / "binaries" / "linux64" / f"{controller_fmu.ident}.so").read_bytes()
    assert b"PyConfig_InitIsolatedConfig" not in loader and b"Py_SetProgramName" in loader


@pytest.mark.parametrize("minor", MINORS, ids=[f"3.{m}" for m in MINORS])
def test_kernel_imports_in_every_version(minor, controller_fmu):
    py = find_python(minor)
    (kernel,) = (controller_fmu.unzipped / "resources").glob(f"adob_*/dobcore/{_KERNEL}")
    src = ("import importlib.util, sys; spec = importlib.util.spec_from_file_location('_ckernel', sys.argv[1]); "
           "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m); "
           "print(m.N_INPUTS, m.N_OUTPUTS, m.Kernel.__name__, m.SampleError.__mro__[1].__name__)")
    r = subprocess.run([str(py.exe), "-I", "-c", src, str(kernel)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["6", "9", "Kernel", "ValueError"]


@pytest.mark.parametrize("kind", ["bare venv", "interpreter"])
@pytest.mark.parametrize("minor", MINORS, ids=[f"3.{m}" for m in MINORS])
def test_c_host_runs_on_every_version(minor, kind, c_host, controller_fmu, reference):
    """env -i, ATTRACTOR_DOB_PYTHON = the version's interpreter (or a venv of it without any package)."""
    py = find_python(minor)
    exe = bare_env(py) if kind == "bare venv" else py.exe
    r = run_clean([c_host, *host_args(controller_fmu, N, H, CONTROLLER_START, CONTROLLER_OUT, "--trace",
                                      "--state-check", "--logging")],
                  env={"ATTRACTOR_DOB_PYTHON": str(exe)}, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = parse_host_output(r.stdout)
    assert out["done"] and out["state_check"] == 1  # get/set and (de)serialise of the state, in that version
    assert out["trace"]["inst0"] == reference  # bit for bit
    (started,) = [ln for ln in out["log"] if "started Python" in ln]
    assert f"started Python {py.version}, executable {exe}" in started and "from ATTRACTOR_DOB_PYTHON" in started
    if kind == "bare venv":
        assert f"prefix {exe.parent.parent}" in started  # the venv's pyvenv.cfg was honoured
    if py.short != _build_python_version(controller_fmu):
        assert f"the FMU was built with Python {_build_python_version(controller_fmu)}" in started
    assert "not set" not in started  # every isolation flag exists in this version
    (code,) = [ln for ln in out["log"] if "Python code:" in ln]
    assert f"from {controller_fmu.unzipped}/resources/attractor_dob_fmu_" in code
    assert f"{controller_fmu.unzipped}/resources/adob_" in code and "/dobcore/fmu/exchange.py" in code
    assert not [ln for ln in r.stdout.splitlines() if "status=3" in ln or "status=4" in ln]


@pytest.mark.parametrize("kind", ["bare venv", "interpreter"])
def test_c_host_refuses_an_older_python_at_instantiate(kind, c_host, controller_fmu):
    """CPython 3.8 (older than the FMU's code and kernel support): fmi2Instantiate returns NULL with fmi2Error naming
    the version and the supported range, before that Python is initialised: on main it was started and the
    refusal (a failed bootstrap import) came from inside it."""
    py = find_python(8)
    exe = bare_env(py) if kind == "bare venv" else py.exe
    r = run_clean([c_host, *host_args(controller_fmu, 3, H, CONTROLLER_START, CONTROLLER_OUT, "--logging")],
                  env={"ATTRACTOR_DOB_PYTHON": str(exe)}, timeout=120)
    assert r.returncode == 2, r.stdout[-3000:] + r.stderr[-3000:]  # NULL, the host alive
    assert "instantiate returned NULL" in r.stdout
    (msg,) = [ln for ln in r.stdout.splitlines() if ln.startswith("LOG")]
    assert "status=3" in msg  # fmi2Error
    assert f"Python {py.version} (interpreter {exe}, from ATTRACTOR_DOB_PYTHON" in msg
    assert "is not supported: this FMU runs on CPython 3.9 or newer" in msg and "nothing was started" in msg
    assert "started Python" not in r.stdout and "bootstrap" not in r.stdout and "Traceback" not in r.stderr


def test_bare_venv_has_no_packages():
    """The 'no packages' environment really has none (its site-packages holds no package, not even pip)."""
    exe = bare_env(find_python(9))
    src = ("import json, os, site; print(json.dumps([n for p in site.getsitepackages() if os.path.isdir(p) "
           "for n in os.listdir(p) if not n.endswith('.pth') and n != '__pycache__']))")
    r = subprocess.run([str(exe), "-c", src], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


@pytest.mark.parametrize("minor", MINORS, ids=[f"3.{m}" for m in MINORS])
def test_python_host_runs_on_every_version(minor, controller_fmu, reference):
    """fmpy in a venv of the version with only fmpy + numpy; the host's own interpreter runs the FMU."""
    py = find_python(minor)
    exe = fmpy_env(py)
    spec = {"fmus": [fmu_spec(controller_fmu, "ctrl", CONTROLLER_START, CONTROLLER_OUT)], "n": N, "h": H,
            "logging": True, "trace": True}
    res = run_fmpy(exe, spec, env={"ATTRACTOR_DOB_PYTHON": "/nonexistent/adob/bin/python3"})
    assert res["python"] == py.version
    assert res["trace"]["ctrl"] == reference  # bit for bit
    msgs = [m for _, _, m in res["logs"]]
    (using,) = [m for m in msgs if "using the host process's Python" in m]
    assert f"Python {py.version}, executable {exe}" in using
    assert "ATTRACTOR_DOB_PYTHON=/nonexistent/adob/bin/python3 is ignored: this process already runs Python" in using
    assert not [s for _, s, _ in res["logs"] if s >= 3]  # no error
    # the host's own top-level names are untouched: the FMU imported only its private modules
    assert res["modules"] == {"dobcore": None, "pythonfmu": None, "attractor_dob_fmu": None}
    assert len(res["private"]) == 2  # adob_<tag> and attractor_dob_fmu_<tag>
    assert all(f.startswith(f"{controller_fmu.unzipped}/resources/") for f in res["private"].values())
