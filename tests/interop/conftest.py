"""Fixtures for the interop tests: FMUs built with the native loader, the C hosts.

The C hosts run under ``env -i`` (nothing inherited: no PATH, no LD_PRELOAD, no LD_LIBRARY_PATH, no PYTHON*),
plus only the documented ``ATTRACTOR_DOB_PYTHON`` / ``ATTRACTOR_DOB_LIBPYTHON`` where a test says so.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ._support import (C_HOST_DIR, CONTROLLER_SCRIPT, FIXTURES, REPO, Fmu, build_controller_fmu, compile_c,
                       describe, need_gcc)


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("interop_build")


@pytest.fixture(scope="session")
def echo_fmu(build_dir) -> Fmu:
    need_gcc()
    path = build_controller_fmu(
        FIXTURES / "adob_interop_echo_slave.py", [], build_dir / "echo",
        builder_options={"canGetAndSetFMUstate": True, "canSerializeFMUstate": True},
    )
    return describe(path, build_dir / "echo_unzipped")


@pytest.fixture(scope="session")
def plain_fmu(build_dir) -> Path:
    """A plain pythonfmu FMU (pythonfmu's own binary, no loader)."""
    dest = build_dir / "plain"
    dest.mkdir()
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                    str(FIXTURES / "adob_interop_plain_slave.py"), "-d", str(dest)],
                   check=True, capture_output=True, cwd=dest)
    (fmu,) = dest.glob("*.fmu")
    return fmu


@pytest.fixture(scope="session")
def controller_fmu(build_dir) -> Fmu:
    """The project's controller FMU built with the loader (skipped until the slave script exists)."""
    if not CONTROLLER_SCRIPT.is_file():
        pytest.skip(f"{CONTROLLER_SCRIPT.relative_to(REPO)} not written yet")
    need_gcc()
    from harness.build import build_controller

    # the project's build step: patched modelDescription, error_status checked by the loader
    path = build_controller(build_dir / "controller")
    return describe(path, build_dir / "controller_unzipped")


@pytest.fixture(scope="session")
def c_host(build_dir) -> Path:
    return compile_c(C_HOST_DIR / "host.c", build_dir / "host", "-ldl", "-lpthread")


@pytest.fixture(scope="session")
def cosim_host(build_dir) -> Path:
    libcosimpy = pytest.importorskip("libcosimpy")
    libdir = Path(libcosimpy.__file__).parent / "libcosimc"
    if not (libdir / "libcosimc.so").is_file():
        pytest.skip("libcosimc.so not in the libcosimpy wheel")
    # rpath, so the host needs no LD_LIBRARY_PATH under env -i
    return compile_c(C_HOST_DIR / "cosim_host.c", build_dir / "cosim_host", f"-L{libdir}", "-l:libcosimc.so",
                    f"-Wl,-rpath,{libdir}")


