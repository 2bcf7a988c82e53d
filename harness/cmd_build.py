"""``attractor-dob build``: write every FMU (and the SSP) into dist/, validated.

``build`` compiles the plant FMU from its C sources, compiles the controller's per-sample kernel
(``fmu_src/dobcore/_ckernel.c``, against the stable ABI: one ``_ckernel.abi3.so`` for every CPython
3.9+) and the master's inner loop (``harness/_cosim.c``), builds the controller FMU with pythonfmu plus
the native loader (its Python code under names unique to the build, see
:func:`harness.build_controller.private_layout`), completes its modelDescription from the variable
table, builds ``AttractorDOB-native.fmu`` (the same controller in C, no Python: :mod:`harness.build_native`),
writes the SSP, and runs fmpy's validator on each FMU (a problem is an error).
``build --native`` builds the native controller alone.
"""
from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "build_all", "build_native", "CORE_RUNTIME", "stage_core"]

from . import resources

#: What the controller FMU ships of the core, and nothing else (``resources/adob_<tag>/dobcore/``):
#: the run-time path (standard library + the compiled kernel, ``backend = compiled``) and the readable
#: numpy reference that ``backend = python`` imports (controller, predictors, embedding; see
#: :mod:`harness.build_controller`). Not shipped: the kernel's C source (the README documents the
#: abi3 binary in the FMU, not its source), byte-code, tests; the offline embedding analysis lives in
#: the harness (:mod:`harness.embedding_selection`).
CORE_RUNTIME = (
    "__init__.py", "clock.py", "compiled.py", "control_law.py", "errors.py", "exchange.py",
    "fmu_variables.py", "kernel_config.py", "observer.py", "output.py", "params.py", "runtime.py",
    "state_format.py",
    "_ckernel.abi3.so",
    # backend = python (the numpy reference)
    "controller.py", "delay_detector.py", "embedding.py", "predictors.py",
)


def stage_core(dest: Path) -> Path:
    """Copy the :data:`CORE_RUNTIME` files of ``fmu_src/dobcore`` into ``dest/dobcore`` (what the FMU
    ships); a declared file that is missing is an error (run the kernel's compilation first)."""
    import shutil

    out = Path(dest) / resources.CORE_DIR.name
    out.mkdir(parents=True, exist_ok=True)
    for name in CORE_RUNTIME:
        src = resources.CORE_DIR / name
        if not src.is_file():
            raise FileNotFoundError(f"{src}: declared in CORE_RUNTIME but missing")
        shutil.copy2(src, out / name)
    return out


def build_controller(dist: Path) -> Path:
    from harness.build_controller import build_controller_fmu
    from harness.build_extensions import compile_kernel
    from harness.controller_description import patch_model_description
    import tempfile

    compile_kernel()  # the compiled per-sample path (abi3), copied into the FMU with the core
    with tempfile.TemporaryDirectory(prefix="adob_core_") as tmp:
        core = stage_core(Path(tmp))  # exactly the run-time files (CORE_RUNTIME)
        # the modules are named as in the repo; the cfg gets their private names in the FMU (adob_<tag>.dobcore...)
        return build_controller_fmu(resources.CONTROLLER_SCRIPT, [core], dist,
                                    model_description_patch=patch_model_description,
                                    exchange_module="dobcore.exchange", state_module="dobcore.state_format",
                                    require=())  # the run-time path is standard library only (dobcore.runtime)


def build_plant(dist: Path) -> Path:
    from harness.build_plant import build_plant_fmu
    return build_plant_fmu(dist)


def build_native(dist: Path) -> Path:
    from harness.build_native import build_native_fmu
    return build_native_fmu(dist)


def build_all(dist: Path = resources.DIST, *, quiet: bool = False, native_only: bool = False) -> list[Path]:
    """Build the FMUs and the SSP into ``dist``; return the paths written. With
    ``native_only``, the native controller FMU alone."""
    from fmpy.validation import validate_fmu

    from harness.build_extensions import compile_master_loop

    dist = Path(dist)
    dist.mkdir(parents=True, exist_ok=True)
    steps = [("plant", build_plant), ("controller", build_controller), ("native controller", build_native)]
    if native_only:
        steps = steps[2:]
    else:
        compile_master_loop()  # the co-simulation master's inner loop (harness/_cosim.c)
    written = []
    for label, fn in steps:
        path = fn(dist)
        problems = validate_fmu(str(path))
        if problems:
            raise RuntimeError(f"{path.name} does not validate:\n" + "\n".join(problems))
        if not quiet:
            print(f"built {label}: {path} (validated)")
        written.append(path)
    if not native_only:
        from harness.ssp import write_ssp
        path = write_ssp(dist)
        if not quiet:
            print(f"built SSP: {path}")
        written.append(path)
    return written


def _run(args) -> int:
    build_all(Path(args.dist), native_only=args.native)
    return 0


def register(sub) -> None:
    p = sub.add_parser("build", help="build the FMUs and the SSP into dist/ and validate them",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dist", default=str(resources.DIST), help=f"output folder ({resources.DIST_HELP}: %(default)s)")
    p.add_argument("--native", action="store_true",
                   help="build only the native (Python-free) controller, AttractorDOB-native.fmu")
    p.set_defaults(func=_run)
