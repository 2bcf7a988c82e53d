"""All together: :func:`recommend` chains the analyses and returns a :class:`Recommendation`."""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams
from harness.embedding.series import seconds, whole, check_series
from harness.embedding.delay import (
    Autocorrelation,
    MutualInformation,
    autocorrelation_delay,
    average_mutual_information,
)
from harness.embedding.dimension import (
    CaoResult,
    FalseNearestNeighbours,
    cao_embedding,
    false_nearest_neighbours,
)
from harness.embedding.validation import Validation, _warmup_split, validate_predictor


@dataclass(frozen=True)
class DelayCandidate:
    """One delay tried by :func:`recommend`: the rule that gave it, its dimension suggestions
    and its screening validation (best one-step NRMSE over q at one N and ridge).

    Attributes
    ----------
    rule : str
        One of the values of :data:`DELAY_RULES`.
    lag : int
        The delay in samples.
    fnn_dim, cao_dim : int
        What false nearest neighbours and Cao's E1 suggest at this delay.
    nrmse : float
        Best screening NRMSE over q (NaN when there was no screening).
    q : int
        The q of that error (0 when there was no screening).
    """

    rule: str
    lag: int
    fnn_dim: int
    cao_dim: int
    nrmse: float = math.nan
    q: int = 0

    def to_dict(self) -> dict:
        return {"rule": self.rule, "lag": self.lag, "fnn_dim": self.fnn_dim,
                "cao_dim": self.cao_dim,
                "nrmse": self.nrmse if math.isfinite(self.nrmse) else None, "q": self.q}


@dataclass(frozen=True)
class Recommendation:
    """Embedding parameters chosen from a series, with the analyses behind them.

    Attributes
    ----------
    params : AttractorParams
        The recommended predictor settings, validated against ``Ts``.
    q, lag, tau, N, ridge
        The chosen values (``lag`` in samples, ``tau`` = lag x Ts in s).
    mutual_information, autocorrelation, fnn, cao, validation
        The analyses (``validation`` is None when it was skipped; ``fnn`` and ``cao`` at the
        chosen delay).
    notes : tuple of str
        Why each value was chosen, in words.
    delay_rule : str
        The rule whose delay was kept (see :class:`DelayCandidate`).
    delay_candidates : tuple of DelayCandidate
        Every delay tried, the primary rule's first.
    nrmse, persistence : float
        One-step NRMSE of ``params`` exactly as they run (gate included) on the validation's
        scored samples, and that of persistence d(k+1) = d(k) (what feeding back the DOB
        estimate does) there; NaN without validation.
    helps : bool (property)
        Whether the predictor helps: ``nrmse < (1 - HELPS_MARGIN) persistence`` as it runs
        (True without a validation, when there is no figure to say otherwise). When it does not, the
        recommendation is the DOB estimate (``predictor``).
    """

    Ts: float
    params: AttractorParams
    lag: int
    mutual_information: MutualInformation
    autocorrelation: Autocorrelation
    fnn: FalseNearestNeighbours
    cao: CaoResult
    validation: Validation | None
    notes: tuple
    delay_rule: str = "mutual information"
    delay_candidates: tuple = ()
    nrmse: float = math.nan
    persistence: float = math.nan

    @property
    def q(self) -> int:
        return self.params.q

    @property
    def tau(self) -> float:
        return self.params.tau

    @property
    def N(self) -> int:
        return self.params.N

    @property
    def ridge(self) -> float:
        return self.params.ridge

    @property
    def helps(self) -> bool:
        if not (math.isfinite(self.nrmse) and math.isfinite(self.persistence)):
            return True
        return self.nrmse < (1.0 - HELPS_MARGIN) * self.persistence

    @property
    def predictor(self) -> str:
        """What the recommendation runs: ``"attractor"`` when :attr:`helps`, else
        ``"estimate"`` (the DOB estimate fed back: persistence)."""
        return "attractor" if self.helps else "estimate"

    def to_dict(self) -> dict:
        """Everything, JSON-ready: the choice, the settings, the curves and the notes."""
        return {
            "Ts": self.Ts,
            "choice": {"q": self.q, "tau": self.tau, "lag_samples": self.lag, "N": self.N,
                       "ridge": self.ridge, "delay_rule": self.delay_rule,
                       "nrmse": _finite_or_none(self.nrmse),
                       "persistence_nrmse": _finite_or_none(self.persistence),
                       "helps": self.helps, "predictor": self.predictor},
            "predictor": dataclasses.asdict(self.params),
            "notes": list(self.notes),
            "delay_candidates": [c.to_dict() for c in self.delay_candidates],
            "mutual_information": self.mutual_information.to_dict(),
            "autocorrelation": self.autocorrelation.to_dict(),
            "false_nearest_neighbours": self.fnn.to_dict(),
            "cao": self.cao.to_dict(),
            "validation": None if self.validation is None else self.validation.to_dict(),
        }

    def to_json(self, indent: int = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    def to_toml(self, table: str = "predictor") -> str:
        """A TOML fragment: ``[predictor]`` with every AttractorParams field as a key."""
        lines = [f"# Embedding chosen from data (Ts = {self.Ts:g} s) by harness.embedding."]
        lines += [f"# {note}" for note in self.notes]
        lines.append(f"[{table}]")
        for f in dataclasses.fields(self.params):
            lines.append(f"{f.name} = {toml_value(getattr(self.params, f.name))}")
        return "\n".join(lines) + "\n"


def _finite_or_none(v: float):
    return float(v) if math.isfinite(v) else None


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else
                                                  ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"no TOML form for {v!r}")


#: A delay from a fallback rule replaces the primary rule's only when its screening NRMSE is
#: below the primary's divided by DELAY_FACTOR and below it by more than DELAY_MARGIN (in
#: standard deviations of the series): on a smooth flow most delays forecast one step well
#: (Lorenz x at dt = 0.01: 0.0023 at the mutual information's 17 samples, 0.009 at the
#: autocorrelation's 1/e time, 31), and there the geometric delay is kept; on a map the mutual
#: information's first minimum can be noise (Henon x: lag 20, NRMSE 0.28, against 0.005 at
#: one sample).
DELAY_FACTOR = 2.0
DELAY_MARGIN = 0.002
#: Samples within which the autocorrelation falls to 1/e on a map-like series (a map, or a
#: flow sampled about as slowly as it decorrelates). One sample used to be tried as a delay
#: only there; it is now tried on every series (each delay screened against lag 1), and this
#: stays for callers that read it.
MAP_LIKE_SAMPLES = 2
#: The delay rules, in the order they are tried (the first is ``delay_method``'s).
DELAY_RULES = {"mi": "mutual information", "acf": "autocorrelation zero",
               "mi-plain": "mutual information, plain histogram",
               "acf-1/e": "autocorrelation 1/e", "one": "one sample"}


def default_base(Ts: float) -> AttractorParams:
    """The production predictor's settings (``AttractorParams()``, read when called) with the
    Theiler window rounded to a whole number of samples of ``Ts`` s (so that any Ts works,
    e.g. Ts = 1 for a map), at least one: the controller at its default ``output_delay = auto``
    needs a window of >= Ts (its two-step fit reads d(j+2) of the newest library row), so a
    recommendation must run there as it was scored."""
    base = AttractorParams()
    w = max(1, int(round(base.theiler / Ts)))
    return dataclasses.replace(base, theiler=float(round(w * Ts, 12)))


def validation_base(base: AttractorParams) -> AttractorParams:
    """The settings the grid is scored with: ``base`` with its distance gate off.

    The gate falls back to persistence where the neighbours are far, more often the higher
    q (the library is sparser there), so a gated score measures the fallback as much as the
    embedding and pushes q down (Lorenz x: q = 2 with the gate 0.1, 3 without). The choice
    keeps ``base``'s gate, and :attr:`Recommendation.nrmse` scores the choice with it.
    """
    return dataclasses.replace(base, gate=0.0)


def _delay_candidates(x, mi, ac_zero, ac_e, delay_method: str, fallback: bool):
    """(rule key, lag) to try: the primary rule's first, then the fallbacks (the mutual
    information without the blur, whose first minimum the blur can wash out on a short series:
    Lorenz x over 30 time units, 17 samples plain and 28 blurred for some starts; the
    autocorrelation's 1/e time; one sample, always: every delay is screened by its one-step
    skill against lag 1), no repeats."""
    keys = [delay_method]
    if fallback:
        keys += ["mi-plain", "acf-1/e", "one"]
    lags = {"mi": mi.lag, "acf": ac_zero.lag, "acf-1/e": ac_e.lag, "one": 1}
    if "mi-plain" in keys:
        lags["mi-plain"] = average_mutual_information(x, max_lag=int(mi.lags[-1]),
                                                      bandwidth=0.0).lag
    out, seen = [], set()
    for key in keys:
        if lags[key] not in seen:
            seen.add(lags[key])
            out.append((key, int(lags[key])))
    return out


def _geometry(x, lag: int, max_dim: int):
    return false_nearest_neighbours(x, lag, max_dim=max_dim), cao_embedding(x, lag, max_dim=max_dim)


def _screen(seg, Ts, lag, fnn, cao, max_dim, Ns, ridges, base, warmup):
    """Best NRMSE over q = 1 .. the larger suggestion + 1 at the middle N and ridge."""
    hi = max(fnn.dim, cao.dim)
    val = validate_predictor(seg, Ts, seconds(lag, Ts), qs=tuple(range(1, min(max_dim, hi + 1) + 1)),
                             Ns=(sorted(Ns)[len(Ns) // 2],), ridges=(sorted(ridges)[len(ridges) // 2],),
                             base=base, warmup=warmup)
    per_q = val.nrmse_vs_q()
    return float(np.nanmin(per_q)), int(val.qs[int(np.nanargmin(per_q))])


def _choose_delay(x, seg, Ts, tried, max_dim, Ns, ridges, base, warmup, screen: bool):
    """Geometry (and, when ``screen`` and there are several, a screening validation) of each
    tried delay; returns (kept candidate, its fnn, its cao, every candidate).

    A delay too long for the series is left out (the primary's too: a 200-sample sine's mutual
    information minimum of 20 samples at dimension 8); when none fits, the primary's error is
    raised."""
    cands, geo, first_error = [], {}, None
    for key, lag in tried:
        try:
            fnn, cao = _geometry(x, lag, max_dim)
        except ParameterError as exc:
            first_error = first_error or exc
            continue
        geo[lag] = (fnn, cao)
        cands.append(DelayCandidate(DELAY_RULES[key], lag, fnn.dim, cao.dim))
    if not cands:
        raise first_error
    if screen and len(cands) > 1:
        scored = []
        for c in cands:
            try:
                err, q = _screen(seg, Ts, c.lag, *geo[c.lag], max_dim, Ns, ridges, base, warmup)
            except ParameterError:
                err, q = math.inf, 0
            scored.append(dataclasses.replace(c, nrmse=err, q=q))
        cands = scored
    kept = cands[0]
    for c in cands[1:]:
        if c.nrmse * DELAY_FACTOR < kept.nrmse and c.nrmse + DELAY_MARGIN < kept.nrmse:
            kept = c
    return kept, geo[kept.lag][0], geo[kept.lag][1], tuple(cands)


def _delay_note(kept, cands, Ts, mi, ac) -> str:
    head = f"tau = {seconds(kept.lag, Ts):g} s ({kept.lag} samples) by the {kept.rule}"
    if kept.rule == "mutual information":
        head += f" ({mi.method})"
    elif kept.rule == "autocorrelation zero":
        head += f" ({ac.method})"
    if len(cands) == 1:
        return head + f"; the mutual information gives {mi.lag} samples, the " \
                      f"autocorrelation's zero {ac.lag}"
    tried = ", ".join(f"{c.rule} {c.lag} samples: {c.nrmse:.3g} (q = {c.q})" for c in cands)
    why = ("kept: no other delay forecast better by a factor "
           f"{DELAY_FACTOR:g} and {DELAY_MARGIN:g}") if kept is cands[0] else \
        f"it forecast better than the {cands[0].rule} by more than a factor {DELAY_FACTOR:g}"
    return f"{head}; screening one-step NRMSE (best over q) {tried}; {why}"


def recommend(
    series: Any,
    Ts: float,
    *,
    base: AttractorParams | None = None,
    max_lag: int | None = None,
    delay_method: str = "mi",
    delay_fallback: bool = True,
    max_dim: int = 8,
    qs: Sequence[int] | None = None,
    Ns: Sequence[int] = (8, 16, 32),
    ridges: Sequence[float] = (1e-3, 1e-2, 1e-1),
    validate: bool = True,
    choose_gate: bool = False,
    warmup: float = 0.5,
    max_validation_samples: int = 20000,
    name: str = "series",
) -> Recommendation:
    """Choose q, tau, N and ridge for the attractor predictor from a recorded series.

    1. The delay from the first minimum of the mutual information (``delay_method="mi"``) or
       the first zero of the autocorrelation (``"acf"``). With ``delay_fallback`` and
       ``validate``, the plain-histogram mutual information's first minimum, the
       autocorrelation's 1/e time and one sample (every series: the delay is screened by its
       one-step skill against lag 1) are tried too: each delay's
       q range (below) is screened by one-step validation at the middle N and ridge, and a
       fallback replaces the primary delay only when it forecasts better by a factor
       :data:`DELAY_FACTOR` and by more than :data:`DELAY_MARGIN` (a spurious first minimum
       of the mutual information, as on a map). The notes and ``delay_rule`` say which won.
    2. False nearest neighbours and Cao's E1 at that delay suggest a dimension each.
    3. If ``validate``, rolling-origin one-step validation over ``qs`` (default 1 .. the
       larger suggestion + 1, at most ``max_dim``), ``Ns`` and ``ridges`` picks q, N and the
       ridge, scored with :func:`validation_base` (``base`` with the gate off). Validation
       decides which q are admissible (within its tolerance of the best); among them the one
       nearest the smaller geometric suggestion wins, and a q below that suggestion is
       raised to it unless it forecasts better by a factor :data:`DELAY_FACTOR`
       (:func:`_geometric_floor`). Below the geometric dimension a
       one-step error can look small on a smooth series although the reconstruction is not
       an embedding (two branches of the orbit share a delay vector), which is fragile in
       closed loop; above it, sparse neighbours cost accuracy. The choice is then scored once
       with ``base`` as it runs (gate included): :attr:`Recommendation.nrmse` beside
       :attr:`Recommendation.persistence`; when it is not below persistence's the
       recommendation is the estimate (:attr:`Recommendation.predictor`). On a series too
       short to fill ``base.min_library`` the recommendation lowers it to what the validation
       ran with (:func:`_fillable`). Without validation q is the larger suggestion, N
       and ridge from ``base``.

    Parameters
    ----------
    series : array_like, shape (n,)
        The recorded disturbance (or any scalar series), sampled every ``Ts`` seconds.
    Ts : float
        Sample time in s.
    base : AttractorParams, optional
        Settings that are not chosen here (library_size, theiler, gate, expansion, ...);
        default :func:`default_base` (the production predictor's).
    choose_gate : bool
        Also choose the gate and the neighbour search as they run (:func:`_choose_as_run`:
        ``base``'s, the gate off, the exact search, both; another than ``base``'s only when it
        forecasts better by more than :data:`AS_RUN_GAIN`). ``attractor-dob embed`` does; the
        ``auto`` predictor keeps the run's own (its closed-loop trial judges them).
    max_validation_samples : int
        The validation runs on at most this many of the newest samples (its cost is one
        online pass of the predictor per grid point).
    name : str
        How error messages call the series.

    Returns
    -------
    Recommendation
    """
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) \
            or Ts <= 0:
        raise ParameterError("Ts", Ts, "a finite number of seconds > 0")
    if delay_method not in ("mi", "acf"):
        raise ParameterError("delay_method", delay_method, "one of mi, acf")
    x = check_series(series, name=name)
    base = base or default_base(Ts)
    mi = average_mutual_information(x, max_lag=max_lag, Ts=Ts)
    ac = autocorrelation_delay(x, max_lag=mi.lags[-1], Ts=Ts)
    ac_e = autocorrelation_delay(x, max_lag=mi.lags[-1], criterion="1/e", Ts=Ts)
    seg = x[-whole("max_validation_samples", max_validation_samples, 64):]
    tried = _delay_candidates(x, mi, ac, ac_e, delay_method, delay_fallback and validate)
    kept, fnn, cao, cands = _choose_delay(x, seg, Ts, tried, max_dim, Ns, ridges,
                                          validation_base(base), warmup, screen=validate)
    lag = kept.lag
    notes = [_delay_note(kept, cands, Ts, mi, ac)]
    notes.append(f"false nearest neighbours suggest q = {fnn.dim} ({fnn.method}); "
                 f"Cao's E1 suggests q = {cao.dim} ({cao.method})"
                 + ("" if cao.deterministic else "; E2 stays near 1: the series looks random"))
    tau = seconds(lag, Ts)
    val, err, pers = None, math.nan, math.nan
    if validate:
        val, (q, N, ridge), err, pers, note = _validate_choice(
            seg, x.size, Ts, tau, fnn, cao, qs, max_dim, Ns, ridges, base, warmup)
        notes.append(note)
        base = _fillable(base, seg, Ts, tau, q, N, warmup, notes)
        if choose_gate:
            base, err, pers = _choose_as_run(seg, Ts, tau, (q, N, ridge), base, warmup, err,
                                             pers, notes)
    else:
        q, N, ridge = max(fnn.dim, cao.dim), max(base.N, max(fnn.dim, cao.dim) + 1), base.ridge
        notes.append(f"no validation: q = the larger suggestion, N = {N}, ridge = {ridge:g}")
    params = dataclasses.replace(base, q=q, tau=tau, N=N, ridge=ridge).validate(Ts)
    return Recommendation(Ts=float(Ts), params=params, lag=int(lag), mutual_information=mi,
                          autocorrelation=ac, fnn=fnn, cao=cao, validation=val,
                          notes=tuple(notes), delay_rule=kept.rule, delay_candidates=cands,
                          nrmse=err, persistence=pers)


#: A gate or search other than the base's is recommended only when its one-step NRMSE as it
#: runs is below the base's by more than this fraction (:func:`_choose_as_run`).
AS_RUN_GAIN = 0.05
#: The recommendation names the estimate unless the as-run NRMSE is below persistence's by
#: more than this fraction (:attr:`Recommendation.helps`): an equal score is persistence.
HELPS_MARGIN = 0.01


def _choose_as_run(seg, Ts, tau, choice, base, warmup, err, pers, notes: list):
    """(settings, as-run NRMSE, persistence's): ``base`` or, of the gate off, the exact search
    and both, the one whose one-step NRMSE as it runs is least when it beats ``base``'s
    ``err`` by more than :data:`AS_RUN_GAIN` (the 0.2 gate turns a noisy map's or a short
    series' predictions into persistence: pyEDM's block_3sp 1.84 with it, 0.56 without)."""
    q, N, ridge = choice
    best, best_err = base, err
    for over in ({"gate": 0.0}, {"search": "exact"}, {"gate": 0.0, "search": "exact"}):
        trial = dataclasses.replace(base, **over)
        if trial == base:
            continue
        run = validate_predictor(seg, Ts, tau, qs=(q,), Ns=(N,), ridges=(ridge,), base=trial,
                                 warmup=warmup)
        e = float(run.nrmse[0, 0, 0])
        if e < best_err and e < (1.0 - AS_RUN_GAIN) * err:
            best, best_err = trial, e
    if best is not base:
        notes.append(f"as it runs: gate {best.gate:g}, {best.search} search give NRMSE "
                     f"{best_err:.3g} against {err:.3g} with gate {base.gate:g}, {base.search}")
    return best, best_err, pers


def _fillable(base: AttractorParams, seg, Ts, tau, q, N, warmup, notes: list) -> AttractorParams:
    """``base`` with ``min_library`` lowered to what the validation ran with when the series is
    too short to fill the production one (a 200-sample series and min_library 200: the
    predictor would never switch on, pure persistence), so that the recommendation runs as it
    was scored; a note says so."""
    _, used = _warmup_split(seg, Ts, tau, (q,), (N,), base, warmup, 5)
    if used >= base.min_library:
        return base
    notes.append(f"min_library {base.min_library} -> {used}: the series' first "
                 f"{warmup:.0%} cannot fill {base.min_library} library points; the "
                 f"validation ran with {used}")
    return dataclasses.replace(base, min_library=used)


def _validate_choice(seg, n, Ts, tau, fnn, cao, qs, max_dim, Ns, ridges, base, warmup):
    """The validation over the grid (gate off), the choice (q, N, ridge) after the geometric
    floor, its NRMSE as it runs and persistence's, and the note that says so."""
    lo, hi = min(fnn.dim, cao.dim), max(fnn.dim, cao.dim)
    if qs is None:
        qs = tuple(range(1, min(max_dim, hi + 1) + 1))
    val = validate_predictor(seg, Ts, tau, qs=qs, Ns=Ns, ridges=ridges,
                             base=validation_base(base), warmup=warmup, prefer_q=lo)
    choice = _geometric_floor(val, lo)
    q, N, ridge = choice
    run = validate_predictor(seg, Ts, tau, qs=(q,), Ns=(N,), ridges=(ridge,), base=base,
                             warmup=warmup)
    err = float(run.nrmse[0, 0, 0])
    note = _validation_note(val, seg.size, n, warmup, qs, lo, base, err, choice)
    return val, choice, err, run.persistence, note


def _geometric_floor(val: Validation, lo: int) -> tuple:
    """(q, N, ridge): the validation's choice, or the smaller geometric dimension ``lo`` (with
    its best N and ridge) when the choice is below it and forecasts better by less than a
    factor :data:`DELAY_FACTOR`. One step ahead on a smooth flow, a delay vector too short to
    embed the attractor can forecast well (Lorenz x at dt = 0.01 over 30 time units: q = 2 by
    1.8x over q = 3 for some starts, where false nearest neighbours and Cao both say 3); as with
    the delay, the geometry stands unless validation shows a clear gain."""
    if val.q >= lo or lo not in val.qs:
        return val.q, val.N, val.ridge
    per_q = val.nrmse_vs_q()
    i = val.qs.index(lo)
    if not per_q[i] <= DELAY_FACTOR * per_q[val.qs.index(val.q)]:
        return val.q, val.N, val.ridge
    iN, ir = np.unravel_index(np.nanargmin(val.nrmse[i]), val.nrmse[i].shape)
    return lo, val.Ns[int(iN)], val.ridges[int(ir)]


def _validation_note(val, n_seg, n, warmup, qs, lo, base, err, choice) -> str:
    q, N, ridge = choice
    where = "" if n_seg == n else f" of the newest {n_seg} samples"
    per_q = val.nrmse_vs_q()
    err_q = float(per_q[val.qs.index(q)])
    gate = f"; with the gate {base.gate:g} as it runs: {err:.3g}" if base.gate > 0 else ""
    floor = "" if q == val.q else (
        f"; raised from q = {val.q} (NRMSE {per_q[val.qs.index(val.q)]:.3g}) to the geometric "
        f"q = {lo}: less than a factor {DELAY_FACTOR:g} worse")
    return (f"one-step validation (gate off) on the last {1 - warmup:.0%}{where} over q in "
            f"{list(qs)} gives q = {q}, N = {N}, ridge = {ridge:g}: NRMSE {err_q:.3g} (best {val.best_nrmse:.3g}, "
            f"persistence {val.persistence:.3g}{gate}); of the q within {val.tolerance:.2g} of "
            f"the best, the one nearest the geometric q = {lo}{floor}")
