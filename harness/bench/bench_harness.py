"""Benchmark of the co-simulation harness: wall time and real-time factor per mode against the
plain-Python reference loop in the same run, and the master's per-step overhead.

    python -m harness.bench.bench_harness [--dist DIR] [--t-end 60] [--t-end-1ms 10] [--modes ...]

Builds the FMUs into a temporary folder unless ``--dist`` names a folder that has them.
Real-time factor = simulated time / wall time (> 1: faster than real time). The overhead is
everything the master does per communication step except the two fmi2DoStep calls (getting
and setting values, recording, the loop), measured by timing the doStep calls inside a run
(timer cost subtracted), as a fraction of the mean step.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dobcore.fmu_variables import params_from_values
from harness.master import CosimSession
from harness.reference_loop import run_reference_loop
from harness.scenarios import load_scenario, plant_params


def _timed(fn, acc):
    pc = time.perf_counter

    def wrapper(*args):
        t0 = pc()
        st = fn(*args)
        acc[0] += pc() - t0
        return st
    return wrapper


def _timer_cost(n=200_000):
    acc = [0.0]
    w = _timed(lambda *a: 0, acc)
    t0 = time.perf_counter()
    for _ in range(n):
        w(1, 2, 3, 4)
    total = time.perf_counter() - t0
    return (total - acc[0]) / n  # per call, outside the timed region


def overhead(session, ctrl, plant, sc, t_end):
    """(mean step, overhead per step, of which the controller's get/set calls, initialisation),
    all in s, of a Gauss-Seidel run; the step is the loop's wall time (instantiation and
    initialisation excluded) per step. The controller's fmi2Get/SetReal and fmi2GetBoolean go
    through pythonfmu into Python, so they are timed apart from the master's own work."""
    step_acc, io_acc = [0.0], [0.0]
    wrapped = [(session.plant, "fmi2DoStep", step_acc), (session.controller, "fmi2DoStep", step_acc)]
    wrapped += [(session.controller, n, io_acc) for n in ("fmi2SetReal", "fmi2GetReal", "fmi2GetBoolean")]
    raw = [(f, n, f.fn[n]) for f, n, _ in wrapped]
    n_io = 3  # timed controller get/set calls per step (set inputs, get outputs, get ready)
    try:
        for f, n, acc in wrapped:
            f.fn[n] = _timed(f.fn[n], acc)
        session.run(ctrl, plant, t_end=t_end, x0=sc.x0, solver_step=sc.solver_step)
    finally:
        for f, n, fn in raw:
            f.fn[n] = fn
    tm = session.last_timing
    steps = tm["comm_steps"]
    wall = tm["loop_s"]
    timer = _timer_cost()
    per_step = wall / steps - (2 + n_io) * timer
    io = io_acc[0] / steps
    over = (wall - step_acc[0]) / steps - (2 + n_io) * timer
    return per_step, over, io, tm["init_s"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dist", help="folder with the built FMUs (default: build into a temp folder)")
    ap.add_argument("--t-end", type=float, default=60.0, help="simulated time at Ts = 10 ms [s]")
    ap.add_argument("--t-end-1ms", type=float, default=10.0, help="simulated time at Ts = 1 ms [s]")
    ap.add_argument("--modes", nargs="*", help="modes (default: the paper scenario's)")
    args = ap.parse_args(argv)

    tmp = None
    dist = Path(args.dist) if args.dist else None
    if dist is None:
        from harness.cmd_build import build_all
        tmp = tempfile.TemporaryDirectory(prefix="adob-bench-")
        dist = Path(tmp.name)
        build_all(dist, quiet=True)
    sc = load_scenario("paper")
    runs = [(m, c, p) for _, m, c, p in sc.runs() if not args.modes or m in args.modes]
    rows = []
    t_all = time.perf_counter()
    with CosimSession(dist) as s:
        s.run(runs[0][1], runs[0][2], t_end=0.1)  # warm up: first instantiation imports
        for Ts, t_end in ((0.01, args.t_end), (0.001, args.t_end_1ms)):
            for mode, c, p in runs:
                c = dict(c, Ts=Ts)
                t0 = time.perf_counter()
                r = s.run(c, p, t_end=t_end, x0=sc.x0, solver_step=sc.solver_step)
                w_h = time.perf_counter() - t0
                t0 = time.perf_counter()
                run_reference_loop(params_from_values(c), plant_params(p), t_end=t_end,
                                   solver_step=sc.solver_step, x0=sc.x0)
                w_r = time.perf_counter() - t0
                rows.append((Ts, mode, t_end, w_h, t_end / w_h, w_r, t_end / w_r, r.error))
        ov_mode, c, p = next(((m, c, p) for m, c, p in runs if m == "attractor"), runs[0])
        ov = [(Ts, *overhead(s, dict(c, Ts=Ts), p, sc, t)) for Ts, t in
              ((0.01, args.t_end), (0.001, args.t_end_1ms))]
    total = time.perf_counter() - t_all

    print(f"{'Ts [ms]':>7} {'mode':<18} {'sim [s]':>7} {'harness [s]':>11} {'RTF':>7} "
          f"{'reference [s]':>13} {'RTF':>7}  error")
    for Ts, mode, t_end, w_h, rtf_h, w_r, rtf_r, err in rows:
        print(f"{Ts * 1e3:7.0f} {mode:<18} {t_end:7.0f} {w_h:11.2f} {rtf_h:7.1f} {w_r:13.2f} "
              f"{rtf_r:7.1f}  {err or ''}")
    for Ts in (0.01, 0.001):
        sel = [r for r in rows if r[0] == Ts]
        print(f"{Ts * 1e3:7.0f} {'all modes':<18} {sel[0][2]:7.0f} {sum(r[3] for r in sel):11.2f} "
              f"{'':>7} {sum(r[5] for r in sel):13.2f}")
    print()
    print(f"{'Ts [ms]':>7} {'step [us]':>10} {'overhead [us]':>14} {'overhead / step':>16} "
          f"{'ctrl get/set [us]':>18} {'master own / step':>18} {'init [ms]':>10}   "
          f"(mode {ov_mode}, Gauss-Seidel)")
    for Ts, step, over, io, init in ov:
        print(f"{Ts * 1e3:7.0f} {step * 1e6:10.1f} {over * 1e6:14.1f} {over / step:16.1%} "
              f"{io * 1e6:18.1f} {(over - io) / step:18.1%} {init * 1e3:10.1f}")
    print("overhead = everything but the two fmi2DoStep calls; ctrl get/set = the controller's "
          "fmi2SetReal, fmi2GetReal, fmi2GetBoolean (pythonfmu, into Python); master own = the rest")
    print(f"\nwhole benchmark: {total:.1f} s")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
