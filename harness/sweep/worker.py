"""Running one point on a worker: its scenario, its engine, its metrics, its row.

A point runs through :func:`harness.pipeline.run_one`, the call ``attractor-dob run`` makes for
each of its runs. A row (one per point and mode) holds the settings, the metrics that call gives
(every metric of :mod:`harness.report.metrics` and the learning window's, :data:`ROW_METRICS`; a row
alone has no ``estimate`` run beside it, so ``predictor_helps_from`` is NaN), the scored window
(``window_from``, ``window_to``, s), the wall time, the time inside the co-simulation
(``cosim_time``), the worker address, the GUIDs of the FMUs that ran, an ``auto``
mode's chosen embedding (JSON), a status (ok | diverged | failed | timeout) and the error.

A point that fails with an error a run can raise (:data:`POINT_ERRORS`: a bad value, a numerical
or FMU failure, a file that cannot be read) is a ``failed`` row with that error; any other
exception is a fault of the sweep's code and reaches the batch's Dask future, whose points the
client records as failed rows with it. A point with a time limit runs in a child process
(:mod:`harness.sweep.timeout`) that is stopped when the limit passes.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from functools import lru_cache
from pathlib import Path

from harness.report.metrics import METRIC_KEYS, WINDOW_KEYS
from harness.scenario.scenarios import load_scenario
from .expand import Task
from .spec import SweepError, toml_value

__all__ = ["run_point", "run_point_here", "run_points", "base_row", "POINT_ERRORS",
           "ROW_COLUMNS", "ROW_METRICS", "fmu_guids"]

#: the columns of a row before its settings and metrics (metrics are always last)
ROW_COLUMNS = ["key", "point", "mode", "status", "error", "wall_time", "cosim_time", "worker",
               "controller_guid", "plant_guid", "seed", "sample", "window_from", "window_to",
               "assignments", "auto_embedding"]
#: the metrics of a row: those of :mod:`harness.report.metrics`, then the learning window's
ROW_METRICS = list(METRIC_KEYS) + list(WINDOW_KEYS)


def _point_errors() -> tuple[type[BaseException], ...]:
    """What running a point can raise, as a result of the point: ValueError (ScenarioError,
    dobcore's ParameterError and InputError, DisturbanceError), ArithmeticError (dobcore's
    NumericalError, FloatingPointError), RuntimeError (CosimError, EngineError,
    AutoEmbeddingError, FmuBuildError), OSError (an FMU or file that cannot be read),
    MemoryError, and fmpy's FMICallException (an FMI call that returned an error)."""
    from fmpy.fmi1 import FMICallException
    return (ValueError, ArithmeticError, RuntimeError, OSError, MemoryError, FMICallException)


POINT_ERRORS = _point_errors()


def worker_address() -> str:
    """The Dask worker's address, or ``local-PID`` outside a worker."""
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):   # ValueError: "No worker found" (not in a task)
        return f"local-{os.getpid()}"


def base_row(task: Task) -> dict:
    """The row of ``task`` before it runs: status ``failed``, metrics NaN."""
    row = {"key": task.key, "point": task.point, "mode": task.mode, "status": "failed",
           "error": "", "wall_time": math.nan, "cosim_time": math.nan, "worker": "",
           "controller_guid": "", "plant_guid": "", "auto_embedding": "", "seed": task.seed, "sample": task.sample, "window_from": task.window[0],
           "window_to": task.window[1], "assignments": json.dumps(list(task.assignments))}
    row.update(task.settings)
    row.update({k: math.nan for k in ROW_METRICS})
    return row


def _scenario(task: Task):
    """The point's scenario with the task's mode only."""
    if task.scenario is not None:   # as expand() loaded it: the same as the line below
        return dataclasses.replace(task.scenario, modes=(task.mode,))
    return load_scenario(task.base, task.assignments + task.local_sets
                         + (f"scenario.modes={toml_value([task.mode])}",))


def _one_run(scenario):
    """The only run (a :class:`harness.scenario.runspec.RunSpec`) of a point's scenario."""
    runs = list(scenario.runs())
    if len(runs) != 1:
        raise SweepError(f"a sweep point must be one run, its scenario gives {len(runs)} "
                         f"(variants: {len(scenario.variants)}, modes: {len(scenario.modes)})")
    return runs[0]


@lru_cache(maxsize=8)
def fmu_guids(dist: str) -> dict:
    """``{"controller_guid", "plant_guid"}`` of the FMUs in ``dist`` (their modelDescription's
    guid), read once per folder and process."""
    from fmpy import read_model_description

    from harness.engine.select import FMU_NAMES
    controller, plant = (read_model_description(str(Path(dist) / n)).guid for n in FMU_NAMES)
    return {"controller_guid": controller, "plant_guid": plant}


class _Timed:
    """An engine whose :meth:`run` adds its wall time to ``seconds`` (``cosim_time``: the
    co-simulation alone, without the metrics ``run_one`` computes after it)."""

    def __init__(self, engine):
        self.engine, self.seconds = engine, 0.0

    def run(self, spec):
        t0 = time.perf_counter()
        try:
            return self.engine.run(spec)
        finally:
            self.seconds += time.perf_counter() - t0


def _score(task: Task, row: dict) -> None:
    """Run ``task`` through :func:`harness.pipeline.run_one`, the call of ``attractor-dob
    run`` (an ``auto`` mode runs its warm-up and selection first, on the same engine; the
    harness engine keeps one session per worker process: the FMUs are extracted once), and
    fill ``row`` with its metrics (the learning window's too), status, time and the GUIDs of
    the FMUs it ran."""
    from harness.engine import make_engine
    from harness.pipeline import run_one
    if task.engine == "harness":
        from harness.resources import DIST
        row.update(fmu_guids(str(task.dist or DIST)))
    spec = _one_run(_scenario(task))
    row["window_from"], row["window_to"] = float(spec.metrics_from), float(spec.t_end)
    engine = _Timed(make_engine(task.engine, task.dist))
    res, m = run_one(engine, spec)
    row["cosim_time"] = engine.seconds
    auto = m.pop("auto_embedding", None)
    if auto is not None:
        row["auto_embedding"] = json.dumps(auto, sort_keys=True, default=str)
    row.update(m)
    if res.error or m["diverged"]:
        row["status"] = "diverged"
        row["error"] = res.error or "diverged (short or non-finite record)"
    else:
        row["status"] = "ok"


def run_point_here(task: Task, worker: str | None = None) -> dict:
    """Run one (point, mode) in this process and return its row, whatever its time; an error
    of :data:`POINT_ERRORS` is a ``failed`` row with the error's name and message.
    ``worker``: the row's worker column (default :func:`worker_address`)."""
    t0 = time.perf_counter()
    row = base_row(task)
    row["worker"] = worker_address() if worker is None else worker
    try:
        _score(task, row)
    except POINT_ERRORS as exc:
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_time"] = time.perf_counter() - t0
    return row


def run_point(task: Task) -> dict:
    """Run one (point, mode) and return its row. With ``task.timeout`` the point runs in this
    worker's child process and a point over its time is a ``timeout`` row (the child is
    stopped and the next point gets a new one); without, it runs here."""
    if task.timeout:
        from .timeout import run_with_time_limit
        return run_with_time_limit(task)
    return run_point_here(task)


def run_points(tasks: list[Task], versions: dict | None = None) -> list[dict]:
    """Run a batch of points one after the other on this worker; one row each. ``versions``:
    the client's fingerprint, which this worker's must equal
    (:func:`harness.sweep.versions.require`); each shipped task is first given local paths
    (:func:`harness.sweep.ship.localize`)."""
    from .ship import localize
    if versions is not None:
        from .versions import require
        require(versions)
    return [run_point(localize(t)) for t in tasks]
