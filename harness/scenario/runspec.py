"""One run of a scenario as one object: :class:`RunSpec`.

:meth:`harness.scenario.scenarios.Scenario.runs` yields one :class:`RunSpec` per (variant, mode); an
engine (:func:`harness.engine.make_engine`) runs it with ``Engine.run(spec)``; the report
draws each run's figures from its own spec. Everything a run needs is in it: the controller's
FMU parameter values, the plant's FMU parameter values with the initial state and the solver
step folded in (:func:`fold_plant`, the one place where the scenario's ``x0`` and
``solver_step`` meet the plant table), the experiment (``t_end``, the master ordering and the
communication steps per sample), the exogenous inputs and the resolved sample time, embedding
delay and dimension of that run.

A spec also unpacks as the tuple ``(label, mode, controller, plant)`` that ``runs()`` yielded
before it existed (``for label, mode, ctrl, plant in scenario.runs()``), so callers written for
that keep working.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

__all__ = ["RunSpec", "fold_plant", "spec_of", "X0_NAMES"]

#: The plant's initial-state parameters, in the order of a scenario's ``x0``.
X0_NAMES = ("theta1_0", "theta2_0", "omega1_0", "omega2_0")


def fold_plant(plant: dict, x0=None, solver_step: float | None = None) -> dict:
    """The plant's FMU parameter values: ``x0 = (theta1, theta2, omega1, omega2)`` (rad, rad/s)
    as theta1_0..omega2_0 and ``solver_step`` (s), each where ``plant`` does not set it itself
    (the plant table wins, so a sweep over ``plant.theta1_0`` takes effect), then ``plant``.
    ``None`` leaves that part to the FMU's start values. ValueError for an ``x0`` that is not
    four numbers."""
    out = {}
    if x0 is not None:
        x0 = tuple(x0)
        if len(x0) != 4:
            raise ValueError(f"x0 = {list(x0)!r}: four numbers (theta1, theta2, omega1, omega2)")
        out.update(zip(X0_NAMES, map(float, x0)))
    if solver_step is not None:
        out["solver_step"] = float(solver_step)
    out.update(plant)
    return out


def _controller_params(controller: dict):
    """ControllerParams of these values; an ``auto`` predictor read as ``attractor`` (its
    embedding is chosen before the run, :mod:`harness.engine.auto`)."""
    from dobcore.fmu.variables import params_from_values
    values = dict(controller)
    if values.get("predictor") == "auto":
        values["predictor"] = "attractor"
    return params_from_values(values)


@dataclass(frozen=True)
class RunSpec:
    """One run: what an engine needs and what the report draws it with.

    ``label`` is the variant's ("" when the scenario has none), ``mode`` the mode name;
    ``controller`` and ``plant`` are FMU parameter values by name (``plant`` holds
    theta1_0..omega2_0 and solver_step); ``t_end`` and ``metrics_from`` in s; ``master``
    "gauss-seidel" | "jacobi"; ``comm_divisor`` communication steps per controller sample;
    ``noise`` and ``disturbance`` the scenario's checked tables (:mod:`harness.scenario.disturbances`);
    ``auto_warmup`` (s) the warm-up of an ``auto`` predictor; ``encoder`` and ``reference`` the
    scenario's checked tables (:mod:`harness.scenario.encoder`, :mod:`harness.scenario.reference_input`). ``Ts`` (s), ``tau`` (s) and
    ``q`` are derived from ``controller`` (the FMU's defaults where it is silent), so
    ``dataclasses.replace(spec, controller=...)`` keeps them true.
    """

    label: str
    mode: str
    controller: dict
    plant: dict
    t_end: float
    metrics_from: float
    master: str = "gauss-seidel"
    comm_divisor: int = 1
    noise: dict = field(default_factory=dict)
    disturbance: dict = field(default_factory=dict)
    auto_warmup: float = 20.0
    encoder: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)
    Ts: float = field(init=False)
    tau: float = field(init=False)
    q: int = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "controller", dict(self.controller))
        object.__setattr__(self, "plant", dict(self.plant))
        p = _controller_params(self.controller)
        object.__setattr__(self, "Ts", float(p.Ts))
        object.__setattr__(self, "tau", float(p.attractor.tau))
        object.__setattr__(self, "q", int(p.attractor.q))

    # -- derived --------------------------------------------------------------------------
    @property
    def key(self) -> str:
        """The run's name in records, metrics.json and file names: ``label/mode`` or ``mode``."""
        return f"{self.label}/{self.mode}" if self.label else self.mode

    @property
    def lag(self) -> int:
        """The embedding delay in samples, round(tau / Ts), at least 1."""
        ratio = self.tau / self.Ts if self.Ts > 0 else math.nan
        return max(1, int(round(ratio))) if math.isfinite(ratio) else 1

    @property
    def samples(self) -> int:
        """Controller samples of the run, round(t_end / Ts)."""
        return int(round(self.t_end / self.Ts))

    @property
    def x0(self) -> tuple:
        """Initial state (theta1, theta2, omega1, omega2) (rad, rad/s); 0 where not set."""
        return tuple(float(self.plant.get(n, 0.0)) for n in X0_NAMES)

    def params(self):
        """The controller's ControllerParams (an ``auto`` predictor read as ``attractor``)."""
        return _controller_params(self.controller)

    def is_auto(self) -> bool:
        """Whether the predictor is the scenario-level ``auto`` (resolved before the run)."""
        return self.controller.get("predictor") == "auto"

    def replace(self, **changes) -> "RunSpec":
        """A copy with ``changes`` (e.g. ``controller=``, ``t_end=``); Ts, tau, q follow."""
        return dataclasses.replace(self, **changes)

    # -- the tuple view of the older runs() -----------------------------------------------
    def _as_tuple(self) -> tuple:
        return (self.label, self.mode, self.controller, self.plant)

    def __iter__(self):
        return iter(self._as_tuple())

    def __getitem__(self, index):
        return self._as_tuple()[index]

    def __len__(self):
        return 4


def spec_of(scenario, controller: dict, plant: dict, *, label: str = "", mode: str = "") -> RunSpec:
    """The RunSpec of a run of ``scenario`` with these controller and plant table values
    (``plant`` without x0 and solver_step: the scenario's are folded in where it is silent)."""
    return RunSpec(label=label, mode=mode, controller=controller,
                   plant=fold_plant(plant, scenario.x0, scenario.solver_step),
                   t_end=float(scenario.t_end), metrics_from=float(scenario.metrics_from),
                   master=scenario.master, comm_divisor=scenario.comm_divisor,
                   noise=dict(scenario.noise), disturbance=dict(scenario.disturbance),
                   auto_warmup=float(scenario.auto_warmup),
                   encoder=dict(getattr(scenario, "encoder", {}) or {}),
                   reference=dict(getattr(scenario, "reference", {}) or {}))
