"""Scenarios as small data objects, loaded from TOML and overridable with ``--set``.

A scenario file has these tables (every key optional except ``scenario.name``)::

    [scenario]            name, t_end (s), metrics_from (s; default t_end / 2), modes (list), master
                          ("gauss-seidel" | "jacobi"), comm_divisor (communication steps
                          per controller sample, >= 1), solver_step (s), x0 (4 floats),
                          auto_warmup (s, default 20: the warm-up of ``auto`` modes)
    [controller]          controller FMU parameters by their FMU names (Ts, dob_cutoff, q, ...)
    [plant]               plant parameters by their FMU names (m1, b2, fc1, Jm1, ...)
    [modes.<mode>]        controller overrides for one mode; a mode's ``predictor`` defaults to
                          its own name (none, estimate, linear, attractor, attractor_literal,
                          auto)
    [[variants]]          optional list of runs of the whole mode set, each a table with a
                          ``label`` and ``controller`` / ``plant`` overrides (the ts-sweep)
    [noise]               measurement noise the harness adds between the FMUs (plant outputs
                          -> controller inputs): theta_sigma (rad), omega_sigma (rad/s), seed
    [disturbance]         external disturbance torque on the plant's d_ext inputs: source
                          (none | file | lorenz | mackey-glass | rossler | square), file (CSV t, d1[, d2]),
                          rms (N m), time_scale (s), joint (1 | 2), seed; see
                          ``harness.scenario.disturbances`` (the SSP engines refuse both tables)
    [encoder]             an encoder between plant and controller: bits (counts per
                          revolution 2^bits), rate (difference | input); see
                          ``harness.scenario.encoder`` (the SSP engines refuse it)
    [reference.axis1|2]   a reference per axis written to theta*_ref: amps (rad), freqs
                          (Hz), phases (rad), or file (CSV t, r); the runs get ref_source =
                          "input"; see ``harness.scenario.reference_input`` (the SSP engines refuse it)

``predictor = "auto"`` (any controller table; the bare mode name ``auto`` means the same) is
a scenario-level setting, not a controller FMU predictor: ``harness.engine.auto`` resolves
it before the run to ``attractor`` with q, tau, N and ridge chosen on a warm-up run of
``auto_warmup`` s. It is validated as ``attractor`` with the run's other values, and needs
``ref_ramp < auto_warmup <= t_end`` with at least ``auto_embedding.MIN_SAMPLES`` samples after
the ramp.

Unknown tables or keys, wrong types and bad values raise :class:`ScenarioError` naming the key,
before any FMU is loaded. Besides each value's own range:

- a mode name (in ``scenario.modes`` and each ``[modes.<name>]``) is 1 to 64 letters, digits,
  ``_`` or ``-``, starting with a letter (:data:`MODE_NAME_PATTERN`: it becomes a file name
  and a ``--set modes.<name>.key`` path); a variant label is 1 to 64 printable characters;
- the record of every run must fit in :data:`MAX_RECORD_BYTES` (2 GB): ``t_end / Ts``
  samples x ``len(COLUMNS)`` = 16 recorded signals x 8 bytes, so ``t_end <= 156250 s`` at
  Ts = 10 ms (a rule on the kept record only: the engines hold further buffers while a run
  goes, so the peak is larger); and ``t_end`` must cover at least one controller sample.
"""
from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from dobcore.errors import DobError
from dobcore.fmu.variables import PARAMETERS
from dobcore.params import PREDICTOR_KINDS
from plant_model.reference import PlantParams

from harness import resources
from harness.engine.auto import AUTO, MIN_SAMPLES, warmup_segment
from harness.scenario.disturbances import (
    DisturbanceError,
    check_disturbance_table,
    check_noise_table,
    disturbance_of,
)
from harness.engine.record import COLUMNS
from harness.scenario.runspec import X0_NAMES, RunSpec, spec_of
from harness.scenario.encoder import EncoderError, check_encoder_table
from harness.scenario.reference_input import ScenarioReferenceError, check_reference_table, reference_of

__all__ = ["Scenario", "ScenarioError", "load_scenario", "builtin_scenarios", "apply_set",
           "SCENARIO_DIR", "MAX_RECORD_BYTES", "MODE_NAME_PATTERN", "check_mode_name", "RunSpec"]

SCENARIO_DIR = resources.SCENARIO_DIR  # the built-in scenarios (checkout or installed package)
_CONTROLLER_KEYS = {p.name: p for p in PARAMETERS}
_PLANT_KEYS = {f.name for f in fields(PlantParams)} | set(X0_NAMES) | {"solver_step"}
_MASTERS = ("gauss-seidel", "jacobi", "plant-first")
#: What a scenario's ``predictor`` may be: the controller's kinds and ``auto``.
_MODE_KINDS = PREDICTOR_KINDS + (AUTO,)
#: A mode name: a letter, then letters, digits, '_' or '-' (a TOML bare key), 64 at most.
MODE_NAME_PATTERN = r"[A-Za-z][A-Za-z0-9_-]{0,63}"
_MODE_NAME = re.compile(MODE_NAME_PATTERN)
_MODE_NAME_RULE = "1 to 64 letters, digits, '_' or '-', starting with a letter"
_LABEL_MAX = 64
#: The largest record one run may keep: samples (t_end / Ts) x len(COLUMNS) x 8 bytes.
MAX_RECORD_BYTES = 2 * 10**9


class ScenarioError(ValueError):
    """A scenario file or ``--set`` value is wrong; the message names the key."""


def _shown(text: str, most: int = 40) -> str:
    """``text`` for a one-line message: its repr (control characters escaped), cut to
    ``most`` characters with the length said."""
    if len(text) <= most:
        return repr(text)
    return f"{text[:most]!r}... ({len(text)} characters)"


def check_mode_name(name, where: str) -> None:
    """ScenarioError unless ``name`` matches :data:`MODE_NAME_PATTERN`."""
    if not isinstance(name, str):
        raise ScenarioError(f"{where} = {name!r}: a mode name is a string of {_MODE_NAME_RULE}")
    if not _MODE_NAME.fullmatch(name):
        raise ScenarioError(f"{where} = {_shown(name)}: not allowed as a mode name: "
                            f"{_MODE_NAME_RULE}")


def _check_label(label, where: str) -> None:
    if not isinstance(label, str) or not 1 <= len(label) <= _LABEL_MAX \
            or not label.isprintable():
        shown = _shown(label) if isinstance(label, str) else repr(label)
        raise ScenarioError(f"{where} = {shown}: a variant label is 1 to {_LABEL_MAX} printable "
                            f"characters (no control characters)")


def _gb(n_bytes: float) -> str:
    if not math.isfinite(n_bytes):
        return f"{n_bytes} bytes"
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} bytes"


@dataclass(frozen=True)
class Variant:
    label: str
    controller: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)
    #: keys of the scenario's [encoder] table this variant changes (bits, rate, seed)
    encoder: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    """One study: a set of modes run on one plant, optionally for several variants."""

    name: str
    t_end: float = 60.0
    #: start of the metrics window (s); None (not given) means half of t_end
    metrics_from: float | None = None
    modes: tuple = ("none", "estimate", "linear", "attractor", "attractor_literal")
    master: str = "gauss-seidel"
    comm_divisor: int = 1
    solver_step: float = 0.25e-3
    x0: tuple = (0.0, 0.0, 0.0, 0.0)
    auto_warmup: float = 20.0
    controller: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)
    mode_overrides: dict = field(default_factory=dict)
    variants: tuple = ()
    #: the [noise] and [disturbance] tables, checked (harness.scenario.disturbances)
    noise: dict = field(default_factory=dict)
    disturbance: dict = field(default_factory=dict)
    #: the [encoder] and [reference] tables, checked (harness.scenario.encoder, harness.scenario.reference_input)
    encoder: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.metrics_from is None and isinstance(self.t_end, (int, float)) \
                and not isinstance(self.t_end, bool):
            object.__setattr__(self, "metrics_from", self.t_end / 2)

    # -- what a run needs ---------------------------------------------------------------
    def runs(self):
        """Yield a :class:`harness.scenario.runspec.RunSpec` for every (variant, mode), variants outer;
        the label is "" when the scenario has no variants. A mode's ``predictor`` is its own
        name when that is a predictor kind; the controller values are the scenario's, then the
        variant's, then the mode's overrides; the plant's are the scenario's, then the
        variant's, with x0 and solver_step folded in (:func:`harness.scenario.runspec.fold_plant`).
        A spec unpacks as ``(label, mode, controller, plant)``."""
        for var in self.variants or (Variant(""),):
            for mode in self.modes:
                ctrl = dict(self.controller)
                ctrl.update(var.controller)
                ctrl.setdefault("predictor", mode if mode in _MODE_KINDS else "attractor")
                if mode in _MODE_KINDS:
                    ctrl["predictor"] = mode
                ctrl.update(self.mode_overrides.get(mode, {}))
                if self.reference:
                    ctrl.setdefault("ref_source", "input")
                plant = dict(self.plant)
                plant.update(var.plant)
                spec = spec_of(self, ctrl, plant, label=var.label, mode=mode)
                yield spec.replace(encoder={**self.encoder, **var.encoder}) if var.encoder \
                    else spec

    def settings(self) -> dict:
        """Plain-data view for metrics.json and reports."""
        return {
            "t_end": self.t_end, "metrics_from": self.metrics_from, "modes": list(self.modes),
            "master": self.master, "comm_divisor": self.comm_divisor,
            "solver_step": self.solver_step, "x0": list(self.x0),
            "auto_warmup": self.auto_warmup,
            "controller": dict(self.controller), "plant": dict(self.plant),
            "mode_overrides": copy.deepcopy(self.mode_overrides),
            "variants": [{"label": v.label, "controller": v.controller, "plant": v.plant,
                          **({"encoder": v.encoder} if v.encoder else {})}
                         for v in self.variants],
            "noise": dict(self.noise), "disturbance": dict(self.disturbance),
            "encoder": dict(self.encoder), "reference": copy.deepcopy(self.reference),
        }

    def validate(self) -> "Scenario":
        """Check every value (types, ranges, and that each run's controller and plant
        parameters are valid); raise :class:`ScenarioError` naming the key."""
        self._check_experiment()
        self._check_modes()
        _num("scenario.auto_warmup", self.auto_warmup, positive=True)
        if len(self.x0) != 4:
            raise ScenarioError(f"scenario.x0 = {list(self.x0)!r}: four numbers")
        for i, v in enumerate(self.x0):
            _num(f"scenario.x0[{i}]", v)
        try:  # the tables' values, and a disturbance file read and checked to cover the run
            check_noise_table(self.noise)
            check_disturbance_table(self.disturbance)
            disturbance_of(self)
        except DisturbanceError as exc:
            raise ScenarioError(str(exc)) from None
        try:
            reference_of(self)
        except ScenarioReferenceError as exc:
            raise ScenarioError(str(exc)) from None
        for i, v in enumerate(self.variants):
            if v.encoder and "bits" not in {**self.encoder, **v.encoder}:
                raise ScenarioError(f"variants[{i}].encoder = {v.encoder!r}: bits is needed "
                                    f"(the scenario has no [encoder] table to take it from)")
        for spec in self.runs():
            if self.reference and spec.controller.get("ref_source") != "input":
                raise ScenarioError(f"controller.ref_source = "
                                    f"{spec.controller.get('ref_source')!r} with a [reference] "
                                    f"table (mode {spec.mode}): the reference is written to "
                                    f"theta*_ref, so ref_source is \"input\" (leave it unset)")
            self._check_run(spec)
        return self

    def _check_experiment(self) -> None:
        """t_end, metrics_from, solver_step, master and comm_divisor."""
        _num("scenario.t_end", self.t_end, positive=True)
        _num("scenario.metrics_from", self.metrics_from)
        if not 0 <= self.metrics_from < self.t_end:
            raise ScenarioError(f"scenario.metrics_from = {self.metrics_from!r} must lie in "
                                f"[0, t_end = {self.t_end}) s: set it inside, e.g. --set "
                                f"scenario.metrics_from={self.t_end / 2:g} (half of t_end, "
                                f"what a scenario that does not give metrics_from uses)")
        _num("scenario.solver_step", self.solver_step, positive=True)
        if self.master not in _MASTERS:
            raise ScenarioError(f"scenario.master = {self.master!r}: allowed {', '.join(_MASTERS)}")
        if not isinstance(self.comm_divisor, int) or isinstance(self.comm_divisor, bool) \
                or self.comm_divisor < 1:
            raise ScenarioError(f"scenario.comm_divisor = {self.comm_divisor!r}: a whole number >= 1")

    def _check_modes(self) -> None:
        """Mode names, variant labels, and every table's predictor."""
        if not self.modes:
            raise ScenarioError("scenario.modes is empty: give at least one mode")
        for i, m in enumerate(self.modes):
            check_mode_name(m, f"scenario.modes[{i}]")
        for m in self.mode_overrides:
            check_mode_name(m, "[modes] key")
        for i, v in enumerate(self.variants):
            _check_label(v.label, f"variants[{i}].label")
        for m in self.modes:
            if m not in _MODE_KINDS and "predictor" not in self.mode_overrides.get(m, {}):
                raise ScenarioError(f"scenario.modes: {m!r} is neither a predictor kind "
                                    f"({', '.join(_MODE_KINDS)}) nor a mode with a "
                                    f"[modes.{m}] predictor setting")
        tables = [("controller", self.controller)]
        tables += [(f"modes.{m}", t) for m, t in self.mode_overrides.items()]
        tables += [(f"variants[{i}].controller", v.controller)
                   for i, v in enumerate(self.variants)]
        for where, table in tables:
            if "predictor" in table and table["predictor"] not in _MODE_KINDS:
                raise ScenarioError(f"{where}.predictor = {table['predictor']!r}: allowed "
                                    f"{', '.join(_MODE_KINDS)}")

    def _check_run(self, spec) -> None:
        """One run's controller values (an ``auto`` predictor validated as ``attractor``),
        its record size, an ``auto`` warm-up, and its plant values."""
        where = f" (mode {spec.mode}{', variant ' + spec.label if spec.label else ''})"
        try:
            p = spec.params().validate()
        except DobError as exc:
            raise ScenarioError(f"controller.{exc.name}: {exc}{where}") from None
        self._check_record(p.Ts, where)
        if spec.is_auto():
            self._check_auto_warmup(p, where)
        try:
            plant_params(spec.plant)
        except ValueError as exc:
            raise ScenarioError(f"plant: {exc}{where}") from None

    def _check_record(self, Ts: float, where: str) -> None:
        """At least one controller sample, and a record (t_end / Ts samples x len(COLUMNS)
        signals x 8 bytes) of at most MAX_RECORD_BYTES, for a run of sample time ``Ts``."""
        samples = self.t_end / Ts            # float: no overflow for any finite Ts > 0
        if round(samples) < 1:
            raise ScenarioError(f"scenario.t_end = {self.t_end!r} s is shorter than one "
                                f"controller sample (Ts = {Ts:g} s; t_end / Ts rounds to 0 "
                                f"samples): t_end > {Ts / 2:g} s is needed{where}")
        n_bytes = samples * len(COLUMNS) * 8
        if n_bytes > MAX_RECORD_BYTES:
            most = MAX_RECORD_BYTES / (len(COLUMNS) * 8) * Ts
            raise ScenarioError(
                f"scenario.t_end = {self.t_end!r} s at controller Ts = {Ts:g} s records "
                f"{samples:,.0f} samples x {len(COLUMNS)} signals x 8 bytes = {_gb(n_bytes)}, "
                f"more than the {_gb(MAX_RECORD_BYTES)} a run's record may take: "
                f"t_end <= {most:g} s at this Ts{where}")

    def _check_auto_warmup(self, p, where: str) -> None:
        """``ref_ramp < auto_warmup <= t_end`` and enough samples in between, for an auto run
        whose controller parameters (validated as attractor) are ``p``."""
        w = self.auto_warmup
        if not p.ref_ramp < w <= self.t_end:
            raise ScenarioError(f"scenario.auto_warmup = {w!r} s must lie in (ref_ramp = "
                                f"{p.ref_ramp:g}, t_end = {self.t_end:g}] s{where}")
        k0, k1 = warmup_segment(p.ref_ramp, w, p.Ts)
        if k1 - k0 < MIN_SAMPLES:
            raise ScenarioError(
                f"scenario.auto_warmup = {w!r} s leaves {k1 - k0} samples after the reference "
                f"ramp of {p.ref_ramp:g} s; the embedding selection needs at least "
                f"{MIN_SAMPLES} (auto_warmup >= {p.ref_ramp + MIN_SAMPLES * p.Ts:g} s at "
                f"Ts = {p.Ts:g} s){where}")


def plant_params(values: dict) -> PlantParams:
    """PlantParams from plant-table values (initial state and solver step are not fields)."""
    names = {f.name for f in fields(PlantParams)}
    return PlantParams(**{k: float(v) for k, v in values.items() if k in names})


def _num(key, value, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{key} = {value!r}: a finite number is required")
    if positive and value <= 0:
        raise ScenarioError(f"{key} = {value!r}: must be > 0")


def _check_type(key, value, expected):
    ok = {"Real": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          "Integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "Boolean": lambda v: isinstance(v, bool),
          "String": lambda v: isinstance(v, str)}[expected]
    if not ok(value):
        raise ScenarioError(f"{key} = {value!r}: expected {expected.lower()}")


def _controller_table(table: dict, where: str) -> dict:
    out = {}
    for k, v in table.items():
        if k not in _CONTROLLER_KEYS:
            raise ScenarioError(f"{where}.{k}: unknown controller parameter (known: "
                                f"{', '.join(sorted(_CONTROLLER_KEYS))})")
        _check_type(f"{where}.{k}", v, _CONTROLLER_KEYS[k].type)
        out[k] = float(v) if _CONTROLLER_KEYS[k].type == "Real" else v
    return out


def _plant_table(table: dict, where: str) -> dict:
    out = {}
    for k, v in table.items():
        if k not in _PLANT_KEYS:
            raise ScenarioError(f"{where}.{k}: unknown plant parameter (known: "
                                f"{', '.join(sorted(_PLANT_KEYS))})")
        _num(f"{where}.{k}", v)
        out[k] = float(v)
    return out


_SCENARIO_KEYS = {"name": str, "t_end": float, "metrics_from": float, "modes": list,
                  "master": str, "comm_divisor": int, "solver_step": float, "x0": list,
                  "auto_warmup": float, "description": str}


def from_dict(data: dict) -> Scenario:
    """Build and validate a Scenario from parsed TOML data."""
    data = copy.deepcopy(data)
    unknown = set(data) - {"scenario", "controller", "plant", "modes", "variants", "noise",
                           "disturbance", "encoder", "reference"}
    if unknown:
        raise ScenarioError(f"unknown table(s) {sorted(unknown)}: allowed scenario, controller, "
                            f"plant, modes, variants, noise, disturbance, encoder, reference")
    kw = _scenario_table(data.get("scenario", {}))
    kw["controller"] = _controller_table(data.get("controller", {}), "controller")
    kw["plant"] = _plant_table(data.get("plant", {}), "plant")
    kw["mode_overrides"] = {m: _controller_table(t, f"modes.{m}")
                            for m, t in data.get("modes", {}).items()}
    kw["variants"] = tuple(_variant(i, v) for i, v in enumerate(data.get("variants", [])))
    for name, check in (("noise", check_noise_table), ("disturbance", check_disturbance_table),
                        ("encoder", check_encoder_table), ("reference", check_reference_table)):
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{name} = {table!r}: expected a table [{name}]")
        try:
            kw[name] = check(table, name)
        except (DisturbanceError, EncoderError, ScenarioReferenceError) as exc:
            raise ScenarioError(str(exc)) from None
    return Scenario(**kw).validate()


def _scenario_table(sc: dict) -> dict:
    """The [scenario] table's keys, checked and typed, as Scenario keywords (no description)."""
    kw = {}
    for k, v in sc.items():
        if k not in _SCENARIO_KEYS:
            raise ScenarioError(f"scenario.{k}: unknown key (known: {', '.join(_SCENARIO_KEYS)})")
        want = _SCENARIO_KEYS[k]
        if want is float:
            _num(f"scenario.{k}", v)
            v = float(v)
        elif want is int and (not isinstance(v, int) or isinstance(v, bool)):
            raise ScenarioError(f"scenario.{k} = {v!r}: expected a whole number")
        elif want in (str, list) and not isinstance(v, want):
            raise ScenarioError(f"scenario.{k} = {v!r}: expected {want.__name__}")
        if k != "description":
            kw[k] = tuple(v) if want is list else v
    if "name" not in kw:
        raise ScenarioError("scenario.name is missing")
    return kw


def _variant(i: int, v: dict) -> Variant:
    """Entry ``i`` of [[variants]], checked."""
    extra = set(v) - {"label", "controller", "plant", "encoder"}
    if extra:
        raise ScenarioError(f"variants[{i}]: unknown key(s) {sorted(extra)}")
    enc = v.get("encoder", {})
    try:
        enc = check_encoder_table(dict(enc, bits=enc.get("bits", 14)) if enc else {},
                                  f"variants[{i}].encoder")
    except EncoderError as exc:
        raise ScenarioError(str(exc)) from None
    return Variant(str(v.get("label", f"variant{i}")),
                   _controller_table(v.get("controller", {}), f"variants[{i}].controller"),
                   _plant_table(v.get("plant", {}), f"variants[{i}].plant"),
                   {k: val for k, val in enc.items() if k in v.get("encoder", {})})


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def apply_set(data: dict, assignments) -> dict:
    """Apply ``section.key=value`` overrides (TOML values; bare words are strings)."""
    data = copy.deepcopy(data)
    for a in assignments or ():
        if "=" not in a:
            raise ScenarioError(f"--set {a!r}: expected section.key=value")
        path, text = a.split("=", 1)
        parts = path.strip().split(".")
        if len(parts) < 2:
            raise ScenarioError(f"--set {a!r}: the key needs its section, e.g. controller.q=4")
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {a!r}: {p} is not a table")
        node[parts[-1]] = _parse_value(text.strip())
    return data


def builtin_scenarios() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


def load_scenario(name_or_path: str, assignments=()) -> Scenario:
    """A built-in scenario by name (paper, friction, ts-sweep) or a TOML file by path, with
    ``--set`` overrides applied."""
    known = builtin_scenarios()
    path = known.get(name_or_path, Path(name_or_path))
    if not path.is_file():
        raise ScenarioError(f"scenario {name_or_path!r}: neither a built-in scenario "
                            f"({', '.join(known)}) nor a TOML file")
    return from_dict(apply_set(_read_toml(path), assignments))


#: parsed scenario files by (path, modification time, size): a sweep worker loads the same base
#: scenario for every point (apply_set copies before it changes anything)
_PARSED: dict[tuple, dict] = {}


def _read_toml(path: Path) -> dict:
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    data = _PARSED.get(key)
    if data is None:
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
        if len(_PARSED) > 64:
            _PARSED.clear()
        _PARSED[key] = data
    return data
