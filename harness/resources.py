"""Where the project's files are: a source checkout, or the installed package (``pip install .``).

The harness needs files that are not Python modules: the controller's slave script and native loader,
the C sources of the plant, of the controller's kernel and of the master's inner loop, the scenario
files and the sweep specs. This module is the one place that says where each of them is; nothing
depends on the current directory.

- the slave script and ``loader/`` (and ``native/`` when present): ``fmu_src/`` in a checkout,
  ``<site>/harness/fmu_src/`` installed (``<site>``: site-packages);
- the core ``dobcore`` with its kernel's C sources: ``fmu_src/dobcore/``, ``<site>/dobcore/``;
- the plant's C sources: ``plant_model/c/``, ``<site>/plant_model/c/``;
- the scenario files, the sweep specs and the master loop's C source: ``harness/scenario_files/``,
  ``harness/sweeps/``, ``harness/engine/_cosim.c``, the same under ``<site>/harness/``.

What a build writes, and where (see docs/develop/layout.md):

- the FMUs and the SSP: ``--dist``, default :data:`DIST`: the checkout's ``dist/``, or, for an
  installed package, ``dist/`` of the current directory (site-packages may be read-only);
- the two compiled extensions (``dobcore/_ckernel.abi3.so``, ``harness/engine/_cosim<EXT_SUFFIX>``): in a
  checkout, ``attractor-dob build`` compiles them beside their sources (as before); an installed
  wheel carries them, compiled when the wheel was built (``setup.py``, with the same functions and
  flags, :mod:`harness.build.extensions`), and ``attractor-dob build`` uses them as they are.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

__all__ = ["CHECKOUT", "IS_CHECKOUT", "HARNESS_DIR", "FMU_SRC", "CONTROLLER_SCRIPT", "LOADER_DIR", "GATE_DIR",
           "NATIVE_DIR", "CORE_DIR", "KERNEL_SOURCE", "PLANT_C_DIR", "SCENARIO_DIR", "SWEEP_DIR",
           "MASTER_LOOP_SOURCE", "DIST", "DIST_HELP", "STAMP_DIR", "NotACheckoutError", "find_checkout",
           "checkout_file", "missing"]

#: the harness package's folder (the repo's ``harness/`` or ``<site>/harness``)
HARNESS_DIR = Path(__file__).resolve().parent


def find_checkout(harness_dir: Path) -> Path | None:
    """The repo root when ``harness_dir`` is the ``harness/`` of a source checkout, else None."""
    root = harness_dir.parent
    if (root / "pyproject.toml").is_file() and (root / "fmu_src" / "dobcore" / "__init__.py").is_file():
        return root
    return None


def _package_dir(name: str) -> Path:
    """The folder of the importable package ``name`` (found without importing it)."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(f"package {name} is not installed (attractor-dob is incomplete: reinstall it)")
    return Path(next(iter(spec.submodule_search_locations))).resolve()


#: the source checkout the harness runs from, or None for an installed (non-editable) package
CHECKOUT: Path | None = find_checkout(HARNESS_DIR)
IS_CHECKOUT = CHECKOUT is not None

#: the controller's FMU sources: the slave script, ``fmi2/`` (the gate), ``loader/``, and ``native/`` when present
FMU_SRC = CHECKOUT / "fmu_src" if CHECKOUT else HARNESS_DIR / "fmu_src"
CONTROLLER_SCRIPT = FMU_SRC / "attractor_dob_fmu.py"
LOADER_DIR = FMU_SRC / "loader"
NATIVE_DIR = FMU_SRC / "native"
#: the FMI 2.0 gate both controller FMUs compile in front of their backend
GATE_DIR = FMU_SRC / "fmi2"
#: the core package ``dobcore`` (its C kernel sources and, once built, ``_ckernel.abi3.so``)
CORE_DIR = _package_dir("dobcore")
KERNEL_SOURCE = CORE_DIR / "_ckernel.c"
PLANT_C_DIR = _package_dir("plant_model") / "c"
SCENARIO_DIR = HARNESS_DIR / "scenario_files"
SWEEP_DIR = HARNESS_DIR / "sweeps"
MASTER_LOOP_SOURCE = HARNESS_DIR / "engine" / "_cosim.c"

#: default output folder of ``attractor-dob build`` and input folder of ``run``/``validate``/``sweep``:
#: the checkout's ``dist/``, or ``dist`` relative to the current directory for an installed package
DIST = CHECKOUT / "dist" if CHECKOUT else Path("dist")
DIST_HELP = ("default: the checkout's dist/" if CHECKOUT else
             "default: ./dist, in the current directory (the package is installed)")
#: where a checkout's build records the hash of each compiled extension (None when installed)
STAMP_DIR = CHECKOUT / "build" if CHECKOUT else None


class NotACheckoutError(FileNotFoundError):
    """A tool that edits the repo's own files (e.g. the README's generated table) was run from an
    installed package, which has no such files."""


def checkout_file(relative: str, purpose: str) -> Path:
    """The path of ``relative`` in the source checkout; :class:`NotACheckoutError` naming ``purpose``
    when the harness is an installed package."""
    if CHECKOUT is None:
        raise NotACheckoutError(f"{purpose} needs a source checkout ({relative}); this harness is the "
                                f"installed package in {HARNESS_DIR.parent}")
    return CHECKOUT / relative


def missing() -> list[Path]:
    """The resource files a build needs that are not where this module says (empty when complete):
    what an installed package lacks if its wheel was built without its package data."""
    need = [CONTROLLER_SCRIPT, LOADER_DIR / "attractor_dob_loader.c", GATE_DIR / "adob_gate.c", KERNEL_SOURCE,
            MASTER_LOOP_SOURCE, PLANT_C_DIR / "model.c", SCENARIO_DIR / "paper.toml", SWEEP_DIR]
    return [p for p in need if not p.exists()]
