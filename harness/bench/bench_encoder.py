"""The predictor through an encoder: the ``encoder`` scenario's variants (12 and 14 bits, three
mountings each) in the learning and the steady window.

    python -m harness.bench.bench_encoder [--engine harness|reference] [--dist DIR]
                                          [--bits 12 14] [--seeds 1 2 3] [--modes ...]
                                          [--set KEY=VALUE ...] [--json FILE]

For each (bits, seed) runs the modes (default estimate, attractor, auto) of
``harness/scenario_files/encoder.toml`` and prints theta1 RMS error (mrad) over the learning
window (ref_ramp <= t < metrics_from) and the steady one (metrics_from <= t), and each mode's
ratio to the estimate (the issue's rule: attractor <= 1.05 x estimate, auto <= 1.00 x).
``--set`` is passed to the scenario (e.g. ``encoder.rate=input`` with ``noise.omega_sigma``, or
a controller setting). A benchmark script, not a test: it prints the table.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from harness.bench.bench_method import _window_rms


def run_case(bits: int, seed: int, modes, engine, sets=()) -> dict:
    """One encoder (bits, seed): each mode's errors (rad) in both windows, auto's choice."""
    from harness.scenario.scenarios import load_scenario
    sc = load_scenario("encoder", [f"scenario.modes={json.dumps(list(modes))}",
                                   f"encoder.bits={bits}", f"encoder.seed={seed}"] + list(sets))
    sc = _without_variants(sc)
    out = {"bits": bits, "seed": seed, "modes": {}}
    for spec in sc.runs():
        p = spec.params()
        res = engine.run(spec)
        windows = {"learning": _window_rms(res.data, p.ref_ramp, sc.metrics_from),
                   "steady": _window_rms(res.data, sc.metrics_from, None)}
        out["modes"][spec.mode] = windows
        if res.auto_embedding is not None:
            out["auto"] = {k: res.auto_embedding.get(k) for k in
                           ("predictor", "q", "tau", "nrmse", "persistence_nrmse")}
    return out


def _without_variants(sc):
    import dataclasses
    return dataclasses.replace(sc, variants=())


def table(results, modes) -> str:
    """Markdown: one line per (bits, seed, window)."""
    others = [m for m in modes if m != "estimate"]
    head = "| bits | seed | window | estimate | " + " | ".join(
        f"{m} | {m}/est" for m in others) + " |"
    lines = [head, "|" + "---|" * (4 + 2 * len(others))]
    for r in results:
        for w in ("learning", "steady"):
            est = r["modes"]["estimate"][w]
            cells = [f"{r['modes'][m][w] * 1e3:#.3g} | {r['modes'][m][w] / est:.2f}"
                     for m in others]
            lines.append(f"| {r['bits']} | {r['seed']} | {w} | {est * 1e3:#.3g} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from harness.engine import make_engine
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--engine", choices=("harness", "reference"), default="harness")
    ap.add_argument("--dist", default=None, help="folder with the FMUs (harness engine)")
    ap.add_argument("--bits", type=int, nargs="+", default=[12, 14])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--modes", nargs="+", default=["estimate", "attractor", "auto"])
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--json", help="also write the results as JSON to this file")
    args = ap.parse_args(argv)
    modes = ["estimate"] + [m for m in args.modes if m != "estimate"]
    engine = make_engine(args.engine, args.dist)
    t0 = time.perf_counter()
    results = [run_case(b, s, modes, engine, args.sets) for b in args.bits for s in args.seeds]
    print(f"theta1 RMS error (mrad) through the encoder, engine {args.engine}, "
          f"sets {args.sets or '-'}, {time.perf_counter() - t0:.0f} s:")
    print(table(results, modes))
    for r in results:
        if "auto" in r:
            print(f"  {r['bits']} bit seed {r['seed']}: auto ran {r['auto']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
