"""``attractor-dob embed``: choose the embedding of a recorded series and show why.

::

    attractor-dob embed run/paper.csv --column d_est1 --out embed/
    attractor-dob embed my_disturbance.csv --column d --ts 0.01 --out embed/

reads one column of a CSV file (a header row naming the columns; lines starting with ``#`` are
skipped), takes the sample time from ``--ts`` or from a uniformly sampled time column (``time``
or ``t``), runs :func:`harness.embedding.recommend` and writes to ``--out``:

``mutual_information.png``  mutual information and autocorrelation vs delay, the chosen delay
``dimension.png``           false nearest neighbours and Cao's E1/E2 vs dimension
``validation.png``          one-step validation NRMSE vs q and vs N
``attractor.png``           the reconstructed attractor [d(k), d(k-L), d(k-2L)] in 3-D
``recommendation.json``     the choice, the predictor settings, every curve and the reasons
``recommendation.toml``     a scenario file (the form ``attractor-dob run`` accepts): the
                            paper's closed loop at the data's sample time, modes ``estimate``
                            and ``attractor``, the chosen predictor settings in its
                            ``[controller]`` table; the command prints how to run it

Length: the series needs at least :func:`min_samples` samples (43 for the geometric analysis
at ``--max-dim 8``, 90 with the validation at Ts = 10 ms: a delay of one sample and q up to 2
need that many); a series shorter than that is refused before the analysis, naming the number.
A longer delay or dimension found in the data can need more; the analysis then says how many.

The analysis takes a while (about 20..30 s for 6,000 samples of Lorenz x, most of it the
validation and the screening of the fallback delays): the command says on stderr what it is
doing, how long it took, and which delay rule won.
"""
from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path

from dobcore.errors import ParameterError

__all__ = ["register", "run_embed"]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``embed`` subcommand to ``subparsers`` (an argparse subparsers action)."""
    p = subparsers.add_parser(
        "embed",
        help="choose q, tau, N and ridge of the attractor predictor from a recorded series",
        description="Choose the embedding of a recorded series and show why: writes the "
                    "mutual-information, dimension and validation curves as PNG, the "
                    "reconstructed attractor, recommendation.json and recommendation.toml.",
    )
    p.add_argument("file", metavar="FILE.csv", type=Path, help="CSV file with a header row")
    p.add_argument("--column", required=True, metavar="NAME", help="column holding the series")
    p.add_argument("--ts", type=float, default=None, metavar="SECONDS",
                   help="sample time in s (default: from the time column)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="directory for the figures and the recommendation")
    p.add_argument("--delay", choices=("mi", "acf"), default="mi",
                   help="delay criterion: first minimum of the mutual information (default) "
                        "or first zero of the autocorrelation")
    p.add_argument("--no-delay-fallback", action="store_true",
                   help="keep the --delay criterion's delay (default: also try the "
                        "autocorrelation's 1/e time and one sample, and keep a fallback that "
                        "forecasts clearly better)")
    p.add_argument("--max-lag", type=int, default=None, metavar="SAMPLES",
                   help="largest delay examined (default n/10, at most 1000)")
    p.add_argument("--max-dim", type=int, default=8, help="largest dimension examined (8)")
    p.add_argument("--no-validate", action="store_true",
                   help="skip the one-step validation (q from FNN/Cao, N and ridge defaults)")
    p.set_defaults(func=run_embed)
    return p


class _Ticker:
    """Says on stderr what the command does; on a terminal, the seconds as they pass."""

    def __init__(self, what: str):
        self.what = what
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self._stop = threading.Event()
        self._thread = None

    def __enter__(self):
        print(f"embed: {self.what}...", file=sys.stderr, flush=True)
        if self.tty:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()
        return self

    def _tick(self):
        while not self._stop.wait(1.0):
            print(f"\r  {time.perf_counter() - self.t0:4.0f} s", end="", file=sys.stderr,
                  flush=True)

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            print("\r", end="", file=sys.stderr)
        self.elapsed = time.perf_counter() - self.t0
        return False


def run_embed(args: argparse.Namespace) -> int:
    """Entry point of ``attractor-dob embed``; returns the exit status (2 on a bad input)."""
    # imported here, not at start-up: the CLI's parser (attractor-dob build among it) must load
    # when the compiled kernel is stale or missing, which the embedding analysis imports
    from harness.embedding import default_base, recommend
    from harness.embedding.io import load_series, min_samples, write_outputs
    from harness.cli.common import UsageError, check_out_dir

    out = Path(args.out)
    try:
        check_out_dir(out)
    except UsageError as exc:
        print(f"attractor-dob embed: error: {exc}", file=sys.stderr)
        return 2
    try:
        x, ts = load_series(args.file, args.column, args.ts)
        base = default_base(ts)
        need = min_samples(args.max_dim, base.theiler_samples(ts), not args.no_validate,
                           args.max_lag)
        if x.size < need:
            raise ParameterError(
                f"column {args.column}", f"{x.size} samples",
                f"at least {need} samples (for --max-dim {args.max_dim}, a Theiler window of "
                f"{base.theiler_samples(ts)} samples"
                f"{'' if args.no_validate else ' and the validation'}; a longer delay or "
                f"dimension found in the data needs more)")
        print(f"embed: {x.size} samples of {args.column} (Ts = {ts:g} s) from {args.file}",
              file=sys.stderr)
        with _Ticker("choosing the embedding: mutual information (delay), false nearest "
                     "neighbours and Cao (dimension)"
                     + ("" if args.no_validate else ", then the one-step validation over "
                        "q x N x ridge (the slow part: about 2 ms a sample)")) as tick:
            rec = recommend(x, ts, base=base, max_lag=args.max_lag, delay_method=args.delay,
                            delay_fallback=not args.no_delay_fallback,
                            max_dim=args.max_dim, validate=not args.no_validate,
                            choose_gate=not args.no_validate, name=f"column {args.column}")
    except ParameterError as exc:
        print(f"attractor-dob embed: error: {exc}", file=sys.stderr)
        return 2
    print(f"embed: chose q = {rec.q}, tau = {rec.tau:g} s ({rec.lag} samples, by the "
          f"{rec.delay_rule}), N = {rec.N}, ridge = {rec.ridge:g} in {tick.elapsed:.1f} s"
          + ("" if math.isnan(rec.nrmse) else
             f": one-step NRMSE {rec.nrmse:.3g} as it runs, persistence {rec.persistence:.3g}"),
          file=sys.stderr)
    if not rec.helps:
        print(f"embed: prediction does not help on this series: as it runs, the predictor's "
              f"one-step NRMSE {rec.nrmse:.3g} is not below persistence's {rec.persistence:.3g} "
              f"(feeding back the DOB estimate itself); the recommendation is the DOB estimate, "
              f"predictor = \"estimate\" (the chosen embedding is kept in the file for "
              f"comparison)", file=sys.stderr)
    with _Ticker("drawing the figures") as tick:
        paths = write_outputs(rec, x, out, source=f"{args.file} column {args.column}")
    toml_path = out / "recommendation.toml"
    print(toml_path.read_text(), end="")
    for p in paths:
        print(f"wrote {p}")
    problem = _check_scenario(toml_path)
    if problem:
        print(f"note: {toml_path} does not run as it is: {problem}; edit its [controller] "
              f"table", file=sys.stderr)
    else:
        print(f"run it: attractor-dob run {toml_path} --out {out / 'run'}")
    return 0


def _check_scenario(path: Path) -> str | None:
    from harness.scenario.scenarios import ScenarioError, load_scenario
    try:
        load_scenario(str(path))
    except ScenarioError as exc:
        return str(exc)
    return None
