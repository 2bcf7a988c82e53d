"""What the embedding selection (harness.embedding.recommend) chooses on three chaotic
series generated here, over several starting points, beside pyEDM's EmbedDimension.

    python -m harness.bench.bench_embedding [--starts N] [--no-delay-fallback] [--json FILE]

Series: Lorenz x (RK4, dt = 0.01 = Ts, 3000 samples after 20 time units), the Henon map x
(1500 samples, Ts = 1), Mackey-Glass tau = 17 (RK4 at dt = 0.1, sampled every 1, 1500 samples).
Start k = 0 is the generators' default; k >= 1 perturbs it (Lorenz x0 + U(-1, 1)^3, Henon
(0.1, 0.1) + U(-0.05, 0.05)^2, Mackey-Glass history 1.2 + U(-0.1, 0.1)) from seed k. Columns: q,
tau (s), lag (samples), the delay rule that won, the validation's one-step NRMSE at that q (gate
off), the choice's NRMSE as it runs (production gate) and persistence's, pyEDM's best E by
simplex rho at the same lag (library first half, predictions second half), the wall time.
Goals (issue 14): Lorenz q = 3 and tau 0.10..0.20 s; Henon NRMSE <= 0.02; Mackey-Glass q 4..5.

A benchmark script, not a test: it prints the table (and ``--json FILE`` writes it).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def lorenz_x(k: int, n: int = 3000) -> np.ndarray:
    from harness.scenario.disturbances import lorenz
    x0 = np.ones(3) + (np.random.default_rng(k).uniform(-1, 1, 3) if k else 0.0)
    return lorenz(n + 2000, dt=0.01, x0=tuple(x0))[2000:, 0]


def henon_x(k: int, n: int = 1500) -> np.ndarray:
    x, y = np.array([0.1, 0.1]) + (np.random.default_rng(k).uniform(-0.05, 0.05, 2) if k else 0.0)
    out = np.empty(n + 500)
    for i in range(out.size):
        x, y = 1.0 - 1.4 * x * x + y, 0.3 * x
        out[i] = x
    return out[500:]


def mackey_glass_x(k: int, n: int = 1500) -> np.ndarray:
    from harness.scenario.disturbances import mackey_glass
    h = 1.2 + (np.random.default_rng(k).uniform(-0.1, 0.1) if k else 0.0)
    return mackey_glass((n + 500) * 10, dt=0.1, history=h)[::10][500:500 + n]


SERIES = (("Lorenz x", lorenz_x, 0.01), ("Henon x", henon_x, 1.0),
          ("Mackey-Glass", mackey_glass_x, 1.0))


def pyedm_best_e(x: np.ndarray, lag: int, max_e: int = 8) -> int | None:
    """pyEDM's EmbedDimension at delay ``lag``: the E of the best simplex rho (None without
    pyEDM)."""
    try:
        import pandas as pd
        import pyEDM
    except ImportError:
        return None
    n = x.size
    ed = pyEDM.EmbedDimension(dataFrame=pd.DataFrame({"time": np.arange(n), "x": x}),
                              columns="x", target="x", maxE=max_e, lib=f"1 {n // 2}",
                              pred=f"{n // 2 + 1} {n - 10}", tau=-lag, showPlot=False,
                              numProcess=1)
    return int(ed["E"].iloc[int(np.argmax(ed["rho"].to_numpy()))])


def run(starts: int, fallback: bool) -> list[dict]:
    from harness.embedding import recommend
    out = []
    for name, make, Ts in SERIES:
        for k in range(starts):
            x = make(k)
            t0 = time.perf_counter()
            rec = recommend(x, Ts, delay_fallback=fallback)
            wall = time.perf_counter() - t0
            val = rec.validation
            out.append({"series": name, "start": k, "q": rec.q, "tau": rec.tau, "lag": rec.lag,
                        "delay_rule": rec.delay_rule,
                        "nrmse_gate_off": float(val.nrmse_vs_q()[val.qs.index(rec.q)]),
                        "nrmse_as_run": rec.nrmse, "persistence": rec.persistence,
                        "pyedm_best_E": pyedm_best_e(x, rec.lag), "wall_s": wall})
            print(f"  {name} start {k}: {wall:.1f} s", file=sys.stderr, flush=True)
    return out


def table(results) -> str:
    lines = ["| series | start | q | tau (s) | lag | delay rule | NRMSE (gate off) | NRMSE as run "
             "| persistence | pyEDM best E | wall (s) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['series']} | {r['start']} | {r['q']} | {r['tau']:g} | {r['lag']} | "
                     f"{r['delay_rule']} | {r['nrmse_gate_off']:.3g} | {r['nrmse_as_run']:.3g} | "
                     f"{r['persistence']:.3g} | {r['pyedm_best_E'] or '-'} | {r['wall_s']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--starts", type=int, default=3, help="starting points per series (3)")
    ap.add_argument("--no-delay-fallback", action="store_true",
                    help="the mutual information's delay only")
    ap.add_argument("--json", help="also write the results as JSON to this file")
    args = ap.parse_args(argv)
    if args.starts < 1:
        ap.error(f"--starts {args.starts}: at least 1")
    results = run(args.starts, not args.no_delay_fallback)
    print(table(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
