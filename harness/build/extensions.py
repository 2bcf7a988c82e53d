"""Compile the project's two CPython extensions for a Python (gcc, the Python's headers).

- the controller's per-sample kernel (the binding ``fmu_src/dobcore/_ckernel.c``, which includes the
  plain-C algorithm ``adob_kernel.c`` and its generated configuration header ``adob_config.h``) into
  ``fmu_src/dobcore/_ckernel.abi3.so``, against the stable ABI (``Py_LIMITED_API`` of Python
  3.9): one binary that every CPython 3.9 and later imports, whichever Python built it. It is
  imported by :mod:`dobcore.kernel.compiled` in the harness's process and copied into the controller
  FMU with the rest of the core (:func:`compile_kernel`), so the FMU runs on any CPython 3.9+
  without a rebuild. A version-specific build of it left beside it (``_ckernel.cpython-3XY-*.so``,
  which that version would import first) is removed;
- the master's inner loop ``harness/engine/_cosim.c`` into ``harness/engine/_cosim<EXT_SUFFIX>``, used by
  :class:`harness.engine.master.CosimSession` (:func:`compile_master_loop`); it never leaves the
  harness's own Python, so it keeps the full API of that version.

``attractor-dob build`` calls both before it builds the FMUs; an extension is rebuilt only when
its source or the compiler flags changed (``build/<name>.sha1`` records their hash).

Flags: ``-O2 -ffp-contract=off`` (no fused multiply-add, so the scalar arithmetic rounds as in
the Python implementation). The kernel's binding layer (the Kernel type, its methods, the module
init) keeps to the limited API of 3.9: a heap type from ``PyType_Spec``, ``METH_VARARGS``, and
the float64 exchange buffer reached through ``array.array.buffer_info()`` (the FMU's buffer) or
ctypes (any other buffer) instead of ``Py_buffer``, which enters the limited API only in 3.11.
``-DPyBytes_AS_STRING=PyBytes_AsString``: the state image code uses that macro, which the limited
API does not have; the function is its checked equivalent.
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

from harness import resources
from harness.build.kernel_header import write_header

__all__ = ["KERNEL_SOURCE", "MASTER_LOOP_SOURCE", "LIMITED_API", "compile_extension", "compile_kernel",
           "compile_master_loop", "installed_extension", "KernelBuildError"]

KERNEL_SOURCE = resources.KERNEL_SOURCE
MASTER_LOOP_SOURCE = resources.MASTER_LOOP_SOURCE
FLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-fno-strict-aliasing", "-Wall", "-Wextra",
         "-Wno-missing-field-initializers", "-Wno-cast-function-type")

#: the stable ABI the kernel is built against: the limited API of Python 3.9 (0x03090000)
LIMITED_API = 0x03090000
ABI3_SUFFIX = ".abi3.so"
LIMITED_API_FLAGS = (f"-DPy_LIMITED_API={LIMITED_API:#010x}", "-DPyBytes_AS_STRING=PyBytes_AsString")

_INFO_SRC = ("import json, sys, sysconfig; print(json.dumps({'include': sysconfig.get_paths()['include'], "
             "'suffix': sysconfig.get_config_var('EXT_SUFFIX'), 'version': list(sys.version_info[:2])}))")


class KernelBuildError(RuntimeError):
    """An extension did not compile (no compiler, no Python headers, or a compiler error)."""


def compile_kernel(python: str | None = None, *, force: bool = False) -> Path:
    """Compile the controller kernel as ``_ckernel.abi3.so`` with the headers of ``python``
    (default: the running interpreter, 3.9 or later); the result imports in every CPython 3.9+.
    The generated configuration header ``adob_config.h`` is brought up to date first. An installed
    package returns the kernel its wheel's build compiled (:func:`installed_extension`)."""
    if not resources.IS_CHECKOUT:
        return installed_extension(KERNEL_SOURCE, abi3=True)
    write_header()
    out = compile_extension(KERNEL_SOURCE, python, force=force, abi3=True)
    for stale in KERNEL_SOURCE.parent.glob(KERNEL_SOURCE.stem + ".cpython-*.so"):
        stale.unlink(missing_ok=True)  # a version-specific build would shadow the abi3 one in its version
    return out


def compile_master_loop(python: str | None = None, *, force: bool = False) -> Path:
    """Compile the master's inner loop for ``python`` (default: the running interpreter); an
    installed package returns the one its wheel's build compiled (:func:`installed_extension`)."""
    if not resources.IS_CHECKOUT:
        return installed_extension(MASTER_LOOP_SOURCE)
    return compile_extension(MASTER_LOOP_SOURCE, python, force=force)


def installed_extension(source: Path, *, abi3: bool = False) -> Path:
    """The compiled extension of ``source`` in an installed package, where the wheel's build put it
    (``setup.py`` calls the functions above); nothing is compiled, since site-packages may be
    read-only. :class:`KernelBuildError` when the package has no such binary."""
    import importlib.machinery

    suffixes = (ABI3_SUFFIX,) if abi3 else tuple(importlib.machinery.EXTENSION_SUFFIXES)
    for suffix in suffixes:
        path = source.with_name(source.stem + suffix)
        if path.is_file():
            return path
    raise KernelBuildError(f"{source.with_name(source.stem + suffixes[0])} is missing: this installed "
                           "attractor-dob has no compiled extensions; reinstall it (its build needs gcc and "
                           "the Python headers)")


def compile_extension(source: Path, python: str | None = None, *, cc: str = "gcc",
                      force: bool = False, abi3: bool = False) -> Path:
    """Compile the one-file extension ``source`` (module name: its stem) beside it for
    ``python`` (default: the running interpreter); return the path of the shared object.
    ``abi3``: against the stable ABI (:data:`LIMITED_API`) into ``<stem>.abi3.so``, for every
    CPython from 3.9 on."""
    exe = str(python or sys.executable)
    res = subprocess.run([exe, "-c", _INFO_SRC], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise KernelBuildError(f"cannot query Python {exe}: {res.stderr.strip()}")
    info = json.loads(res.stdout)
    include = Path(info["include"])
    if not (include / "Python.h").is_file():
        raise KernelBuildError(f"Python.h not found in {include}: install the Python development headers")
    source = Path(source)
    if abi3 and tuple(info["version"]) < (3, 9):
        raise KernelBuildError(f"Python {exe} is {info['version']}: the stable ABI build needs 3.9 or later")
    out = source.with_name(source.stem + (ABI3_SUFFIX if abi3 else info["suffix"]))
    cmd = [cc, *FLAGS, *(LIMITED_API_FLAGS if abi3 else ()), f"-I{include}", str(source), "-o", str(out), "-lm"]
    # the source and what it includes from its folder (the kernel: adob_kernel.c/.h with its sections adob_predictor.c and adob_image.c, adob_config.h)
    parts = [p.read_bytes() for p in sorted(source.parent.glob("*.[ch]"))]
    digest = hashlib.sha1(b"".join(parts) + " ".join(cmd).encode()).hexdigest()
    stamp = (resources.STAMP_DIR or out.parent) / (out.name + ".sha1")
    stamp.parent.mkdir(exist_ok=True)
    if not force and out.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
        return out
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise KernelBuildError(f"compiling {source.name} failed:\n{' '.join(cmd)}\n{res.stderr}")
    stamp.write_text(digest + "\n")
    return out


if __name__ == "__main__":  # pragma: no cover
    print(compile_kernel(force="--force" in sys.argv))
    print(compile_master_loop(force="--force" in sys.argv))
