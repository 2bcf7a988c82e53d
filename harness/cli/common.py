"""What every command shares: the usage error (one line, exit 2, before any work) and the checks
and notes around it."""
from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["UsageError", "check_out_dir", "say"]


class UsageError(ValueError):
    """A bad option, --out or FMU: one line, exit 2, before any work."""


def check_out_dir(out: Path, option: str = "--out") -> None:
    """UsageError unless ``out`` is a folder that exists or can be made, and can be written:
    an existing file, a path through a file or a folder without write permission is refused
    (before any work, rather than when the results are written)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out}: is a file, not a folder; give a folder (it is made "
                         f"if it does not exist)")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise UsageError(f"{option} {out}: {probe} is a file, so the folder cannot be made")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {out}: {probe} is not writable")


def say(line: str) -> None:
    """Print ``line`` as a note on stderr (what a command chose or assumed)."""
    print(f"note: {line}", file=sys.stderr)
