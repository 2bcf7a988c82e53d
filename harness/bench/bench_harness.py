"""Benchmark of the co-simulation harness: wall time and real-time factor per mode against the
pure-Python reference loop (plant and controller in Python, ``backend = "python"``) in the same
run, the master's per-step overhead, and the master's two inner loops (C and Python) against
each other.

    python -m harness.bench.bench_harness [--dist DIR] [--t-end 60] [--t-end-1ms 10] [--modes ...]
    python -m harness.bench.bench_harness --loops-only [--repeats 5]   # only the loop table

The loop table runs the paper scenario's attractor mode for ``--t-end`` s with
``loop="compiled"`` and ``loop="python"`` alternately, at comm_divisor 1 and 10 (Ts / 10),
``--repeats`` times each, and prints the median wall time of a whole run (instantiation,
initialisation and loop) and of the loop alone, and the ratio python / compiled.

Builds the FMUs into a temporary folder unless ``--dist`` names a folder that has them.
Real-time factor = simulated time / wall time (> 1: faster than real time). The overhead is
everything the master does per communication step except the two fmi2DoStep calls (getting
and setting values, recording, the loop), measured by the C inner loop timing the doStep calls
inside a run (clock cost subtracted), as a fraction of the mean step.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dobcore.fmu.variables import params_from_values
from harness.engine.master import CosimSession
from harness.engine.reference import run_reference_loop
from harness.scenario.scenarios import load_scenario, plant_params


def overhead(session, ctrl, plant, sc, t_end):
    """(mean step, overhead per step, controller doStep, plant doStep, initialisation), all in s,
    of a Gauss-Seidel run with the C inner loop; the step is the loop's wall time per
    communication step (instantiation and initialisation excluded). The C loop times the two
    fmi2DoStep calls itself (``CosimSession.step_timing``); the clock's own cost is subtracted."""
    import numpy as np

    session.step_timing = acc = np.zeros(3)
    try:
        session.run(ctrl, plant, t_end=t_end, x0=sc.x0, solver_step=sc.solver_step, loop="compiled")
    finally:
        session.step_timing = None
    tm = session.last_timing
    steps = tm["comm_steps"]
    clock = acc[2]  # one clock pair; two per step
    per_step = tm["loop_s"] / steps - 2 * clock
    c_step, p_step = acc[0] / steps - clock, acc[1] / steps - clock
    return per_step, per_step - c_step - p_step, c_step, p_step, tm["init_s"]


def loop_table(session, spec, t_end: float, repeats: int) -> list:
    """``(comm_divisor, loop, median run s, median loop s, error)`` per inner loop, the two
    loops alternating so that a slow phase of the machine hits both."""
    import statistics
    rows = []
    for div in (1, 10):
        walls = {"compiled": [], "python": []}
        loops = {"compiled": [], "python": []}
        errors = {}
        for _ in range(repeats):
            for loop in walls:
                t0 = time.perf_counter()
                r = session.run(spec.controller, spec.plant, t_end=t_end, comm_divisor=div,
                                loop=loop)
                walls[loop].append(time.perf_counter() - t0)
                loops[loop].append(session.last_timing["loop_s"])
                errors[loop] = r.error
        for loop in walls:
            rows.append((div, loop, statistics.median(walls[loop]),
                         statistics.median(loops[loop]), errors[loop]))
    return rows


def print_loop_table(rows, t_end: float, repeats: int) -> None:
    print(f"master inner loops, paper attractor, {t_end:g} s, median of {repeats} runs each")
    print(f"{'comm_div':>8} {'loop':<9} {'run [s]':>8} {'loop [s]':>9} {'us/step':>8} "
          f"{'python/compiled (run, loop)':>28}  error")
    by = {(d, lp): (w, lw) for d, lp, w, lw, _ in rows}
    for div, loop, w, lw, err in rows:
        steps = round(t_end / 0.01) * div
        ratio = ""
        if loop == "python":
            cw, cl = by[(div, "compiled")]
            ratio = f"{w / cw:.2f}x, {lw / cl:.2f}x"
        print(f"{div:8d} {loop:<9} {w:8.3f} {lw:9.3f} {lw / steps * 1e6:8.2f} {ratio:>28}  "
              f"{err or ''}")


def mode_rows(session, runs, sc, t_ends) -> list:
    """Per (Ts, mode): ``(Ts, mode, t_end, harness s, its RTF, reference s, its RTF, error)``,
    the reference being the pure-Python loop (plant and controller in Python, backend python)."""
    rows = []
    for Ts, t_end in t_ends:
        for mode, c, p in runs:
            c = dict(c, Ts=Ts)
            t0 = time.perf_counter()
            r = session.run(c, p, t_end=t_end, x0=sc.x0, solver_step=sc.solver_step)
            w_h = time.perf_counter() - t0
            t0 = time.perf_counter()
            run_reference_loop(params_from_values(dict(c, backend="python")), plant_params(p),
                               t_end=t_end, solver_step=sc.solver_step, x0=sc.x0)
            w_r = time.perf_counter() - t0
            rows.append((Ts, mode, t_end, w_h, t_end / w_h, w_r, t_end / w_r, r.error))
    return rows


def print_mode_rows(rows) -> None:
    print(f"{'Ts [ms]':>7} {'mode':<18} {'sim [s]':>7} {'harness [s]':>11} {'RTF':>7} "
          f"{'reference [s]':>13} {'RTF':>7}  error")
    for Ts, mode, t_end, w_h, rtf_h, w_r, rtf_r, err in rows:
        print(f"{Ts * 1e3:7.0f} {mode:<18} {t_end:7.0f} {w_h:11.2f} {rtf_h:7.1f} {w_r:13.2f} "
              f"{rtf_r:7.1f}  {err or ''}")
    for Ts in sorted({r[0] for r in rows}, reverse=True):
        sel = [r for r in rows if r[0] == Ts]
        print(f"{Ts * 1e3:7.0f} {'all modes':<18} {sel[0][2]:7.0f} {sum(r[3] for r in sel):11.2f} "
              f"{'':>7} {sum(r[5] for r in sel):13.2f}")


def print_overhead(ov, mode: str) -> None:
    print(f"{'Ts [ms]':>7} {'step [us]':>10} {'ctrl doStep':>12} {'plant doStep':>13} "
          f"{'overhead [us]':>14} {'overhead / step':>16} {'init [ms]':>10}   (mode {mode}, Gauss-Seidel)")
    for Ts, step, over, c_step, p_step, init in ov:
        print(f"{Ts * 1e3:7.0f} {step * 1e6:10.2f} {c_step * 1e6:12.2f} {p_step * 1e6:13.2f} "
              f"{over * 1e6:14.2f} {over / step:16.1%} {init * 1e3:10.1f}")
    print("overhead = everything but the two fmi2DoStep calls (the controller's and the plant's "
          "get/set, recording, the loop)")


def _arguments(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dist", help="folder with the built FMUs (default: build into a temp folder)")
    ap.add_argument("--t-end", type=float, default=60.0, help="simulated time at Ts = 10 ms [s]")
    ap.add_argument("--t-end-1ms", type=float, default=10.0, help="simulated time at Ts = 1 ms [s]")
    ap.add_argument("--modes", nargs="*", help="modes (default: the paper scenario's)")
    ap.add_argument("--repeats", type=int, default=5, help="runs per loop in the loop table")
    ap.add_argument("--loops-only", action="store_true", help="print only the loop table")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = _arguments(argv)
    with tempfile.TemporaryDirectory(prefix="adob-bench-") as tmp:
        dist = Path(args.dist) if args.dist else Path(tmp)
        if not args.dist:
            from harness.build import build_all
            build_all(dist, quiet=True)
        sc = load_scenario("paper")
        runs = [(m, c, p) for _, m, c, p in sc.runs() if not args.modes or m in args.modes]
        t_ends = ((0.01, args.t_end), (0.001, args.t_end_1ms))
        t_all = time.perf_counter()
        with CosimSession(dist) as s:
            s.run(runs[0][1], runs[0][2], t_end=0.1)  # warm up: first instantiation imports
            att = next(spec for spec in sc.runs() if spec.mode == "attractor")
            loop_rows = loop_table(s, att, args.t_end, args.repeats)
            if not args.loops_only:
                rows = mode_rows(s, runs, sc, t_ends)
                ov_mode, c, p = next(((m, c, p) for m, c, p in runs if m == "attractor"), runs[0])
                ov = [(Ts, *overhead(s, dict(c, Ts=Ts), p, sc, t)) for Ts, t in t_ends]
        total = time.perf_counter() - t_all
    if not args.loops_only:
        print_mode_rows(rows)
        print()
        print_overhead(ov, ov_mode)
        print()
    print_loop_table(loop_rows, args.t_end, args.repeats)
    if not args.loops_only:
        print(f"\nwhole benchmark: {total:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
