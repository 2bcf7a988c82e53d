"""What the controller FMU ships of the core package ``dobcore``: :data:`CORE_RUNTIME`, :func:`stage_core`."""
from __future__ import annotations

import shutil
from pathlib import Path

from harness import resources

__all__ = ["CORE_RUNTIME", "stage_core"]

#: What the controller FMU ships of the core, and nothing else (``resources/adob_<tag>/dobcore/``):
#: the run-time path (standard library + the compiled kernel, ``backend = compiled``) and the readable
#: numpy reference that ``backend = python`` imports (controller, predictors, embedding; see
#: :mod:`harness.build.controller`). Not shipped: the kernel's C source (the README documents the
#: abi3 binary in the FMU, not its source), byte-code, tests; the offline embedding analysis lives in
#: the harness (:mod:`harness.embedding`).
CORE_RUNTIME = (
    "__init__.py", "clock.py", "compiled.py", "control_law.py", "errors.py", "exchange.py",
    "fmu_variables.py", "kernel_config.py", "observer.py", "output.py", "params.py", "runtime.py",
    "state_format.py",
    "_ckernel.abi3.so",
    # backend = python (the numpy reference)
    "controller.py", "embedding.py", "predictors.py",
)


def stage_core(dest: Path) -> Path:
    """Copy the :data:`CORE_RUNTIME` files of ``fmu_src/dobcore`` into ``dest/dobcore`` (what the FMU
    ships); a declared file that is missing is an error (run the kernel's compilation first)."""
    out = Path(dest) / resources.CORE_DIR.name
    out.mkdir(parents=True, exist_ok=True)
    for name in CORE_RUNTIME:
        src = resources.CORE_DIR / name
        if not src.is_file():
            raise FileNotFoundError(f"{src}: declared in CORE_RUNTIME but missing")
        shutil.copy2(src, out / name)
    return out
