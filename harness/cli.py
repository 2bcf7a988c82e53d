"""Command line of the project: ``attractor-dob <subcommand>``.

Each subcommand lives in its own module exposing ``register(subparsers)``; this module only
collects them, so adding a subcommand never touches the others.
"""
from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "build_parser"]

#: Modules that provide subcommands, in the order ``--help`` lists them.
SUBCOMMAND_MODULES = [
    "harness.cmd_build",
    "harness.cmd_run",
    "harness.cmd_validate",
    "harness.cmd_embed",
    "harness.cmd_sweep",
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
