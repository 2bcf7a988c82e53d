"""Build ``DoublePendulum.fmu`` from the C sources in ``plant_model/c`` with the system C compiler.

Steps: generate ``variables.h`` / ``variables.c`` and ``modelDescription.xml`` from
:mod:`plant_model.variables`, copy them with the hand-written C files (``plant_model/c``, among them
this FMU's own ``fmi2Functions.h``) and the standard's type headers ``fmi2TypesPlatform.h`` /
``fmi2FunctionTypes.h`` (from fmpy) into ``sources/``, compile ``binaries/linux64/DoublePendulum.so``
(C99, ``-Wall -Wextra -Wswitch-enum -Werror``, only the ``fmi2*`` symbols exported, linked against
libm only), cross-compile ``binaries/win64/DoublePendulum.dll`` with MinGW-w64 when its compiler is
installed (:func:`mingw_cc`; without it the FMU is linux64 only and :func:`build_fmu` says so on stderr),
zip, and run fmpy's ``validate_fmu`` on the result.

Static linking: ``fmi2Functions.h`` honours ``FMI2_FUNCTION_PREFIX`` as the standard's header does,
and ``variables.c`` and ``model.c`` are compiled inside ``fmi2_glue.c`` (their table and functions are
static), so a host compiles ``sources/`` with ``-DFMI2_FUNCTION_PREFIX=DoublePendulum_`` into its own
executable and calls ``DoublePendulum_fmi2Instantiate`` etc. (``tests/plant/test_plant_static_link.py``); only
the fmi2 functions have external linkage.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from . import variables

__all__ = ["FmuBuildError", "fmi2_include_dir", "build_fmu", "write_sources", "compile_binary", "mingw_cc",
           "C_DIR", "CFLAGS", "WIN64_CFLAGS", "MINGW_CC"]

C_DIR = Path(__file__).with_name("c")
HAND_WRITTEN = ("config.h", "model.c", "fmi2_glue.c", "fmi2Functions.h")
#: The standard's type headers; fmpy's copy of its fmi2Functions.h is not used: it defines
#: fmi2FullName(name) as name whatever FMI2_FUNCTION_PREFIX says.
FMI_HEADERS = ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra",
          "-Wswitch-enum", "-Werror")
#: The win64 DLL: the same warnings; libgcc linked statically so the DLL needs only Windows' own C runtime;
#: MinGW's C99 printf, so that messages read as on Linux (msvcrt's %g writes 1e+006)
WIN64_CFLAGS = ("-std=c99", "-O2", "-shared", "-Wall", "-Wextra", "-Wswitch-enum", "-Werror", "-static-libgcc",
                "-D__USE_MINGW_ANSI_STDIO=1")
#: The MinGW-w64 cross compiler (Debian package gcc-mingw-w64-x86-64); ``ATTRACTOR_DOB_MINGW_CC`` overrides it.
MINGW_CC = "x86_64-w64-mingw32-gcc"


class FmuBuildError(RuntimeError):
    """An FMU could not be built (compiler, builder or Python installation problem, or the built FMU did not
    validate); the message holds the details. The one definition for the plant and the controller
    (``harness.build.controller`` re-exports it: harness may import plant_model, not the reverse)."""


def fmi2_include_dir() -> Path:
    """The FMI 2.0 headers (fmi2Functions.h & co.) as shipped with fmpy (2-clause BSD, Modelica
    Association); the plant's sources and the controller's loader (harness.build.controller) both
    compile against them."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not all((path / name).is_file() for name in FMI_HEADERS):
        raise FmuBuildError(f"FMI 2.0 headers not found in {path} (fmpy installation incomplete?)")
    return path


def write_sources(sources: Path) -> list[Path]:
    """Write everything ``sources/`` of the FMU holds into ``sources``; return the C files to compile."""
    sources.mkdir(parents=True, exist_ok=True)
    (sources / "variables.h").write_text(variables.c_header())
    (sources / "variables.c").write_text(variables.c_table())
    (sources / "buildDescription.xml").write_text(variables.build_description_xml())
    for name in HAND_WRITTEN:
        shutil.copyfile(C_DIR / name, sources / name)
    for name in FMI_HEADERS:
        shutil.copyfile(fmi2_include_dir() / name, sources / name)
    return [sources / f for f in variables.C_SOURCES]


def mingw_cc() -> str | None:
    """The MinGW-w64 compiler for win64 binaries (``ATTRACTOR_DOB_MINGW_CC`` or :data:`MINGW_CC`), or None
    when it is not installed."""
    return shutil.which(os.environ.get("ATTRACTOR_DOB_MINGW_CC", MINGW_CC))


def compile_binary(sources: Path, output: Path, cc: str | None = None, *, files=None,
                   flags: tuple[str, ...] = CFLAGS, what: str = "the plant") -> None:
    """Compile ``files`` (default: the plant's C sources) in ``sources`` into the shared library ``output``
    with ``cc`` (default ``$CC`` or gcc) and ``flags`` (:data:`CFLAGS`; :data:`WIN64_CFLAGS` with MinGW)."""
    cc = cc or os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise FmuBuildError(f"C compiler {cc!r} not found on PATH (set CC to another compiler)")
    output.parent.mkdir(parents=True, exist_ok=True)
    files = [str(sources / f) for f in (files or variables.C_SOURCES)]
    cmd = [cc, *flags, f"-I{sources}", "-o", str(output), *files, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise FmuBuildError(f"compiling {what} failed ({' '.join(cmd)}):\n{proc.stdout}{proc.stderr}")


def compile_win64(sources: Path, binaries: Path, ident: str, *, files=None, what: str = "the plant",
                  extra: tuple[str, ...] = ()) -> bool:
    """Cross-compile ``binaries/win64/<ident>.dll`` when MinGW-w64 is installed (:data:`WIN64_CFLAGS` plus
    ``extra``); return whether it was."""
    cc = mingw_cc()
    if cc is None:
        print(f"note: {MINGW_CC} not found (Debian package gcc-mingw-w64-x86-64): {ident}.fmu is built "
              "without binaries/win64", file=sys.stderr)
        return False
    compile_binary(sources, binaries / "win64" / f"{ident}.dll", cc, files=files, flags=(*WIN64_CFLAGS, *extra),
                   what=what)
    return True


def zip_and_validate(root: Path, target: Path) -> Path:
    """Zip the FMU folder ``root`` into ``target`` (atomically), after fmpy's ``validate_fmu`` accepted it."""
    from fmpy.validation import validate_fmu

    partial = root.parent / (target.name + ".partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(root.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(root).as_posix())
    problems = validate_fmu(str(partial))
    if problems:
        raise FmuBuildError(f"{target.name} does not validate:\n" + "\n".join(problems))
    shutil.move(str(partial), target)
    return target


def build_fmu(dist_dir: Path, cc: str | None = None) -> Path:
    """Build, validate and return ``dist_dir/DoublePendulum.fmu``.

    Raises :class:`FmuBuildError` when compilation fails or fmpy's ``validate_fmu`` reports problems.
    """
    dist_dir = Path(dist_dir)
    dist_dir.mkdir(parents=True, exist_ok=True)
    ident = variables.MODEL_IDENTIFIER
    target = dist_dir / f"{ident}.fmu"
    with tempfile.TemporaryDirectory(prefix="plant_fmu_") as tmp:
        root = Path(tmp) / "fmu"
        write_sources(root / "sources")
        (root / "modelDescription.xml").write_text(variables.model_description_xml())
        compile_binary(root / "sources", root / "binaries" / "linux64" / f"{ident}.so", cc)
        compile_win64(root / "sources", root / "binaries", ident)
        return zip_and_validate(root, target)
