"""Command line of the project: ``attractor-dob <subcommand>``.

Each subcommand lives in its own module exposing ``register(subparsers)``; this module only
collects them, so adding a subcommand never touches the others.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

__all__ = ["main", "build_parser"]

#: Modules that provide subcommands, in the order ``--help`` lists them.
SUBCOMMAND_MODULES = [
    "harness.cli.build",
    "harness.cli.run",
    "harness.cli.validate",
    "harness.cli.embed",
    "harness.cli.sweep",
    "harness.cli.check",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="attractor-dob",
        description=(
            "Disturbance observer with a reconstructed-attractor disturbance predictor: "
            "build the FMUs, co-simulate the paper's scenarios, sweep, and choose embeddings."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


#: set to 1 to see the traceback of an unexpected error instead of its one-line summary
TRACEBACK_ENV = "ATTRACTOR_DOB_TRACEBACK"


def main(argv: list[str] | None = None) -> int:
    """Run a subcommand. A subcommand reports the errors it expects itself (one line, exit 2);
    anything else it raises is a bug or an environment problem: one line naming the exception
    and where it was raised, exit 1 (the traceback with ATTRACTOR_DOB_TRACEBACK=1)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the one place an unexpected error is reported
        if os.environ.get(TRACEBACK_ENV):
            raise
        where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        at = f" (at {os.path.basename(where.filename)}:{where.lineno})" if where else ""
        msg = " ".join(str(exc).split())
        print(f"attractor-dob {args.command}: unexpected error: {type(exc).__name__}: "
              f"{msg[:400]}{at}; {TRACEBACK_ENV}=1 shows the traceback", file=sys.stderr)
        return 1

