"""What goes into the attractor-dob wheel, and its two compiled extensions (metadata: pyproject.toml).

Packages (where :mod:`harness.resources` finds them once installed):

- ``dobcore`` from ``fmu_src/dobcore`` with its C sources (``*.c``, ``*.h``: the kernel, its generated
  ``adob_config.h``); ``plant_model`` with ``plant_model/c``; ``harness`` and every subpackage, with
  the master loop's C source, ``scenario_files/`` and ``sweeps/``;
- ``harness.fmu_src``: the folder ``fmu_src/`` itself (not a Python package; no ``__init__.py``): the
  pythonfmu slave script, ``loader/`` (the native loader's C source) and ``native/`` when present.

Extensions: the controller kernel ``dobcore._ckernel`` (stable ABI, ``_ckernel.abi3.so``) and the
master's inner loop ``harness.engine._cosim``, compiled when the wheel is built by the project's own
functions (:func:`harness.build.extensions.compile_kernel` and ``compile_master_loop``: the flags
``attractor-dob build`` uses in a checkout), so that an installed package never writes into
site-packages. An editable install (``pip install -e .``) compiles nothing: in a checkout,
``attractor-dob build`` compiles both beside their sources, as before.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent


class BuildProjectExtensions(build_ext):
    """``build_ext`` that delegates the compilation to :mod:`harness.build.extensions`."""

    def run(self) -> None:
        if getattr(self, "editable_mode", False) or self.inplace:
            print("editable install: the extensions are compiled by `attractor-dob build` in the checkout")
            return
        super().run()

    def build_extension(self, ext: Extension) -> None:
        for path in (ROOT / "fmu_src", ROOT):  # dobcore, then harness, from this source tree
            if str(path) not in sys.path:
                sys.path.insert(0, str(path))
        from harness.build import extensions as build_extensions

        compile_ = {"dobcore._ckernel": build_extensions.compile_kernel,
                    "harness.engine._cosim": build_extensions.compile_master_loop}[ext.name]
        built = compile_(sys.executable)
        dest = Path(self.get_ext_fullpath(ext.name))
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built, dest)


def _data_packages() -> tuple[list[str], dict[str, list[str]]]:
    """The data folders as packages (setuptools treats every folder as one): the scenario files, the
    sweep specs, the reference results (one folder per model), the loader's and the gate's C sources and each
    folder of ``fmu_src/native`` when it exists."""
    data = {"harness.scenario_files": ["*.toml"], "harness.sweeps": ["*.toml"],
            "harness.fmu_src.loader": ["*.c", "*.h"], "harness.fmu_src.fmi2": ["*.c", "*.h"]}
    refs = ROOT / "harness" / "crosscheck" / "references"
    for folder in sorted(refs.iterdir()) if refs.is_dir() else []:
        if folder.is_dir():
            data["harness.crosscheck.references." + folder.name] = ["*.csv", "*.opt", "*.json", "*.md"]
    native = ROOT / "fmu_src" / "native"
    for folder in [native, *sorted(native.rglob("*"))] if native.is_dir() else []:
        if folder.is_dir() and folder.name != "__pycache__":
            data["harness.fmu_src." + ".".join(folder.relative_to(ROOT / "fmu_src").parts)] = ["*"]
    return list(data), data


DATA_PACKAGES, DATA = _data_packages()

setup(
    package_dir={"dobcore": "fmu_src/dobcore", "harness.fmu_src": "fmu_src"},
    packages=["dobcore", "dobcore.kernel", "dobcore.fmu", "plant_model.c", "harness.fmu_src", *DATA_PACKAGES,
              *find_packages(include=["harness", "harness.*", "plant_model", "plant_model.*"])],
    package_data={"dobcore": ["*.c", "*.h"], "plant_model.c": ["*.c", "*.h"], "harness.engine": ["_cosim.c"], **DATA},
    exclude_package_data={"": ["*.so", "*.o", "*.pyc"]},
    ext_modules=[Extension("dobcore._ckernel", ["fmu_src/dobcore/_ckernel.c"], py_limited_api=True),
                 Extension("harness.engine._cosim", ["harness/engine/_cosim.c"])],
    cmdclass={"build_ext": BuildProjectExtensions},
)
