"""``attractor-dob validate [--dist DIR]``: check every FMU (and the SSP) in dist/.

For each ``*.fmu``: fmpy's validator (a problem is a failure), then a load-and-step smoke run
with fmpy at the FMU's default parameters (every interface it offers: Co-Simulation, and
Model Exchange with fmpy's CVode), which must finish with every output finite, and
``fmutool -check`` (PyPI ``fmu-manipulation-toolbox``) when it is installed. For each
``*.ssp``: its SystemStructure.ssd parses with fmpy's SSD reader and every component's FMU
is inside the archive. Prints one line per check; exits 1 when any check failed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from harness.build.validate import validate_dist

__all__ = ["register"]


def _run(args) -> int:
    checks = validate_dist(Path(args.dist))
    for c in checks:
        print(c.line())
    failed = sum(not c.ok for c in checks)
    print(f"{len(checks) - failed} of {len(checks)} checks passed")
    return 1 if failed else 0


def register(sub) -> None:
    from harness.resources import DIST
    p = sub.add_parser("validate", help="validate every FMU in dist/ and smoke-run it",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dist", default=str(DIST), help="folder with the FMUs (default: %(default)s)")
    p.set_defaults(func=_run)


if __name__ == "__main__":
    sys.exit(_run(argparse.Namespace(dist=sys.argv[1] if len(sys.argv) > 1 else "dist")))
