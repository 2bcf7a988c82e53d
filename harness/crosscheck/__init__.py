"""Reference results for every FMU, and the check a user's CI runs against them.

A tool that runs our FMUs (a user's own master, an FMI importer, a CI job) has something to
compare its numbers with: for each model a folder in the layout of the FMI cross-check rules
(the input CSV, the reference result CSV, the options file with start, stop, step and tolerance,
a short ReadMe), made by the harness and kept in the repo (:data:`REFERENCE_DIR`).

- :mod:`harness.crosscheck.table`: the CSV files (a ``time`` column, then one column per signal);
- :mod:`harness.crosscheck.tube`: the comparison (a tolerance band around the reference, the
  result interpolated on the reference's grid);
- :mod:`harness.crosscheck.models`: the three models and how each reference is made;
- :mod:`harness.crosscheck.generate`: writes the folders (``attractor-dob reference``).

``attractor-dob check RESULT.csv --model NAME`` (:mod:`harness.cli.check`) prints the signals
that leave the band and where, and exits 1 when one does.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["REFERENCE_DIR"]

#: the checked-in reference folders, one per model (``<REFERENCE_DIR>/<Model>/``)
REFERENCE_DIR = Path(__file__).resolve().parent / "references"
