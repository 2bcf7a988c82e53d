"""Build step of the plant: ``build_plant_fmu(dist_dir)`` writes and validates ``DoublePendulum.fmu``.

The work is done by :mod:`plant_model.build` (generate sources from the variable table, compile with
the system C compiler, zip, run fmpy's ``validate_fmu``); this module is the harness's entry point.
"""
from __future__ import annotations

from pathlib import Path

from plant_model.build import FmuBuildError, build_fmu

__all__ = ["build_plant_fmu", "FmuBuildError"]


def build_plant_fmu(dist_dir: Path) -> Path:
    """Compile ``dist_dir/DoublePendulum.fmu`` (sources/, buildDescription.xml and
    binaries/linux64/DoublePendulum.so inside) and validate it; return its path.

    Raises :class:`plant_model.build.FmuBuildError` if the compiler fails or validation finds problems.
    """
    return build_fmu(Path(dist_dir))
