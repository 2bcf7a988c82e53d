"""A point's wall-clock limit (``sweep.timeout``): the point runs in a child process that is
killed when the limit passes.

Each Dask worker process keeps one child Python process (``python -m harness.sweep.timeout``)
that runs the points with a limit one at a time (:func:`harness.sweep.worker.run_point_here`)
and keeps its imports and its FMU session between them. The worker sends a point through a pipe
and waits at most ``timeout`` s for its row; when none has come by then, it kills the child
(SIGKILL: a co-simulation stuck inside an FMU call stops too), removes the child's temporary
folder (the FMUs it extracted), records the point as a ``timeout`` row and starts a new child
for the next point. A child that dies while it runs a point (a crash inside an FMU) gives a
``failed`` row with its exit status; the worker itself is not affected.

The limit counts from the point's hand-over to its row: the scenario's loading and the run, as
in the worker (the child's own start-up and imports are not counted). POSIX only (pipes passed
as file descriptors).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from multiprocessing.connection import Connection

from .expand import Task

__all__ = ["PointProcess", "run_with_time_limit", "START_TIMEOUT"]

#: seconds a new child may take to start and import the harness before a point is a failure
START_TIMEOUT = 120.0


class PointProcess:
    """A child Python process that runs points sent to it, one at a time (see the module)."""

    def __init__(self, start_timeout: float = START_TIMEOUT):
        self.tmp = tempfile.mkdtemp(prefix="adob-sweep-point-")
        task_r, task_w = os.pipe()
        row_r, row_w = os.pipe()
        env = dict(os.environ, TMPDIR=self.tmp,
                   PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "harness.sweep.timeout", str(task_r), str(row_w)],
            pass_fds=(task_r, row_w), env=env, stdin=subprocess.DEVNULL)
        os.close(task_r)
        os.close(row_w)
        self._send = Connection(task_w, readable=False)
        self._recv = Connection(row_r, writable=False)
        self.started = self._recv.poll(start_timeout) and self._ready()

    def _ready(self) -> bool:
        try:
            return self._recv.recv() == "ready"
        except EOFError:
            return False

    def alive(self) -> bool:
        return self.started and self.proc.poll() is None

    def run(self, task: Task, timeout: float):
        """``("row", row)``, ``("timeout", None)`` or ``("died", exit status)``."""
        try:
            self._send.send(task)
        except BrokenPipeError:
            return "died", self.stop()
        if not self._recv.poll(timeout):
            self.stop()
            return "timeout", None
        try:
            return "row", self._recv.recv()
        except EOFError:
            return "died", self.stop()

    def stop(self):
        """Kill the child (if still running), close the pipes, remove its temporary folder;
        return its exit status."""
        if self.proc.poll() is None:
            self.proc.kill()
        code = self.proc.wait()
        self._send.close()
        self._recv.close()
        shutil.rmtree(self.tmp, ignore_errors=True)
        return code


#: this worker process's child (created on the first point with a limit)
_CHILD: list[PointProcess] = []


def _child() -> PointProcess | None:
    if _CHILD and _CHILD[0].alive():
        return _CHILD[0]
    if _CHILD:
        _CHILD.pop().stop()
    p = PointProcess()
    if not p.started:
        p.stop()
        return None
    _CHILD.append(p)
    return p


def run_with_time_limit(task: Task) -> dict:
    """The row of ``task`` run in this worker's child process within ``task.timeout`` s."""
    from .worker import base_row, worker_address
    child = _child()
    t0 = time.perf_counter()   # a new child's start is not the point's time
    if child is None:
        kind, value = "died", None
    else:
        kind, value = child.run(task, task.timeout)
    if kind == "row":
        value["worker"] = worker_address()
        return value
    _CHILD.clear()
    row = base_row(task)
    row["worker"] = worker_address()
    row["wall_time"] = time.perf_counter() - t0
    if kind == "timeout":
        row["status"] = "timeout"
        row["error"] = (f"timeout after {task.timeout:g} s: the point ran longer than "
                        f"sweep.timeout and its process was stopped")
    elif child is None:
        row["error"] = (f"the point's process did not start within {START_TIMEOUT:g} s "
                        f"(its errors are on the worker's stderr)")
    else:
        row["error"] = (f"the point's process ended while it ran the point (exit status "
                        f"{value}; a negative status is the signal that stopped it)")
    return row


#: what a point imports on its first run (the loops, the metrics, the FMU master)
_WARM = ("dobcore.fmu.variables", "harness.report.metrics", "harness.engine.reference", "harness.engine.master",
         "harness.engine.auto", "harness.engine", "harness.scenario.runspec")


def _watch_parent(parent: int) -> None:
    """End this child when the worker that started it is gone."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def _serve(task_fd: int, row_fd: int) -> None:
    import importlib

    from .worker import run_point_here
    for name in _WARM:   # imported before "ready": not counted in a point's time
        importlib.import_module(name)
    tasks, rows = Connection(task_fd, writable=False), Connection(row_fd, readable=False)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    rows.send("ready")
    while True:
        try:
            task = tasks.recv()
        except EOFError:
            return
        rows.send(run_point_here(task, worker=""))   # the worker writes its own address


if __name__ == "__main__":
    _serve(int(sys.argv[1]), int(sys.argv[2]))
