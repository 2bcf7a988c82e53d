"""Compile the project's two CPython extensions for a Python (gcc, the Python's headers).

- the controller's per-sample kernel ``fmu_src/dobcore/_ckernel.c`` into
  ``fmu_src/dobcore/_ckernel<EXT_SUFFIX>`` (e.g. ``_ckernel.cpython-311-x86_64-linux-gnu.so``),
  imported by :mod:`dobcore.compiled` in the harness's process and copied into the controller
  FMU's ``resources/dobcore/`` with the rest of the core (:func:`compile_kernel`);
- the master's inner loop ``harness/_cosim.c`` into ``harness/_cosim<EXT_SUFFIX>``, used by
  :class:`harness.master.CosimSession` (:func:`compile_master_loop`).

``attractor-dob build`` calls both before it builds the FMUs; an extension is rebuilt only when
its source or the compiler flags changed (``build/<name>.sha1`` records their hash).

Flags: ``-O2 -ffp-contract=off`` (no fused multiply-add, so the scalar arithmetic rounds as in
the Python implementation).
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

__all__ = ["KERNEL_SOURCE", "MASTER_LOOP_SOURCE", "compile_extension", "compile_kernel",
           "compile_master_loop", "KernelBuildError"]

REPO_ROOT = Path(__file__).resolve().parents[1]
KERNEL_SOURCE = REPO_ROOT / "fmu_src" / "dobcore" / "_ckernel.c"
MASTER_LOOP_SOURCE = REPO_ROOT / "harness" / "_cosim.c"
FLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-fno-strict-aliasing", "-Wall", "-Wextra",
         "-Wno-missing-field-initializers", "-Wno-cast-function-type")

_INFO_SRC = ("import json, sysconfig; print(json.dumps({'include': sysconfig.get_paths()['include'], "
             "'suffix': sysconfig.get_config_var('EXT_SUFFIX')}))")


class KernelBuildError(RuntimeError):
    """An extension did not compile (no compiler, no Python headers, or a compiler error)."""


def compile_kernel(python: str | None = None, *, force: bool = False) -> Path:
    """Compile the controller kernel for ``python`` (default: the running interpreter)."""
    return compile_extension(KERNEL_SOURCE, python, force=force)


def compile_master_loop(python: str | None = None, *, force: bool = False) -> Path:
    """Compile the master's inner loop for ``python`` (default: the running interpreter)."""
    return compile_extension(MASTER_LOOP_SOURCE, python, force=force)


def compile_extension(source: Path, python: str | None = None, *, cc: str = "gcc",
                      force: bool = False) -> Path:
    """Compile the one-file extension ``source`` (module name: its stem) beside it for
    ``python`` (default: the running interpreter); return the path of the shared object."""
    exe = str(python or sys.executable)
    res = subprocess.run([exe, "-c", _INFO_SRC], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise KernelBuildError(f"cannot query Python {exe}: {res.stderr.strip()}")
    info = json.loads(res.stdout)
    include = Path(info["include"])
    if not (include / "Python.h").is_file():
        raise KernelBuildError(f"Python.h not found in {include}: install the Python development headers")
    source = Path(source)
    out = source.with_name(source.stem + info["suffix"])
    cmd = [cc, *FLAGS, f"-I{include}", str(source), "-o", str(out), "-lm"]
    digest = hashlib.sha1(source.read_bytes() + " ".join(cmd).encode()).hexdigest()
    stamp = REPO_ROOT / "build" / (out.name + ".sha1")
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
