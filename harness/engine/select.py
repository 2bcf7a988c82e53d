"""Which engine runs, on which FMUs: the one place that checks the FMUs before any work.

``run`` and ``sweep`` both come through here: :func:`check_fmus` (both FMUs present, readable zip
archives with a modelDescription.xml whose members pass their CRC check), :func:`resolve_engine`
(the engine given, or the default with its fallback), :func:`engine_defaults` (what the Jacobi SSP
engines run when not told) and :func:`native_dist` (``--controller native``). Every refusal is an
:class:`~harness.engine.ssp_runners.EngineError` whose message names the value and what to do.
"""
from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from harness.engine.connections import CONTROLLER, NATIVE_CONTROLLER_FMU, PLANT
from harness.engine import ENGINES
from harness.engine.ssp import SSP_COMM_DIVISOR
from harness.engine.ssp_runners import EngineError

__all__ = ["ENGINE_NAMES", "DEFAULT_ENGINE", "FMU_NAMES", "check_fmus", "resolve_engine",
           "engine_defaults", "native_dist", "CLI_HINT"]

#: every engine's name, in the order ``--engine`` lists them (from :data:`harness.engine.ENGINES`)
ENGINE_NAMES = tuple(ENGINES)
DEFAULT_ENGINE = "harness"
#: the FMUs every engine but ``reference`` needs in its dist folder
FMU_NAMES = (CONTROLLER.fmu, PLANT.fmu)
#: what :func:`check_fmus` suggests besides building, for the command line
CLI_HINT = "or give --dist DIR, or --engine reference"


def check_fmus(dist: Path, engine: str, hint: str = CLI_HINT) -> None:
    """EngineError unless both FMUs (:data:`FMU_NAMES`) are in ``dist`` and are readable FMU
    archives: a zip file with a modelDescription.xml whose members pass their CRC check.
    ``hint``: the other ways out the caller offers (after "run `attractor-dob build` first")."""
    dist = Path(dist)
    missing = [n for n in FMU_NAMES if not (dist / n).is_file()]
    if missing:
        raise EngineError(f"engine {engine}: {', '.join(missing)} not in {dist}: run `attractor-dob "
                          f"build` first ({hint})")
    for n in FMU_NAMES:
        path = dist / n
        try:
            with zipfile.ZipFile(path) as z:
                if "modelDescription.xml" not in z.namelist():
                    raise zipfile.BadZipFile("no modelDescription.xml in it")
                bad = z.testzip()
                if bad is not None:
                    raise zipfile.BadZipFile(f"member {bad} is damaged")
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise EngineError(f"{path} is not a valid FMU ({type(exc).__name__}: {exc}): rebuild "
                              f"with `attractor-dob build`; `attractor-dob validate` checks "
                              f"dist/") from None


def resolve_engine(engine: str | None, dist: Path, notes: list[str]) -> str:
    """The engine to run: ``engine`` when given (its FMUs checked unless it is ``reference``);
    else :data:`DEFAULT_ENGINE`, or ``reference`` with a line in ``notes`` when ``dist`` holds no
    FMU at all (only the default falls back; an engine given explicitly is refused)."""
    dist = Path(dist)
    if engine is not None:
        if engine not in ENGINES:
            raise EngineError(f"engine {engine!r}: allowed {', '.join(ENGINE_NAMES)}")
        if engine != "reference":
            check_fmus(dist, engine)
        return engine
    if not any((dist / n).exists() for n in FMU_NAMES):
        notes.append(f"no FMUs in {dist}; run `attractor-dob build` first. Using the reference "
                     f"engine (the plain-Python loop; --engine harness would refuse)")
        return "reference"
    check_fmus(dist, DEFAULT_ENGINE)
    return DEFAULT_ENGINE


def engine_defaults(engine: str, master_given: bool, sets: list[str], notes: list[str]) -> list[str]:
    """``sets`` plus what an SSP engine (a Jacobi master) runs when not told: master = jacobi
    (unless ``master_given`` or a ``scenario.master`` set) at the SSP's step, comm_divisor =
    :data:`harness.engine.ssp.SSP_COMM_DIVISOR` (Ts/10); said in ``notes``. An explicit master or
    comm_divisor is left to the engine to honour or refuse."""
    if engine not in ("fmpy-ssp", "libcosim"):
        return sets
    said = []
    if not master_given and not any(s.split("=", 1)[0].strip() == "scenario.master" for s in sets):
        sets.append("scenario.master=jacobi")
        said.append("master = jacobi")
    if not any(s.split("=", 1)[0].strip() == "scenario.comm_divisor" for s in sets):
        sets.append(f"scenario.comm_divisor={SSP_COMM_DIVISOR}")
        said.append(f"comm_divisor = {SSP_COMM_DIVISOR} (the SSP's step, Ts/10)")
    if said:
        notes.append(f"engine {engine} is a Jacobi master; running with {' and '.join(said)}")
    return sets


def native_dist(dist: Path) -> Path:
    """A folder with ``dist``'s plant and the native controller under the controller's file name
    (``AttractorDOB.fmu``), for the engines that read a dist folder (``attractor-dob run --controller native``):
    they find the model identifier in the modelDescription, so they run the native FMU as they run the other.
    Links (copies where links fail); removed at exit. FileNotFoundError naming what to build when an FMU is
    missing."""
    dist = Path(dist).resolve()
    for name in (NATIVE_CONTROLLER_FMU, PLANT.fmu):
        if not (dist / name).is_file():
            raise FileNotFoundError(f"{name} not in {dist}: run `attractor-dob build` first (or give --dist DIR)")
    out = Path(tempfile.mkdtemp(prefix="adob-native-dist-"))
    atexit.register(shutil.rmtree, out, True)
    for src, name in ((dist / PLANT.fmu, PLANT.fmu), (dist / NATIVE_CONTROLLER_FMU, CONTROLLER.fmu)):
        try:
            os.symlink(src, out / name)
        except OSError:
            shutil.copy2(src, out / name)
    return out
