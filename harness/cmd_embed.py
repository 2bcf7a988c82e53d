"""``attractor-dob embed``: choose the embedding of a recorded series and show why.

::

    attractor-dob embed run/paper.csv --column d_est1 --out embed/
    attractor-dob embed my_disturbance.csv --column d --ts 0.01 --out embed/

reads one column of a CSV file (a header row naming the columns; lines starting with ``#`` are
skipped), takes the sample time from ``--ts`` or from a uniformly sampled time column (``time``
or ``t``), runs :func:`harness.embedding_selection.recommend` and writes to ``--out``:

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
import csv
import inspect
import json
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

from dobcore.errors import ParameterError

__all__ = ["register", "load_series", "run_embed", "write_outputs", "min_samples",
           "scenario_toml"]

TIME_COLUMNS = ("time", "t")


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


# ---------------------------------------------------------------------------------------------
# Input
# ---------------------------------------------------------------------------------------------
def load_series(path: Path, column: str, ts: float | None = None) -> tuple[np.ndarray, float]:
    """The column ``column`` of the CSV file ``path`` and the sample time in s.

    Raises :class:`ParameterError` naming the problem: a missing file or column (listing the
    columns there are), an empty or non-numeric cell, NaN, no sample time, a time column that
    is not uniformly sampled.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError("FILE.csv", str(path), "an existing CSV file")
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        rows = [(reader.line_num, r) for r in reader
                if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ParameterError("FILE.csv", str(path), "a CSV file with a header row and data")
    header = [h.strip() for h in rows[0][1]]
    if column not in header:
        raise ParameterError("--column", column,
                             "one of the columns of " + path.name + ": " + ", ".join(header))
    data = rows[1:]
    x = _numeric_column(data, header.index(column), column, path.name)
    if ts is None:
        ts = _ts_from_time_column(data, header, path.name)
    if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
        raise ParameterError("--ts", ts, "a sample time in seconds > 0")
    return x, float(ts)


def _numeric_column(data: list[tuple[int, list[str]]], j: int, name: str,
                    fname: str) -> np.ndarray:
    """Column ``j`` of (line number, cells) rows as floats; errors give the file line."""
    out = np.empty(len(data))
    for i, (line, row) in enumerate(data):
        cell = row[j].strip() if j < len(row) else ""
        if cell == "":
            raise ParameterError(f"column {name}", f"an empty cell on line {line}",
                                 "a number in every row", fname)
        try:
            out[i] = float(cell)
        except ValueError:
            raise ParameterError(f"column {name}", f"{cell!r} on line {line}",
                                 "numbers only", fname) from None
        if not math.isfinite(out[i]):
            raise ParameterError(f"column {name}", f"{cell} on line {line}",
                                 "finite numbers only (no NaN or inf)", fname)
    return out


def _ts_from_time_column(data, header, fname) -> float:
    lower = [h.lower() for h in header]
    for name in TIME_COLUMNS:
        if name in lower:
            col = header[lower.index(name)]
            t = _numeric_column(data, lower.index(name), col, fname)
            dt = np.diff(t)
            if dt.size == 0 or np.any(dt <= 0):
                raise ParameterError(f"column {col}", "times that do not increase",
                                     "strictly increasing times", "or give --ts")
            ts = float(np.median(dt))
            if np.max(np.abs(dt - ts)) > 1e-6 * ts + 1e-12:
                raise ParameterError(f"column {col}",
                                     f"steps from {dt.min():.6g} to {dt.max():.6g} s",
                                     "a uniformly sampled time column", "or give --ts")
            return float(round(ts, 12))
    raise ParameterError("--ts", None, "a sample time in seconds",
                         f"{fname} has no time column ({' or '.join(TIME_COLUMNS)})")


def _default(fn, name):
    return inspect.signature(fn).parameters[name].default


def min_samples(max_dim: int = 8, theiler: int = 10, validate: bool = True,
                max_lag: int | None = None) -> int:
    """The fewest samples :func:`harness.embedding_selection.recommend` can accept, at its defaults and
    the smallest delay (one sample): the mutual information needs ``max_lag + 32`` samples
    (``max_lag`` defaults to n / 10, at least 2), Cao's method ``(max_dim + 3) lag + 32``,
    and the validation, for q up to 2 (the least it tries) and a Theiler window of
    ``theiler`` samples, a warm-up of ``theiler + 3 + max(N)`` samples and 20 scored
    predictions. A longer delay or a higher dimension found in the data needs more."""
    from harness.embedding_selection import recommend, validate_predictor
    need = max(35 if max_lag is None else max_lag + 32, (max(1, max_dim) + 3) + 32)
    if validate:
        warm = _default(recommend, "warmup")
        blocks = _default(validate_predictor, "n_blocks")
        most_N = max(_default(recommend, "Ns"))
        first = (2 - 1) * 1 + theiler + 2
        n = need
        while int(round(warm * n)) < first + most_N or n - int(round(warm * n)) < 4 * blocks:
            n += 1
        need = n
    return need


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


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------
def run_embed(args: argparse.Namespace) -> int:
    """Entry point of ``attractor-dob embed``; returns the exit status (2 on a bad input)."""
    from harness.embedding_selection import default_base, recommend
    from .cmd_run import UsageError, check_out_dir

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
    from .scenarios import ScenarioError, load_scenario
    try:
        load_scenario(str(path))
    except ScenarioError as exc:
        return str(exc)
    return None


def scenario_toml(rec, source: str = "", command: str | None = None) -> str:
    """recommendation.toml: a scenario file :func:`harness.scenarios.load_scenario` accepts.
    The paper's closed loop (every setting not given is the controller's and the plant's
    default, the paper's) at the data's sample time ``rec.Ts``, modes ``estimate`` and
    ``attractor``; the ``[controller]`` table holds Ts, the recommended ``predictor``
    (``"estimate"`` when the predictor does not beat persistence as it runs,
    :attr:`harness.embedding_selection.Recommendation.helps`; the mode ``attractor`` still runs
    the chosen embedding, for comparison) and every predictor setting chosen (AttractorParams'
    fields, which are controller parameters of the same names)."""
    import dataclasses
    from harness.embedding_selection import _toml_value
    lines = ["# attractor-dob embed: the embedding chosen by harness.embedding_selection"
             + (f" from {source}" if source else "") + f" (Ts = {rec.Ts:g} s).",
             *[f"# {n}" for n in rec.notes],
             "#",
             "# A scenario file: the paper's closed loop (every setting not given here is the",
             "# controller's and the plant's default, the paper's) at the data's sample time,",
             "# comparing the DOB estimate alone with the attractor predictor at this embedding.",
             "# Run it with",
             f"#   {command or 'attractor-dob run recommendation.toml --out run'}",
             "# or copy the [controller] keys into a scenario of your own (or give them as",
             "# --set controller.KEY=VALUE).",
             *_verdict_lines(rec),
             "[scenario]",
             'name = "embed-recommendation"',
             'modes = ["estimate", "attractor"]',
             "",
             "[controller]",
             f"Ts = {_toml_value(float(rec.Ts))}",
             f"predictor = {_toml_value(rec.predictor)}"]
    for f in dataclasses.fields(rec.params):
        lines.append(f"{f.name} = {_toml_value(getattr(rec.params, f.name))}")
    return "\n".join(lines) + "\n"


def _verdict_lines(rec) -> list[str]:
    """The file's comment on whether the predictor helps (as it runs against persistence)."""
    if rec.helps:
        return []
    return ["#",
            f"# RECOMMENDATION: the DOB estimate (predictor = \"estimate\"). As it runs, the",
            f"# predictor's one-step NRMSE {rec.nrmse:.3g} is not below persistence's "
            f"{rec.persistence:.3g}:",
            "# prediction does not help on this series. The settings below are the embedding",
            "# that was tried; the mode attractor runs it for comparison."]


def write_outputs(rec, x: np.ndarray, out: Path, source: str = "") -> list[Path]:
    """Write the four figures, recommendation.json and recommendation.toml into ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    title = f" ({source})" if source else ""

    paths.append(_save(_plot_delay(rec, title, plt), out / "mutual_information.png", plt))
    paths.append(_save(_plot_dimension(rec, title, plt), out / "dimension.png", plt))
    paths.append(_save(_plot_validation(rec, title, plt), out / "validation.png", plt))
    paths.append(_save(_plot_attractor(rec, x, title, plt), out / "attractor.png", plt))

    p = out / "recommendation.json"
    doc = rec.to_dict()
    doc["source"] = source
    p.write_text(json.dumps(doc, indent=2) + "\n")
    paths.append(p)
    p = out / "recommendation.toml"
    p.write_text(scenario_toml(rec, source, f"attractor-dob run {p} --out {out / 'run'}"))
    paths.append(p)
    return paths


def _plot_delay(rec, title, plt):
    """The figure of mutual information and autocorrelation vs delay, the chosen delay."""
    mi, ac = rec.mutual_information, rec.autocorrelation
    fig, ax = plt.subplots(figsize=(7, 4.2))
    delay = mi.lags * rec.Ts
    ax.plot(delay, mi.ami, color="C0", label="mutual information")
    ax.axvline(rec.tau, color="C3", ls="--", lw=1, label=f"chosen tau = {rec.tau:g} s")
    ax.set_xlabel("delay (s)")
    ax.set_ylabel("average mutual information (nats)")
    ax2 = ax.twinx()
    ax2.plot(ac.lags * rec.Ts, ac.acf, color="C2", alpha=0.7, label="autocorrelation")
    ax2.axhline(0.0, color="C2", lw=0.5)
    ax2.set_ylabel("autocorrelation", color="C2")
    ax2.set_ylim(-1.05, 1.05)
    handles = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(f"Delay by the {rec.delay_rule}" + title, fontsize=9)
    return fig


def _plot_dimension(rec, title, plt):
    """The figure of false nearest neighbours and Cao's E1/E2 vs dimension."""
    fnn, cao = rec.fnn, rec.cao
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    a1.semilogy(fnn.dims, np.maximum(fnn.fraction, 1e-4), "o-", label="either test")
    a1.semilogy(fnn.dims, np.maximum(fnn.fraction_distance, 1e-4), "s--", ms=4,
                label=f"distance ratio > {fnn.rtol:g}")
    a1.semilogy(fnn.dims, np.maximum(fnn.fraction_size, 1e-4), "^--", ms=4,
                label=f"size > {fnn.atol:g} std")
    a1.axhline(fnn.threshold, color="k", lw=0.8, ls=":", label=f"threshold {fnn.threshold:g}")
    a1.axvline(fnn.dim, color="C3", ls="--", lw=1)
    a1.set_xlabel("embedding dimension")
    a1.set_ylabel("fraction of false nearest neighbours (floored at 1e-4)")
    a1.set_title(f"FNN (Kennel), delay {fnn.lag} samples: q = {fnn.dim}", fontsize=9)
    a1.legend(fontsize=7)
    a2.plot(cao.dims, cao.E1, "o-", label="E1")
    a2.plot(cao.dims, cao.E2, "s-", label="E2")
    a2.axhline(cao.threshold, color="k", lw=0.8, ls=":", label=f"E1 threshold {cao.threshold:g}")
    a2.axvline(cao.dim, color="C3", ls="--", lw=1)
    a2.set_xlabel("embedding dimension")
    a2.set_ylabel("E1, E2")
    a2.set_title(f"Cao: q = {cao.dim}" + ("" if cao.deterministic else " (E2 ~ 1: random?)"),
                 fontsize=9)
    a2.legend(fontsize=7)
    for a in (a1, a2):
        a.set_xticks(fnn.dims)
    fig.suptitle("Dimension" + title, fontsize=9)
    return fig


def _plot_validation(rec, title, plt):
    """The figure of one-step validation NRMSE vs q and vs N."""
    val = rec.validation
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    if val is not None:
        a1.semilogy(val.qs, val.nrmse_vs_q(), "o-", label="best over N, ridge")
        a1.axhline(val.persistence, color="k", lw=0.8, ls=":", label="persistence d(k)")
        a1.axvline(val.q, color="C3", ls="--", lw=1, label=f"chosen q = {val.q}")
        a1.set_xticks(val.qs)
        iq = val.qs.index(val.q)
        for ir, r in enumerate(val.ridges):
            a2.semilogy(val.Ns, val.nrmse[iq, :, ir], "o-", label=f"ridge {r:g}")
        a2.axvline(val.N, color="C3", ls="--", lw=1, label=f"chosen N = {val.N}")
        a2.set_xticks(val.Ns)
        a1.legend(fontsize=7)
        a2.legend(fontsize=7)
        a2.set_title(f"at q = {val.q}, tau = {val.tau:g} s", fontsize=9)
    else:
        a1.text(0.5, 0.5, "validation skipped", ha="center", transform=a1.transAxes)
    a1.set_xlabel("embedding dimension q")
    a1.set_ylabel("one-step NRMSE (rolling origin)")
    a2.set_xlabel("neighbours N")
    a2.set_ylabel("one-step NRMSE (rolling origin)")
    fig.suptitle("Validation: online one-step prediction on the last half" + title, fontsize=9)
    return fig


def _plot_attractor(rec, x, title, plt):
    """The figure of the reconstructed attractor [d(k), d(k-L), d(k-2L)] in 3-D."""
    from dobcore.embedding import delay_embed
    emb = delay_embed(x, 3, rec.lag)
    fig = plt.figure(figsize=(6, 5.5))
    ax = fig.add_subplot(projection="3d")
    k = np.arange(emb.shape[0])
    ax.scatter(emb[:, 0], emb[:, 1], emb[:, 2], c=k, s=1.5, cmap="viridis")
    ax.plot(emb[:, 0], emb[:, 1], emb[:, 2], lw=0.2, color="0.5", alpha=0.5)
    ax.set_xlabel("d(k)")
    ax.set_ylabel(f"d(k - {rec.lag})")
    ax.set_zlabel(f"d(k - {2 * rec.lag})")
    ax.set_title(f"Reconstructed attractor, tau = {rec.tau:g} s (colour: time)" + title,
                 fontsize=9)
    return fig


def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
