"""The points of a sweep: the grid's cartesian product times the Monte Carlo draws, each a
:class:`Task` per mode with a stable key, checked with the scenario loader before anything runs.

A point's random values come from ``numpy.random.default_rng([seed, sample])``; its task records
the seed, the sample index and the exact ``--set`` assignments, so any point re-runs alone with
``attractor-dob run BASE --set ...``.

A base scenario with ``[[variants]]`` (e.g. ``ts-sweep``) is refused by :func:`expand`, before
anything runs: a point is one run per mode and a row is keyed by (point, mode), so a point that
ran every variant would need a variant column, key and plot axis of its own. A variant is a set
of settings, which is what a zipped grid axis is: the error names the axis that sweeps the base's
variants (over a copy of the base without ``[[variants]]``).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.scenario.scenarios import ScenarioError, load_scenario
from .spec import DEFAULT_MAX_POINTS, SweepError, SweepSpec, toml_value

__all__ = ["Task", "expand", "count_runs", "point_key", "draw"]


@dataclass(frozen=True)
class Task:
    """One (point, mode): everything a worker needs, as plain data.

    ``window``: the scored window ``(metrics_from, t_end)`` of the point's scenario in s;
    ``timeout``: the point's wall-clock limit in s (None: none)."""

    key: str
    point: int
    mode: str
    settings: dict
    assignments: tuple
    seed: int | None
    sample: int | None
    base: str
    engine: str
    dist: str | None
    timeout: float | None
    window: tuple = (math.nan, math.nan)
    #: the point's scenario as :func:`expand` loaded and checked it (every mode), so that a
    #: run in the client's process need not parse it again; None: loaded from ``base`` +
    #: ``assignments`` (+ ``local_sets``)
    scenario: object = field(default=None, compare=False, repr=False)
    #: what the point needs by content (:class:`harness.sweep.ship.Shipment`), as submitted;
    #: a worker turns it into local paths (:func:`harness.sweep.ship.localize`)
    shipped: object = None
    #: assignments applied after ``assignments`` that point the scenario's named files at a
    #: worker's local copies (not part of the row)
    local_sets: tuple = ()


def draw(spec: SweepSpec, sample: int) -> dict:
    """The random settings of draw ``sample`` (in the spec's order)."""
    rng = np.random.default_rng([spec.seed, sample])
    out = {}
    for k, d in spec.random.items():
        if d["dist"] == "uniform":
            out[k] = float(rng.uniform(d["low"], d["high"]))
        else:
            out[k] = float(rng.normal(d["mean"], d["std"]))
    return out


def point_key(spec: SweepSpec, settings: dict, mode: str) -> str:
    """Stable hash of what determines a row: base, engine, time settings, fixed + point
    settings and the mode."""
    doc = {"base": Path(spec.base).name if Path(spec.base).is_file() else spec.base,
           "engine": spec.engine, "t_end": spec.t_end, "metrics_from": spec.metrics_from,
           "fixed": spec.fixed, "settings": settings, "mode": mode}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def count_runs(spec: SweepSpec) -> tuple[int, int]:
    """(points, runs = points x modes) of ``spec``."""
    n_grid = math.prod(len(rows) for _, rows in spec.grid.values()) if spec.grid else 1
    n_points = n_grid * max(1, spec.samples)
    return n_points, n_points * len(spec.modes)


def _points_kept(spec: SweepSpec, max_points: int, limit: bool) -> int:
    n_points, n_runs = count_runs(spec)
    if n_runs > max_points and not limit:
        raise SweepError(f"the spec gives {n_points} points x {len(spec.modes)} modes = "
                         f"{n_runs} runs, more than --max-points {max_points}")
    keep = n_points if n_runs <= max_points else max_points // len(spec.modes)
    if keep < 1:
        raise SweepError(f"--max-points {max_points} is fewer than one point's "
                         f"{len(spec.modes)} runs (one per mode)")
    return keep


def _head(spec: SweepSpec) -> list[str]:
    """The assignments every point starts with: modes, the window, the fixed settings."""
    head = [f"scenario.modes={toml_value(list(spec.modes))}"]
    if spec.t_end is not None:
        head.append(f"scenario.t_end={float(spec.t_end)!r}")
    if spec.metrics_from is not None:
        head.append(f"scenario.metrics_from={float(spec.metrics_from)!r}")
    return head + [f"{k}={toml_value(v)}" for k, v in spec.fixed.items()]


def _settings(spec: SweepSpec):
    """Each point's settings (grid values, then the draw's), in the order of the grid, then
    the draws; with the draw's sample index (None without [random])."""
    axes = list(spec.grid.values())
    for combo in itertools.product(*[rows for _, rows in axes]):
        grid_settings = {}
        for (keys, _), values in zip(axes, combo):
            grid_settings.update(zip(keys, values))
        for sample in (range(spec.samples) if spec.samples else [None]):
            settings = dict(grid_settings)
            if sample is not None:
                settings.update(draw(spec, sample))
            yield settings, sample


def _point_tasks(spec: SweepSpec, point: int, settings: dict, sample, head) -> list[Task]:
    assigns = tuple(head + [f"{k}={toml_value(v)}" for k, v in settings.items()])
    try:
        scenario = load_scenario(spec.base, assigns)
    except ScenarioError as exc:
        raise SweepError(f"point {point} ({describe(settings)}): {exc}") from None
    if scenario.variants:
        raise SweepError(variants_message(spec.base, scenario.variants))
    window = (float(scenario.metrics_from), float(scenario.t_end))
    return [Task(point_key(spec, settings, mode), point, mode, settings, assigns,
                 spec.seed if sample is not None else None, sample, spec.base, spec.engine,
                 spec.dist, spec.timeout, window, scenario) for mode in spec.modes]


def expand(spec: SweepSpec, max_points: int = DEFAULT_MAX_POINTS, *,
           limit: bool = False) -> list[Task]:
    """All (point, mode) tasks, each point checked with ``load_scenario`` first.

    More runs than ``max_points``: a SweepError, or with ``limit`` the tasks of the first
    ``max_points // len(modes)`` points (in the order of the grid, then the draws), so that a
    later ``--resume`` with a larger limit runs the rest."""
    keep = _points_kept(spec, max_points, limit)
    head = _head(spec)
    tasks = []
    for point, (settings, sample) in enumerate(_settings(spec)):
        if point >= keep:
            break
        tasks += _point_tasks(spec, point, settings, sample, head)
    return tasks


def variants_message(base: str, variants) -> str:
    """Why a base with [[variants]] cannot be swept, and the zipped axis that sweeps them."""
    labels = ", ".join(v.label for v in variants)
    msg = (f"sweep.base = {Path(base).stem if Path(base).is_file() else base!r} has "
           f"{len(variants)} [[variants]] ({labels}); a sweep point is one run per mode, so a "
           f"base with variants cannot be swept: use a copy of the base without [[variants]] "
           f"and sweep them as one zipped [grid] axis")

    def keys_of(v):
        return [f"controller.{k}" for k in v.controller] + [f"plant.{k}" for k in v.plant]
    keys = keys_of(variants[0])
    if keys and all(keys_of(v) == keys for v in variants):
        rows = [[*v.controller.values(), *v.plant.values()] for v in variants]
        msg += f", e.g. {json.dumps(','.join(keys))} = {toml_value(rows)}"
    return msg


def describe(settings: dict) -> str:
    """``key=value, ...`` of a point's settings (for messages)."""
    return ", ".join(f"{k}={v!r}" for k, v in settings.items())
