"""Benchmark of a sweep on a real cluster, shipping included: rows/s with 1 and 2 worker
processes, the first point's latency, and the same against another commit's code
(``--before``, e.g. the shared-filesystem sweep that handed the workers paths).

    python -m harness.bench.bench_sweep_cluster [--dist DIR] [--points 48] [--t-end 60]
                                                [--repeats 3] [--before COMMIT]

One measurement: a ``dask scheduler`` process, then for 1 and then 2 workers: that many fresh
``dask worker`` processes (``--nthreads 1``, no nanny, an empty local directory, Dask's
profiler off as docs/use/sweeps-on-dask.md advises), registered before the clock starts, and one
``run_sweep(spec, scheduler=...)`` of ``--points`` points (the paper scenario's attractor mode,
``--t-end`` s simulated, a different DOB cutoff per point, the harness engine on the FMUs of
``--dist``). The wall time counts from the call to its return: the version check, shipping
the FMUs and the scenario to each worker, the FMUs' extraction and first instantiation on each
worker, every point, the table. ``first point``: the wall time of a sweep of one point on a
fresh worker (the version check, the shipping, the extraction and first instantiation, one
point, the table), measured before the two others.

With ``--before COMMIT`` each repeat also runs the measurement on that commit's harness (``git
archive`` into a temporary folder, the checkout's compiled extensions copied beside their
sources, first on PYTHONPATH for the client and the workers), alternating with this code, so
that the machine's load drifts alike over both. Medians over the repeats; ratios per repeat.

Each worker runs in a session of its own (``setsid``), as a worker started on its own machine
does; ``--same-session`` starts them in the benchmark's. It matters on a shared machine: with
Linux's autogroup scheduling (``/proc/sys/kernel/sched_autogroup_enabled``) the processes of one
session share one session's part of the CPU, so while other sessions keep the cores busy, two
workers of one session get about what one would.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve()
REPO = HERE.parents[2]


def _spec_text(points: int, t_end: float) -> str:
    cutoffs = ", ".join(f"{60.0 + 2.0 * i:.1f}" for i in range(points))
    return (f'[sweep]\nbase = "paper"\nmodes = ["attractor"]\nengine = "harness"\n'
            f'window = [{t_end / 2}, {t_end}]\n[grid]\n"controller.dob_cutoff" = [{cutoffs}]\n')


def wait_until(cond, timeout: float, what: str):
    """``cond()``'s first true value, polled every 50 ms; TimeoutError after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(0.05)
    raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")


def _dask(*args) -> list[str]:
    return [str(Path(sys.executable).parent / "dask"), *args]


def start_scheduler(folder: Path):
    """A ``dask scheduler`` process on 127.0.0.1 (a free port): ``(process, address)``."""
    file = Path(folder) / "scheduler.json"
    proc = subprocess.Popen(_dask("scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--no-dashboard", "--scheduler-file", str(file)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    address = wait_until(lambda: file.is_file() and json.loads(file.read_text() or "{}")
                         .get("address"), 60, "the scheduler")
    return proc, address


def start_worker(address: str, local: Path, *, prefix=(), env=None, name: str | None = None,
                 stderr=subprocess.DEVNULL, new_session: bool = False):
    """A ``dask worker`` process of one thread, no nanny (killed, it stays dead), in its own
    local directory ``local`` (also its working folder), under the command ``prefix``;
    ``new_session``: in a session of its own (``setsid``), as a worker started on its own
    machine is."""
    named = ["--name", name] if name else []
    return subprocess.Popen(
        [*prefix, *_dask("worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                         "--local-directory", str(local), *named)],
        cwd=local, env=env, stdout=subprocess.DEVNULL, stderr=stderr,
        start_new_session=new_session)


def _start_workers(address: str, n: int, root: Path, client) -> list:
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")
    own = os.environ.get("ADOB_BENCH_SAME_SESSION") != "1"
    procs = [start_worker(address, Path(tempfile.mkdtemp(prefix=f"w{i}-", dir=root)), env=env,
                          new_session=own) for i in range(n)]
    wait_until(lambda: len(client.scheduler_info(n_workers=-1)["workers"]) == n, 120,
               f"{n} workers")
    return procs


def _stop(procs) -> None:
    for p in procs:
        p.kill()
        p.wait()


def _timed_sweep(spec: Path, out: Path, address: str, dist: str) -> dict:
    """One run_sweep on the cluster: wall time (s), rows, whether the rows name the GUIDs."""
    from harness.sweep import run_sweep
    t0 = time.perf_counter()
    s = run_sweep(spec, out, scheduler=address, progress=False, plots=False, dist=dist)
    wall = time.perf_counter() - t0
    if s["new"] != s["rows"] or s["failed_new"]:
        raise RuntimeError(f"the sweep did not run every point ok: {s}")
    guids = "controller_guid" in (out / "results.csv").read_text().partition("\n")[0].split(",")
    return {"wall": wall, "rows": s["rows"], "guid_columns": guids}


def _on_fresh_workers(n: int, spec: Path, out: Path, address: str, dist: str, root: Path,
                      client) -> dict:
    procs = _start_workers(address, n, root, client)
    try:
        return _timed_sweep(spec, out, address, dist)
    finally:
        _stop(procs)
        wait_until(lambda: not client.scheduler_info(n_workers=-1)["workers"], 60,
                   "the workers to leave")


def measure(dist: str, points: int, t_end: float) -> dict:
    """``{"first": s, 1: {"wall", "rows", ...}, 2: {...}}``: a one-point sweep on a fresh
    worker, then the sweep on 1 and on 2 fresh workers, on one scheduler."""
    from distributed import Client
    root = Path(tempfile.mkdtemp(prefix="adob-bench-cluster-"))
    (root / "one.toml").write_text(_spec_text(1, t_end))
    (root / "spec.toml").write_text(_spec_text(points, t_end))
    sched, address = start_scheduler(root)
    try:
        with Client(address) as client:
            out = {"first": _on_fresh_workers(1, root / "one.toml", root / "one", address, dist,
                                              root, client)["wall"]}
            for n in (1, 2):
                out[n] = _on_fresh_workers(n, root / "spec.toml", root / f"out{n}", address,
                                           dist, root, client)
    finally:
        sched.kill()
        sched.wait()
        shutil.rmtree(root, ignore_errors=True)
    return out


def _snapshot(commit: str, root: Path) -> Path:
    """``commit``'s tree in ``root/src`` with this checkout's compiled extensions copied in."""
    src = root / "src"
    src.mkdir()
    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    for so in [*REPO.glob("harness/_cosim*.so"), *REPO.glob("fmu_src/dobcore/_ckernel*.so")]:
        shutil.copy2(so, src / so.relative_to(REPO))
    return src


def _measure_in(code: Path | None, args) -> dict:
    """:func:`measure` in a process of its own, on ``code``'s harness (None: this checkout)."""
    env = dict(os.environ)
    if code is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(code), str(code / "fmu_src"),
                                             env.get("PYTHONPATH", "")])
    res = subprocess.run([sys.executable, str(HERE), "--measure", "--dist", args.dist,
                          "--points", str(args.points), "--t-end", str(args.t_end)],
                         env=env, check=True, capture_output=True, text=True)
    doc = json.loads(res.stdout.splitlines()[-1])
    where = doc.pop("harness")
    if code is not None and not str(where).startswith(str(code)):
        raise RuntimeError(f"the measurement of {code or 'this checkout'} imported {where}")
    return {(k if k == "first" else int(k)): v for k, v in doc.items()}


def _line(label: str, runs: list[dict], n: int) -> str:
    med = statistics.median
    walls = [r[n]["wall"] for r in runs]
    return (f"{label:>24} {n:7d} {med(walls):9.2f} {runs[0][n]['rows'] / med(walls):8.2f}  walls "
            + ", ".join(f"{w:.2f}" for w in walls))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dist", help="folder with the built FMUs (default: the checkout's dist/)")
    ap.add_argument("--points", type=int, default=48)
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--before", metavar="COMMIT", help="also measure that commit's code")
    ap.add_argument("--same-session", action="store_true",
                    help="start the workers in the benchmark's session (default: each in its own)")
    ap.add_argument("--measure", action="store_true", help="one measurement, printed as JSON "
                    "(used by the benchmark itself, in a process of its own)")
    args = ap.parse_args(argv)
    if args.dist is None:
        from harness.resources import DIST
        args.dist = str(DIST)
    args.dist = str(Path(args.dist).resolve())
    if args.measure:
        import harness
        print(json.dumps({"harness": harness.__file__,
                          **measure(args.dist, args.points, args.t_end)}))
        return 0
    if args.same_session:
        os.environ["ADOB_BENCH_SAME_SESSION"] = "1"   # for the measuring processes
    runs: dict[str, list] = {"this code": [], f"{args.before}": []} if args.before else {"this code": []}
    with tempfile.TemporaryDirectory(prefix="adob-bench-before-") as tmp:
        before = _snapshot(args.before, Path(tmp)) if args.before else None
        for _ in range(args.repeats):
            if before is not None:
                runs[args.before].append(_measure_in(before, args))
            runs["this code"].append(_measure_in(None, args))
    load = os.getloadavg()
    sessions = "the benchmark's session" if args.same_session else "each in a session of its own"
    print(f"paper scenario, mode attractor, {args.t_end:g} s simulated per point, {args.points} "
          f"points, harness engine; fresh dask worker processes (1 thread, no nanny, profiler "
          f"off, {sessions}) on a dask scheduler, 127.0.0.1; {args.repeats} repeats, medians; machine: "
          f"{os.cpu_count()} cores, load average after the run {load[0]:.1f} / {load[1]:.1f} / "
          f"{load[2]:.1f} (1 / 5 / 15 min)")
    print(f"{'code':>24} {'workers':>7} {'wall [s]':>9} {'rows/s':>8}")
    for label, rs in runs.items():
        for n in (1, 2):
            print(_line(label, rs, n))
    for label, rs in runs.items():
        firsts = [r["first"] for r in rs]
        print(f"{label}: first point (a one-point sweep on a fresh worker) "
              f"{statistics.median(firsts):.2f} s, per repeat " + ", ".join(f"{f:.2f}" for f in firsts))
    for label, rs in runs.items():
        print(f"{label}: rows name the FMUs' GUIDs: {sorted({r[n]['guid_columns'] for r in rs for n in (1, 2)})}")
        ratios = [r[2]["rows"] / r[2]["wall"] / (r[1]["rows"] / r[1]["wall"]) for r in rs]
        print(f"{label}: rows/s 2 workers / 1 worker, per repeat: "
              + ", ".join(f"{x:.2f}x" for x in ratios) + f" (median {statistics.median(ratios):.2f}x)")
    if args.before:
        for n in (1, 2):
            ratios = [a[n]["wall"] / b[n]["wall"] for a, b in zip(runs["this code"], runs[args.before])]
            print(f"{n} worker{'s' * (n > 1)}: wall this code / {args.before}, per repeat: "
                  + ", ".join(f"{x:.2f}" for x in ratios) + f" (median {statistics.median(ratios):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
