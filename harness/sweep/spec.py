"""The sweep spec file: parse it and check its structure, reporting every problem at once.

A spec is a TOML file (the reference with a spec to copy: docs/use/sweeps.md)::

    [sweep]
    base = "paper"                 # a scenario name or TOML path (harness/scenario/scenarios.py)
    modes = ["estimate", "attractor"]   # default: the base scenario's modes
    engine = "harness"             # "harness" (default: the FMUs in dist/) | "reference" (plain Python)
    dist = "dist"                  # folder with the FMUs (default: the repo's dist/; or --dist)
    window = [15.0, 30.0]          # the scored window [metrics_from, t_end] in s (or the two keys:)
    t_end = 30.0                   # optional overrides of the base scenario
    metrics_from = 15.0
    seed = 1                       # Monte Carlo seed (default 0)
    timeout = 300.0                # per-point wall-clock limit in s (default: none)

    [fixed]                        # settings applied to every point
    "plant.Jm1" = 0.4

    [grid]                         # cartesian product of the listed values
    "controller.dob_cutoff" = [50.0, 100.0, 200.0]
    # one axis that moves several settings together (a "zipped" axis):
    "controller.Ts,controller.library_size" = [[0.005, 5000], [0.01, 2500]]

    [random]                       # Monte Carlo: `samples` draws (times every grid point)
    samples = 100
    "plant.Jm1" = { dist = "uniform", low = 0.3, high = 0.7 }
    "plant.b2"  = { dist = "normal", mean = 0.1, std = 0.02 }

:func:`load_spec` checks the structure (tables, keys, types, ranges) and collects every problem
it finds before it raises one :class:`SweepError` that lists them all; the settings themselves
are checked against the scenario by :func:`harness.sweep.expand.expand`.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from harness.scenario.scenarios import ScenarioError, check_mode_name, load_scenario

__all__ = ["SweepError", "SweepSpec", "load_spec", "toml_value", "DEFAULT_MAX_POINTS",
           "ENGINES", "STATUSES"]

DEFAULT_MAX_POINTS = 5000
ENGINES = ("harness", "reference")
#: a row's status: ok | diverged (short or non-finite record) | failed (an error) | timeout
STATUSES = ("ok", "diverged", "failed", "timeout")
_SWEEP_KEYS = ("base", "modes", "engine", "window", "t_end", "metrics_from", "seed", "timeout",
               "dist", "description")
_TABLES = ("sweep", "fixed", "grid", "random")
_DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std")}


class SweepError(ValueError):
    """A sweep spec or option is wrong (the message names the key and what is allowed), or the
    cluster is unreachable (the message names the address).

    ``problems``: every problem found, one line each; the message is the one problem, or
    ``"N problems in SPEC: (1) ...; (2) ..."``."""

    def __init__(self, problems, source: str | None = None):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        if len(self.problems) == 1:
            text = self.problems[0]
        else:
            where = f" in {source}" if source else ""
            text = (f"{len(self.problems)} problems{where}: "
                    + "; ".join(f"({i}) {p}" for i, p in enumerate(self.problems, 1)))
        super().__init__(text)


@dataclass(frozen=True)
class SweepSpec:
    """A parsed spec. Times in s; ``grid``: axis name -> (keys tuple, list of value tuples);
    ``random``: key -> distribution table; ``samples``: Monte Carlo draws per grid point."""

    path: str
    base: str
    modes: tuple
    engine: str = "harness"
    t_end: float | None = None
    metrics_from: float | None = None
    seed: int = 0
    timeout: float | None = None
    dist: str | None = None
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    samples: int = 0

    @property
    def swept(self) -> list[str]:
        """The settings that name the plot axes: the first key of each grid axis, then the
        random keys."""
        return [keys[0] for keys, _ in self.grid.values()] + list(self.random)

    @property
    def window(self) -> tuple[float | None, float | None]:
        """The scored window ``(metrics_from, t_end)`` in s as the spec gives it (None: the
        base scenario's)."""
        return self.metrics_from, self.t_end


def toml_value(v) -> str:
    """``v`` written as a TOML value (numbers, booleans, strings, lists of them)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise SweepError(f"value {v!r}: only numbers, booleans, strings and lists can be swept")


class _Problems(list):
    """The problems of a spec, collected while it is read (one line each)."""

    def number(self, where: str, v, *, positive: bool = False, low: float | None = None) -> bool:
        """Whether ``v`` is a finite number (> 0 with ``positive``, >= ``low``); if not, say so."""
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.append(f"{where} = {v!r}: a finite number is required")
            return False
        if positive and v <= 0:
            self.append(f"{where} = {v!r}: must be > 0")
            return False
        if low is not None and v < low:
            self.append(f"{where} = {v!r}: must be >= {low:g}")
            return False
        return True

    def whole(self, where: str, v) -> bool:
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            self.append(f"{where} = {v!r}: a whole number >= 0")
            return False
        return True

    def setting_key(self, key, where: str) -> bool:
        if not isinstance(key, str) or key.count(".") < 1 or not all(key.split(".")):
            self.append(f"{where}.{key!r}: a setting is 'section.key', e.g. controller.q")
            return False
        return True

    def value(self, where: str, v) -> bool:
        try:
            toml_value(v)
        except SweepError as exc:
            self.append(f"{where}: {exc}")
            return False
        return True


def _read(path: Path) -> dict:
    if not path.is_file():
        raise SweepError(f"sweep spec {str(path)!r}: no such file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SweepError(f"{path}: not UTF-8 text: {exc}") from None


def _table(data: dict, name: str, P: _Problems) -> dict:
    t = data.get(name, {})
    if not isinstance(t, dict):
        P.append(f"{name} = {t!r}: a table [{name}]")
        return {}
    return t


def _base(sw: dict, path: Path, P: _Problems) -> str:
    base = sw.get("base", "paper")
    if not isinstance(base, str):
        P.append(f"sweep.base = {base!r}: a scenario name or path")
        return "paper"
    if not Path(base).is_absolute() and (path.parent / base).is_file():
        return str((path.parent / base).resolve())
    return base


def _modes(sw: dict, base: str, P: _Problems) -> tuple:
    modes = sw.get("modes")
    if modes is not None and (not isinstance(modes, list) or not modes):
        P.append(f"sweep.modes = {modes!r}: a non-empty list of mode names")
        return ()
    for i, m in enumerate(modes or ()):
        try:
            check_mode_name(m, f"sweep.modes[{i}]")
        except ScenarioError as exc:
            P.append(str(exc))
    if modes is None:
        try:
            return tuple(load_scenario(base).modes)
        except ScenarioError as exc:
            P.append(f"sweep.base: {exc}")
            return ()
    return tuple(modes)


def _window(sw: dict, P: _Problems) -> tuple[float | None, float | None]:
    """``(metrics_from, t_end)`` from ``window = [from, to]`` or from the two keys."""
    if "window" not in sw:
        t_end, mf = sw.get("t_end"), sw.get("metrics_from")
        ok_t = t_end is None or P.number("sweep.t_end", t_end, positive=True)
        ok_m = mf is None or P.number("sweep.metrics_from", mf)
        return (mf if ok_m else None), (t_end if ok_t else None)
    w = sw["window"]
    both = [k for k in ("t_end", "metrics_from") if k in sw]
    if both:
        P.append(f"sweep.window and sweep.{' and sweep.'.join(both)}: give the scored window "
                 f"once, either window = [metrics_from, t_end] or the two keys")
    if not isinstance(w, list) or len(w) != 2:
        P.append(f"sweep.window = {w!r}: [from, to] in s, the window the metrics score "
                 f"(metrics_from, t_end)")
        return None, None
    if not (P.number("sweep.window[0]", w[0], low=0.0) and P.number("sweep.window[1]", w[1],
                                                                     positive=True)):
        return None, None
    if not w[0] < w[1]:
        P.append(f"sweep.window = {w!r}: empty, from {w[0]} >= to {w[1]}")
        return None, None
    return float(w[0]), float(w[1])


def _sweep_table(sw: dict, path: Path, P: _Problems) -> dict:
    """The fields of :class:`SweepSpec` that ``[sweep]`` gives."""
    for k in sw:
        if k not in _SWEEP_KEYS:
            P.append(f"sweep.{k}: unknown key (known: {', '.join(sorted(_SWEEP_KEYS))})")
    base = _base(sw, path, P)
    engine = sw.get("engine", "harness")
    if engine not in ENGINES:
        P.append(f"sweep.engine = {engine!r}: allowed {', '.join(ENGINES)}")
    metrics_from, t_end = _window(sw, P)
    seed = sw.get("seed", 0)
    P.whole("sweep.seed", seed)
    timeout = sw.get("timeout")
    if timeout is not None:
        P.number("sweep.timeout", timeout, positive=True)
    dist = sw.get("dist")
    if dist is not None and not isinstance(dist, str):
        P.append(f"sweep.dist = {dist!r}: a folder path")
    return {"base": base, "modes": _modes(sw, base, P), "engine": engine, "t_end": t_end,
            "metrics_from": metrics_from, "seed": seed, "timeout": timeout, "dist": dist}


def _fixed(table: dict, P: _Problems) -> dict:
    for k, v in table.items():
        if P.setting_key(k, "fixed"):
            P.value(f"fixed.{k!r}", v)
    return dict(table)


def _grid_axis(name: str, values, P: _Problems):
    """``(keys, rows)`` of one grid axis, or None when it has a problem."""
    keys = tuple(s.strip() for s in name.split(","))
    if not all([P.setting_key(k, "grid") for k in keys]):
        return None
    if not isinstance(values, list):
        P.append(f"grid.{name!r} = {values!r}: a list of values")
        return None
    if not values:
        P.append(f"grid.{name!r}: empty list of values (an empty range)")
        return None
    rows = []
    for v in values:
        if len(keys) > 1 and (not isinstance(v, list) or len(v) != len(keys)):
            P.append(f"grid.{name!r}: each value must be a list of {len(keys)} (one per key), "
                     f"got {v!r}")
            return None
        tup = tuple(v) if len(keys) > 1 else (v,)
        if not all([P.value(f"grid.{name!r}", x) for x in tup]):
            return None
        rows.append(tup)
    if len(set(map(repr, rows))) != len(rows):
        P.append(f"grid.{name!r}: repeated values {values!r}")
        return None
    return keys, rows


def _distribution(k: str, d, P: _Problems) -> None:
    if not isinstance(d, dict):
        P.append(f"random.{k} = {d!r}: a table like {{dist = \"uniform\", low = 0, high = 1}}")
        return
    kind = d.get("dist")
    need = _DISTRIBUTIONS.get(kind)
    if need is None:
        P.append(f"random.{k}.dist = {kind!r}: allowed {', '.join(_DISTRIBUTIONS)}")
        return
    extra = set(d) - {"dist", *need}
    if extra:
        P.append(f"random.{k}: unknown key(s) {sorted(extra)} for dist = {kind!r} "
                 f"(expected {', '.join(need)})")
    missing = [n for n in need if n not in d]
    for n in missing:
        P.append(f"random.{k}.{n} is missing")
    if missing or not all([P.number(f"random.{k}.{n}", d[n]) for n in need]):
        return
    if kind == "uniform" and not d["low"] < d["high"]:
        P.append(f"random.{k}: empty range, low = {d['low']} >= high = {d['high']}")
    if kind == "normal" and not d["std"] > 0:
        P.append(f"random.{k}.std = {d['std']}: must be > 0")


def _random(table: dict, P: _Problems) -> tuple[dict, int]:
    rnd = dict(table)
    samples = rnd.pop("samples", 0)
    if not P.whole("random.samples", samples):
        samples = 0
    elif rnd and samples == 0:
        P.append("random.samples is missing or 0: give the number of Monte Carlo draws")
    if samples and not rnd:
        P.append("random.samples is set but no random setting is given")
    for k, d in rnd.items():
        if P.setting_key(k, "random"):
            _distribution(k, d, P)
    return rnd, samples


def _overlaps(fixed: dict, grid: dict, rnd: dict, P: _Problems) -> None:
    seen = list(fixed) + [k for ks, _ in grid.values() for k in ks] + list(rnd)
    dup = {k for k in seen if seen.count(k) > 1}
    if dup:
        P.append(f"setting(s) {sorted(dup)} appear in more than one of fixed, grid, random")


def load_spec(path) -> SweepSpec:
    """Parse and check a spec's structure (the settings are checked by ``expand``).

    Raises one :class:`SweepError` naming every problem found (its ``problems`` list them);
    a missing file or text that is not TOML is reported alone."""
    path = Path(path)
    data = _read(path)
    P = _Problems()
    unknown = sorted(set(data) - set(_TABLES))
    if unknown:
        P.append(f"unknown table(s) {unknown}: allowed {', '.join(sorted(_TABLES))}")
    head = _sweep_table(_table(data, "sweep", P), path, P)
    fixed = _fixed(_table(data, "fixed", P), P)
    grid = {}
    for name, values in _table(data, "grid", P).items():
        axis = _grid_axis(name, values, P)
        if axis is not None:
            grid[name] = axis
    rnd, samples = _random(_table(data, "random", P), P)
    _overlaps(fixed, grid, rnd, P)
    if not data.get("grid") and not rnd:
        P.append("the spec sweeps nothing: give a [grid] or a [random] table")
    if P:
        raise SweepError(P, source=path.name)
    return SweepSpec(str(path), fixed=fixed, grid=grid, random=rnd, samples=samples, **head)
