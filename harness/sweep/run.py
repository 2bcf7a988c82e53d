"""Running a sweep on Dask: the client, the batches, the rows as they arrive, the summary.

:func:`run_sweep` checks everything before any point runs (the spec, every point's scenario,
the FMUs, the output folder), submits the points to the workers in batches, writes each batch's
rows when it completes and returns a summary. A batch whose Dask task fails (a lost worker, an
error of the sweep's own code) gives a ``failed`` row per point with that error; the sweep goes
on.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from .expand import count_runs, expand
from .spec import DEFAULT_MAX_POINTS, SweepError, load_spec
from .table import ResultsTable, load_existing
from .worker import ROW_COLUMNS, ROW_METRICS, base_row, run_points

__all__ = ["SweepOptions", "run_sweep", "make_client", "batch_sizes"]


@dataclass(frozen=True)
class SweepOptions:
    """How :func:`run_sweep` runs a spec.

    ``scheduler``: an existing Dask scheduler's address (default: a LocalCluster of
    ``workers`` process workers, default one per CPU); ``client``: an existing
    ``distributed.Client`` (tests; not closed); ``resume``: keep the rows already in the output
    folder; ``max_points`` / ``limit``: refuse more runs than that, or with ``limit`` run the
    first ``max_points // modes`` points; ``max_new_points``: stop after that many new rows
    (simulates an interrupted sweep; in-flight points are cancelled); ``dist``: the folder with
    the FMUs for the harness engine (overrides the spec's ``sweep.dist``; default the repo's
    ``dist/``); ``batch``: points per Dask task (default :func:`batch_sizes`); ``plots``:
    write the figures and report.md; ``progress``: a progress bar."""

    scheduler: str | None = None
    workers: int | None = None
    resume: bool = False
    max_points: int = DEFAULT_MAX_POINTS
    client: object = None
    progress: bool = True
    max_new_points: int | None = None
    plots: bool = True
    dist: object = None
    batch: int | None = None
    limit: bool = False

    def __post_init__(self):
        b = self.batch
        if b is not None and (isinstance(b, bool) or not isinstance(b, int) or b < 1):
            raise SweepError(f"--batch {b!r}: a whole number of points per task >= 1")


def make_client(scheduler: str | None = None, workers: int | None = None,
                connect_timeout: float = 3.0):
    """A Dask client: a LocalCluster of process workers, or an existing scheduler."""
    from distributed import Client, LocalCluster
    if scheduler:
        if "://" not in scheduler:
            raise SweepError(f"--scheduler {scheduler!r}: an address like tcp://host:port")
        try:
            return Client(scheduler, timeout=connect_timeout)
        except OSError as exc:   # distributed's connect timeout is an OSError too
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler} within "
                             f"{connect_timeout:g} s: {type(exc).__name__}: {exc}") from None
    import dask
    n = workers or max(1, os.cpu_count() or 1)
    # Dask's statistical profiler samples each worker's stacks every 10 ms, which slows the
    # co-simulations (measured on 2 cores, 1 worker: 12 points as one task 3.9 s with it,
    # 2.7..2.9 s without; a 24-point sweep 7.5 s with it, 6.5 s without, medians of 3); the
    # task stream and the rest of the dashboard keep working
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=":0")
    return Client(cluster)


def batch_sizes(n_points: int, n_workers: int, most: int = 16) -> list[int]:
    """Points per Dask task when the caller does not say (guided self-scheduling): each task
    takes about a quarter of a worker's share of what is left, at most ``most`` points and at
    least one, so the tasks shrink toward the end and the workers finish together.

    A task costs the scheduler a few milliseconds, which a batch shares (measured: with one
    point a task, 24 points of 28 ms each took 71% more wall time on one worker than alone); a
    last task of many points would leave the other workers idle while it runs (with fixed
    batches of 12, the overhead with 2 workers ranged over 7..19%).

    >>> batch_sizes(96, 2)[:4], sum(batch_sizes(96, 2)), batch_sizes(96, 2)[-3:]
    ([12, 11, 10, 8], 96, [1, 1, 1])
    """
    sizes, left, w = [], int(n_points), max(1, int(n_workers))
    while left > 0:
        size = max(1, min(most, -(-left // (4 * w))))
        sizes.append(size)
        left -= size
    return sizes


def not_ok(rows: list[dict]) -> dict:
    """The rows that are not ok: ``{"count", "of", "by_status": {status: n}, "example"}``;
    the example (None when every row is ok) is the first row of the most frequent kind of
    error (the text before its first ':', e.g. the exception's name: the rest often differs
    from row to row, e.g. by a temporary path): ``{point, mode, status, error, kind,
    same_kind}``."""
    bad = [r for r in rows if r.get("status") != "ok"]
    by_status: dict = {}
    kinds: dict = {}
    for r in bad:
        by_status[r.get("status")] = by_status.get(r.get("status"), 0) + 1
        err = r.get("error") if isinstance(r.get("error"), str) else ""
        kinds.setdefault(err.split(":", 1)[0].strip(), []).append(r)
    example = None
    if bad:
        kind, rs = max(kinds.items(), key=lambda kv: len(kv[1]))
        err = rs[0].get("error")
        example = {"point": rs[0].get("point"), "mode": rs[0].get("mode"),
                   "status": rs[0].get("status"), "error": err if isinstance(err, str) else "",
                   "kind": kind, "same_kind": len(rs)}
    return {"count": len(bad), "of": len(rows), "by_status": by_status, "example": example}


def check_fmus(dist: str) -> None:
    """SweepError unless the FMUs the harness engine needs are in ``dist`` and are readable FMU
    archives (:func:`harness.engine.select.check_fmus`, the check of ``attractor-dob run``)."""
    from harness.engine.select import check_fmus as check
    from harness.engine.ssp_runners import EngineError
    try:
        check(Path(dist), "harness", hint='or --dist DIR, or sweep.engine = "reference"')
    except EngineError as exc:
        raise SweepError(str(exc)) from None


def _prepare(spec_path, opts: SweepOptions):
    """``(spec, tasks)``: the spec with the FMU folder resolved, every point checked, then the
    FMUs."""
    spec = load_spec(spec_path)
    if opts.dist is not None:
        spec = dataclasses.replace(spec, dist=str(opts.dist))
    if spec.engine == "harness":   # read (and shipped) from an absolute folder
        from harness.resources import DIST
        spec = dataclasses.replace(spec, dist=str(Path(spec.dist or DIST).resolve()))
    tasks = expand(spec, opts.max_points, limit=opts.limit)
    if spec.engine == "harness":
        check_fmus(spec.dist)
    return spec, tasks


def _kept_rows(out: Path, tasks, resume: bool, notes: list) -> list[dict]:
    """The rows of an earlier run that this one keeps (``--resume``), of this spec's tasks."""
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out}: not a folder")
    if not resume and (out / "results.csv").exists():
        raise SweepError(f"{out / 'results.csv'} exists: pass --resume to continue it, or "
                         f"choose another --out")
    existing = load_existing(out, notes) if resume else []
    wanted = {t.key for t in tasks}
    return [r for r in existing if r["key"] in wanted]


def _batches(todo, batch: int | None, n_workers: int):
    """The tasks cut into batches; with the largest batch size."""
    sizes = [batch] * -(-len(todo) // batch) if batch else batch_sizes(len(todo), n_workers)
    out, start = [], 0
    for size in sizes:
        if start < len(todo):
            out.append(todo[start:start + size])
        start += size
    return out, max(sizes, default=1)


def _rows_of(fut, tasks) -> list[dict]:
    """The rows a finished batch gave; when its Dask task failed, a ``failed`` row per point
    with the task's error (``fut.exception()``: what the worker raised, or KilledWorker)."""
    if fut.status == "finished":
        return fut.result()
    exc = fut.exception() if fut.status == "error" else None
    reason = (f"{type(exc).__name__}: {exc}" if exc is not None else
              f"the Dask task of this point's batch ended as {fut.status!r}")
    rows = []
    for task in tasks:
        row = base_row(task)
        row["error"] = reason
        rows.append(row)
    return rows


class _Progress:
    """Counts of the new rows, a progress bar, and the stop after ``max_new_points``."""

    def __init__(self, total: int, opts: SweepOptions):
        from tqdm import tqdm
        self.bar = tqdm(total=total, desc="sweep", unit="pt", disable=not opts.progress)
        self.most = opts.max_new_points
        self.new = self.failed = 0
        self.interrupted = False
        self.first = math.nan   # perf_counter() when the first row arrived

    def add(self, row: dict) -> bool:
        """Count ``row``; whether the sweep must stop now."""
        if not self.new:
            self.first = time.perf_counter()
        self.new += 1
        self.failed += row["status"] != "ok"
        self.bar.update(1)
        self.bar.set_postfix(failed=self.failed, refresh=False)
        self.interrupted = self.most is not None and self.new >= self.most
        return self.interrupted


def _run_batches(client, todo, table: ResultsTable, opts: SweepOptions,
                 versions: dict) -> tuple[_Progress, int]:
    """Submit the batches (each checks its worker's ``versions``), write the rows as batches
    complete; ``(progress, batch size)``."""
    from distributed import as_completed
    n_workers = len(client.scheduler_info().get("workers", {}))
    batches, size = _batches(todo, opts.batch, n_workers)
    run_id = uuid.uuid4().hex[:8]
    futures = [client.submit(run_points, b, versions, key=f"sweep-{b[0].key}-{len(b)}-{run_id}",
                             pure=False) for b in batches]
    by_future = dict(zip(futures, batches))
    prog = _Progress(len(todo), opts)
    for fut in as_completed(futures):
        for row in _rows_of(fut, by_future[fut]):
            table.add(row)
            if prog.add(row):
                break
        if prog.interrupted:
            client.cancel([f for f in futures if not f.done()])
            break
    prog.bar.close()
    return prog, size


def _close(client, own: bool) -> None:
    if own:
        cluster = getattr(client, "cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()


def _summary(spec, tasks, todo, table, prog, size, elapsed, max_points, out) -> dict:
    new_rows = table.rows[len(table.rows) - prog.new:]
    summary = {"rows": len(table.rows), "new": prog.new, "skipped": len(tasks) - len(todo),
               "failed_new": prog.failed, "elapsed": elapsed,
               "rate": prog.new / elapsed if elapsed > 0 else math.nan, "batch": size,
               "interrupted": prog.interrupted, "out": str(out),
               "window": sorted({t.window for t in tasks}),
               "not_ok_new": not_ok(new_rows), "not_ok_all": not_ok(table.rows)}
    n_points, n_runs = count_runs(spec)
    if len(tasks) < n_runs:   # --max-points limited the sweep
        summary["limited"] = {"runs": n_runs, "points": n_points, "ran_runs": len(tasks),
                              "ran_points": len({t.point for t in tasks}),
                              "max_points": max_points}
    return summary


def _ship(client, bundle) -> str:
    """Register the sweep's files with the scheduler (:class:`harness.sweep.ship.ShipFiles`;
    every worker stores them before this returns); the plugin's name."""
    from .ship import ShipFiles
    plugin = ShipFiles(bundle)
    client.register_plugin(plugin, name=plugin.name)
    return plugin.name


def _unship(client, name: str | None) -> None:
    """Drop the plugin from the scheduler (the workers keep their cached files)."""
    if name is not None and client.status == "running":
        try:
            client.unregister_worker_plugin(name)
        except (ValueError, OSError):   # already gone, or the scheduler is
            pass


def run_sweep(spec_path, out, options: SweepOptions | None = None, **keywords) -> dict:
    """Run a sweep; return a summary dict. Everything is checked before any point runs: the
    spec, every point, the FMUs, the output folder, then every worker's versions against the
    client's (:func:`harness.sweep.versions.check_cluster`); then the files the points need
    are shipped to the workers (:mod:`harness.sweep.ship`) and the points submitted.

    ``options``: a :class:`SweepOptions`, or its fields as keywords (``run_sweep(spec, out,
    client=c, resume=True)``). The summary: ``rows``, ``new``, ``skipped``, ``failed_new``,
    ``elapsed`` (s, from the version check to the last row), ``first_row`` (s from the same
    start to the first row), ``shipped`` (bytes), ``rate`` (rows/s), ``batch``,
    ``interrupted``, ``out``, ``window`` (the scored windows ``(metrics_from, t_end)`` in s),
    ``not_ok_new`` / ``not_ok_all`` (:func:`not_ok`), ``notes``, and ``limited`` /
    ``figures`` when they apply."""
    from .ship import collect
    from .versions import check_cluster, fingerprint
    if options is not None and keywords:
        raise TypeError("run_sweep: give a SweepOptions or keywords, not both")
    opts = options or SweepOptions(**keywords)
    spec, tasks = _prepare(spec_path, opts)  # every point checked first, then the FMUs
    out = Path(out)
    notes: list[str] = []
    existing = _kept_rows(out, tasks, opts.resume, notes)
    done = {r["key"] for r in existing}
    bundle, todo = collect([t for t in tasks if t.key not in done], spec.dist)
    settings_cols = list(dict.fromkeys(k for t in tasks for k in t.settings))
    columns = ROW_COLUMNS + settings_cols + ROW_METRICS
    own = opts.client is None
    client = make_client(opts.scheduler, opts.workers) if own else opts.client
    plugin = table = None
    try:
        t_start = time.perf_counter()
        versions = fingerprint()
        check_cluster(client, versions)
        out.mkdir(parents=True, exist_ok=True)
        table = ResultsTable(out, columns, existing)
        plugin = _ship(client, bundle) if todo else None
        prog, size = _run_batches(client, todo, table, opts, versions)
    finally:
        if table is not None:
            table.close()
        _unship(client, plugin)
        _close(client, own)
    summary = _summary(spec, tasks, todo, table, prog, size, time.perf_counter() - t_start,
                       opts.max_points, out)
    summary.update(notes=notes, shipped=bundle.size, first_row=prog.first - t_start)
    if opts.plots and not prog.interrupted:
        from harness.sweep.report import write_plots_and_report
        summary["figures"] = write_plots_and_report(spec, table.frame(), out, summary)
    return summary
