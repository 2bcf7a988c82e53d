"""``attractor-dob build``: write every FMU (and the SSP) into dist/, validated.

``build`` compiles the plant FMU from its C sources, compiles the controller's per-sample kernel
(``fmu_src/dobcore/_ckernel.c``, against the stable ABI: one ``_ckernel.abi3.so`` for every CPython
3.9+) and the master's inner loop (``harness/engine/_cosim.c``), builds the controller FMU with pythonfmu plus
the native loader (its Python code under names unique to the build, see
:func:`harness.build.controller.private_layout`), completes its modelDescription from the variable
table, builds ``AttractorDOB-native.fmu`` (the same controller in C, no Python: :mod:`harness.build.native`),
writes the SSP, and runs fmpy's validator on each FMU (a problem is an error).
``build --native`` builds the native controller alone.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from harness import resources
from harness.build import build_all

__all__ = ["register"]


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
