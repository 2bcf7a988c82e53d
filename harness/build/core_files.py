"""What the controller FMU ships of the core package ``dobcore``: :data:`CORE_RUNTIME`, :func:`stage_core`."""
from __future__ import annotations

import shutil
from pathlib import Path

from harness import resources

__all__ = ["CORE_RUNTIME", "KERNEL_BINARY", "core_runtime", "stage_core"]

#: the compiled kernel (``dobcore._ckernel``, stable ABI): the one binary the FMU ships of the core
KERNEL_BINARY = "_ckernel.abi3.so"


def core_runtime(core_dir: Path | None = None) -> tuple[str, ...]:
    """What the controller FMU ships of the core (``resources/adob_<tag>/dobcore/``), derived, not
    listed: every ``.py`` file of the package ``dobcore`` (the specification that ``backend = python``
    imports, ``kernel/`` and ``fmu/``, the run-time path of ``backend = compiled``) and
    :data:`KERNEL_BINARY`, as paths relative to the package, sorted. Not shipped: the C sources
    (the README documents the abi3 binary in the FMU, not its source), byte-code, tests; the offline
    embedding analysis lives in the harness (:mod:`harness.embedding`)."""
    root = Path(core_dir or resources.CORE_DIR)
    names = {p.relative_to(root).as_posix() for p in root.rglob("*.py") if "__pycache__" not in p.parts}
    return tuple(sorted(names | {KERNEL_BINARY}))


#: :func:`core_runtime` of this checkout's (or installed package's) ``dobcore``
CORE_RUNTIME = core_runtime()


def stage_core(dest: Path) -> Path:
    """Copy the :data:`CORE_RUNTIME` files of ``fmu_src/dobcore`` into ``dest/dobcore`` (what the FMU
    ships); a missing file (the kernel not compiled yet) is an error."""
    out = Path(dest) / resources.CORE_DIR.name
    for name in CORE_RUNTIME:
        src = resources.CORE_DIR / name
        if not src.is_file():
            raise FileNotFoundError(f"{src}: part of the core the FMU ships, but missing (run `attractor-dob build`)")
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, out / name)
    return out
