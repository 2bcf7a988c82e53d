"""Parameter sweeps and Monte Carlo studies of a scenario, run on Dask.

One concept a module:

- :mod:`.spec`: the spec file, parsed and checked (every problem reported at once);
- :mod:`.expand`: its points (grid x draws), one :class:`Task` per point and mode, with keys
  and counts;
- :mod:`.worker`: running one point (its engine, its metrics, its row);
- :mod:`.timeout`: a point's wall-clock limit (a child process, killed when it passes);
- :mod:`.table`: results.csv / results.parquet, written as rows arrive and read back on
  ``--resume``;
- :mod:`.ship`: the files the points need (FMUs, base scenario, named files), shipped to every
  worker by content and turned into local paths there;
- :mod:`.versions`: what the rows depend on, and the refusal of workers that differ;
- :mod:`.run`: the Dask client and :func:`run_sweep`.

The spec format, with a spec to copy: docs/use/sweeps.md. Rows (one per point and mode) hold the
settings, the metrics ``harness.pipeline.run_one`` gives (those of ``attractor-dob run``), the
GUIDs of the FMUs, the scored window (``window_from``,
``window_to``), the wall time, the worker address, a status (ok | diverged | failed | timeout)
and the error message.
"""
from __future__ import annotations

from .expand import Task, count_runs, expand, point_key
from .run import SweepOptions, batch_sizes, make_client, run_sweep
from .spec import DEFAULT_MAX_POINTS, ENGINES, STATUSES, SweepError, SweepSpec, load_spec, toml_value
from .table import ResultsTable, load_existing, read_results_csv
from .worker import run_point, run_points

__all__ = ["SweepError", "SweepSpec", "SweepOptions", "Task", "load_spec", "expand", "count_runs",
           "point_key", "run_sweep", "run_point", "run_points", "make_client", "batch_sizes",
           "toml_value", "ResultsTable", "load_existing", "read_results_csv",
           "DEFAULT_MAX_POINTS", "ENGINES", "STATUSES"]

# the names the tests used when this was one module (harness/sweep.py)
_toml_value = toml_value
_Table = ResultsTable
_load_existing = load_existing
