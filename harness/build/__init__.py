"""Building the FMUs and the SSP into a dist folder, each validated: :func:`build_all`.

The steps: the plant (:func:`plant_model.build.build_fmu`), the controller FMU (the C kernel
compiled, the core staged by :mod:`harness.build.core_files`, pythonfmu plus the native loader:
:mod:`harness.build.controller`, the modelDescription completed by :mod:`harness.build.description`),
the native controller FMU (:mod:`harness.build.native`), the master's inner loop and the kernel
extension (:mod:`harness.build.extensions`, :mod:`harness.build.kernel_header`), and the SSP
(:mod:`harness.engine.ssp`). :mod:`harness.build.validate` holds the checks of ``attractor-dob validate``.
"""
from __future__ import annotations

from pathlib import Path

from harness import resources
from harness.build.core_files import stage_core

__all__ = ["build_all", "build_controller", "build_native", "build_plant"]


def build_controller(dist: Path) -> Path:
    """Compile the kernel and build ``dist/AttractorDOB.fmu`` (pythonfmu + the native loader, the core
    staged by :func:`harness.build.core_files.stage_core`); its path."""
    from harness.build.controller import build_controller_fmu
    from harness.build.extensions import compile_kernel
    from harness.build.description import patch_model_description
    import tempfile

    compile_kernel()  # the compiled per-sample path (abi3), copied into the FMU with the core
    with tempfile.TemporaryDirectory(prefix="adob_core_") as tmp:
        core = stage_core(Path(tmp))  # exactly the run-time files (CORE_RUNTIME)
        # the modules are named as in the repo; the cfg gets their private names in the FMU (adob_<tag>.dobcore...)
        return build_controller_fmu(resources.CONTROLLER_SCRIPT, [core], dist,
                                    model_description_patch=patch_model_description,
                                    exchange_module="dobcore.fmu.exchange", state_module="dobcore.fmu.state_format",
                                    require=())  # the run-time path is standard library only (dobcore.fmu.runtime)


def build_plant(dist: Path) -> Path:
    """Compile and validate ``dist/DoublePendulum.fmu`` (:func:`plant_model.build.build_fmu`); its path."""
    from plant_model.build import build_fmu
    return build_fmu(Path(dist))


def build_native(dist: Path) -> Path:
    """Build ``dist/AttractorDOB-native.fmu`` (:func:`harness.build.native.build_native_fmu`); its path."""
    from harness.build.native import build_native_fmu
    return build_native_fmu(dist)


def build_all(dist: Path = resources.DIST, *, quiet: bool = False, native_only: bool = False) -> list[Path]:
    """Build the FMUs and the SSP into ``dist``; return the paths written. With
    ``native_only``, the native controller FMU alone."""
    from fmpy.validation import validate_fmu

    from harness.build.extensions import compile_master_loop

    dist = Path(dist)
    dist.mkdir(parents=True, exist_ok=True)
    steps = [("plant", build_plant), ("controller", build_controller), ("native controller", build_native)]
    if native_only:
        steps = steps[2:]
    else:
        compile_master_loop()  # the co-simulation master's inner loop (harness/engine/_cosim.c)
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
        from harness.engine.ssp import write_ssp
        path = write_ssp(dist)
        if not quiet:
            print(f"built SSP: {path}")
        written.append(path)
    return written
