"""The engines of ``attractor-dob run``, behind one interface.

``make_engine(name, dist) -> Engine`` and ``Engine.run(spec: RunSpec) -> LoopResult`` for
``harness`` (the FMUs on :mod:`harness.engine.master`), ``reference`` (the plain-Python loop of
:mod:`harness.engine.reference`, no FMU), ``fmpy-ssp`` and ``libcosim`` (an SSP of the FMUs
through fmpy's SSP runner or OSP libcosim, :mod:`harness.engine.ssp_runners`). ``run``, ``sweep`` and
the ``auto`` predictor's warm-up run through it; nothing else picks an engine.

:data:`ENGINES` describes every engine (which master it is, which ``master`` /
``comm_divisor`` it can honour, whether it can feed measurement noise and an external
disturbance); :meth:`Engine.check_master` refuses an option an engine cannot honour,
:meth:`Engine.check_inputs` a scenario with ``[noise]`` or ``[disturbance]`` that the SSP
engines cannot apply (they run the SSP's connections as they are: nothing sits between the
FMUs, and nothing drives the plant's ``d_ext`` inputs), and :meth:`Engine.master_record` is
what the run's metrics.json and report.md record as its master. The SSP tools' own functions
are in :mod:`harness.engine.ssp_runners`.

The package, in the order a run goes through it:

- :mod:`harness.engine.select`: which engine, on which FMUs (the one FMU check);
- this module: :class:`Engine`, :data:`ENGINES`, :func:`make_engine`;
- :mod:`harness.engine.record`: :class:`~harness.engine.record.LoopResult`, the record every engine returns;
- :mod:`harness.engine.reference` (the plain-Python loop), :mod:`harness.engine.master` with its C
  inner loop ``_cosim.c``, :mod:`harness.engine.connections` (the wiring), :mod:`harness.engine.ssp`
  and :mod:`harness.engine.ssp_runners` (the SSP and the two SSP tools);
- :mod:`harness.engine.auto`: the ``auto`` predictor's warm-up and selection.
"""
from __future__ import annotations

import dataclasses
import itertools
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.engine.record import COLUMNS, LoopResult
from harness.engine.ssp_runners import SSP_RUNNERS, EngineError

__all__ = ["EngineError", "Engine", "ENGINES", "make_engine"]


@dataclass(frozen=True)
class Engine:
    """An engine of ``attractor-dob run``: what runs a :class:`harness.scenario.runspec.RunSpec`, which
    master it is and what it can be told. Made by :func:`make_engine`; :meth:`run` runs one spec.

    ``masters``: the orderings it runs (the first is what it is when nothing is asked);
    ``comm_divisors``: the communication steps per controller sample it honours (``None``:
    any whole number >= 1); ``loop``: what runs the loop, for the record; ``exogenous``:
    whether it applies a scenario's measurement noise and external disturbance
    (:mod:`harness.scenario.disturbances`); ``dist``: the folder with the FMUs (None in :data:`ENGINES`,
    which only describes the engines).
    """

    name: str
    masters: tuple[str, ...]
    comm_divisors: tuple[int, ...] | None
    loop: str
    exogenous: bool = True
    dist: Path | None = None

    def run(self, spec) -> LoopResult:
        """Run ``spec`` and return its per-sample record (``LoopResult.spec`` is the spec that
        ran). An ``auto`` predictor is first resolved on a warm-up run of ``spec.auto_warmup``
        s on this engine (:func:`harness.engine.auto.run_auto`); then ``LoopResult.spec``
        holds the chosen embedding and ``LoopResult.auto_embedding`` the choice."""
        if spec.is_auto():
            return self._run_auto(spec)
        res = self._run(spec)
        res.spec = spec
        return res

    def _run_auto(self, spec):
        from harness.engine import auto as auto_embedding

        def run(ctrl, plant):
            return self._run(spec.replace(controller=ctrl, plant=plant))

        def warm(ctrl, plant):
            return self._run(spec.replace(controller=ctrl, plant=plant, t_end=spec.auto_warmup))
        res, ctrl, info = auto_embedding.run_auto(run, warm, spec, spec.controller, spec.plant)
        res.spec, res.auto_embedding = spec.replace(controller=ctrl), info
        return res

    def _run(self, spec):
        raise NotImplementedError(f"engine {self.name!r} has no runner")

    def check(self, spec) -> None:
        """:meth:`check_master` and :meth:`check_inputs` for ``spec`` (or a scenario)."""
        self.check_master(spec.master, spec.comm_divisor)
        self.check_inputs(spec)

    def check_inputs(self, scenario) -> None:
        """Raise :class:`EngineError` when ``scenario`` (or a RunSpec) asks for measurement
        noise or an external disturbance and this engine cannot apply them: the message names
        the engine, what the scenario asks for and the engines that can."""
        if self.exogenous:
            return
        from harness.scenario.disturbances import noise_of
        asked = []
        n = noise_of(scenario)
        if n is not None:
            asked.append(f"measurement noise ([noise] theta_sigma = {n.theta_sigma:g} rad, "
                         f"omega_sigma = {n.omega_sigma:g} rad/s)")
        table = getattr(scenario, "disturbance", None) or {}
        source = table.get("source", "file" if "file" in table else "none")
        if source != "none":
            asked.append(f"an external disturbance ([disturbance] source = {source!r})")
        if getattr(scenario, "encoder", None):
            asked.append(f"an encoder ([encoder] bits = {scenario.encoder.get('bits')})")
        if getattr(scenario, "reference", None):
            asked.append("a reference input ([reference])")
        if asked:
            can = " or ".join(f"--engine {e.name}" for e in ENGINES.values() if e.exogenous)
            raise EngineError(f"engine {self.name!r} cannot apply {' and '.join(asked)}: it runs "
                              f"an SSP's connections as they are ({self.loop}), with nothing "
                              f"between the FMUs and nothing driving the plant's d_ext inputs; "
                              f"use {can}")

    def check_master(self, master: str, comm_divisor: int = 1) -> None:
        """Raise :class:`EngineError` when this engine cannot run ``master`` at
        ``comm_divisor``: the message names the engine, the option and what it supports."""
        if master not in self.masters:
            raise EngineError(f"engine {self.name!r} cannot run master = {master!r}: it supports "
                              f"master = {' or '.join(map(repr, self.masters))} only (it runs "
                              f"{self.loop}); use --master {self.masters[0]} "
                              f"(scenario.master = \"{self.masters[0]}\")")
        if self.comm_divisors is not None and comm_divisor not in self.comm_divisors:
            raise EngineError(f"engine {self.name!r} cannot run comm_divisor = {comm_divisor!r}: it "
                              f"supports comm_divisor = {' or '.join(map(str, self.comm_divisors))} "
                              f"only (it runs {self.loop})")

    def master_record(self, master: str, comm_divisor: int = 1) -> dict:
        """What a run on this engine records as its master (metrics.json ``master``,
        report.md): the ordering and communication steps per sample it actually ran, and
        ``requested`` when the scenario asked for something else (an engine created without
        :meth:`check_master`, which would have refused it)."""
        ran = master if master in self.masters else self.masters[0]
        div = comm_divisor if self.comm_divisors is None or comm_divisor in self.comm_divisors \
            else self.comm_divisors[0]
        out = {"engine": self.name, "ordering": ran, "comm_divisor": int(div), "loop": self.loop}
        if (ran, div) != (master, comm_divisor):
            out["requested"] = {"ordering": master, "comm_divisor": comm_divisor}
        return out


class _Reference(Engine):
    """The plain-Python loop (:func:`harness.engine.reference.run_reference_loop`), no FMU."""

    def _run(self, spec):
        from harness.scenario.disturbances import loop_inputs
        from harness.engine.reference import run_reference_loop
        from harness.scenario.scenarios import plant_params
        step = {"solver_step": spec.plant["solver_step"]} if "solver_step" in spec.plant else {}
        return run_reference_loop(spec.params(), plant_params(spec.plant), t_end=spec.t_end,
                                  x0=spec.x0, **step, **loop_inputs(spec))


class _Harness(Engine):
    """The FMUs of ``dist`` on :class:`harness.engine.master.CosimSession`, this process's one
    session for that folder (:func:`harness.engine.master.shared_session`: extracted once,
    re-instantiated per run), so a warm-up, the runs and later calls share it."""

    def _run(self, spec):
        from harness.engine.master import shared_session
        return shared_session(self.dist).run_spec(spec)


class _Ssp(Engine):
    """An SSP of the FMUs of ``dist`` with the run's parameter values, written into a
    temporary folder (removed after the run) and run at the step Ts / comm_divisor by
    fmpy's SSP runner or libcosim. Both are Jacobi masters: a spec with ``master =
    "gauss-seidel"`` is refused (:meth:`Engine.check_master` raises :class:`EngineError`)
    rather than run as Jacobi under its label; so is one with measurement noise or an external
    disturbance (:meth:`Engine.check_inputs`), which neither tool can apply. A failed engine
    run returns an empty record with the error (neither tool hands back a partial record)."""

    def _run(self, spec):
        from harness.engine.ssp import write_ssp_for
        self.check(spec)
        step = spec.Ts / spec.comm_divisor
        n = next(_SSP_RUNS)
        with tempfile.TemporaryDirectory(prefix=f"adob-{self.name}-") as tmp:
            path = write_ssp_for(Path(tmp) / f"run{n}.ssp", self.dist, spec.controller, spec.plant,
                                 t_end=spec.t_end, step=step, set_name=f"run{n}")
            try:
                data = SSP_RUNNERS[self.name](path, spec.t_end, step)
                missing = [c for c in COLUMNS if c not in data]
                if missing:  # an engine that cannot record a column says so (not NaN)
                    raise EngineError(f"the record has no {', '.join(missing)}")
                error = None
            except Exception as exc:  # an engine or FMU failure is a result with its error
                data = {c: np.zeros(0) for c in COLUMNS}
                error = f"{self.name}: {type(exc).__name__}: {exc}"
        return LoopResult({c: data[c] for c in COLUMNS}, error)


_SSP_RUNS = itertools.count(1)

#: Every engine of ``attractor-dob run --engine``, by name (descriptions: ``dist`` is None;
#: :func:`make_engine` gives one that runs).
ENGINES: dict[str, Engine] = {e.name: e for e in (
    _Harness("harness", ("gauss-seidel", "jacobi", "plant-first"), None,
             "the fmpy master of harness/engine/master.py"),
    _Reference("reference", ("gauss-seidel",), (1,),
               "its own sampled loop, harness/engine/reference.py: u(k) from x(t_k) held over "
               "[t_k, t_k + Ts), the gauss-seidel order at one communication step per sample"),
    _Ssp("fmpy-ssp", ("jacobi",), None,
         "fmpy's SSP runner fmpy.ssp.simulation.simulate_ssp, a Jacobi master", exogenous=False),
    _Ssp("libcosim", ("jacobi",), None,
         "OSP libcosim's fixed-step algorithm through libcosimpy, a Jacobi master",
         exogenous=False),
)}


def make_engine(name: str, dist=None) -> Engine:
    """The engine ``name`` (harness | reference | fmpy-ssp | libcosim) on the FMUs of ``dist``
    (default ``dist/`` of the checkout; the reference engine uses none); ``engine.run(spec)``
    runs a :class:`harness.scenario.runspec.RunSpec`. EngineError for an unknown name."""
    if name not in ENGINES:
        raise EngineError(f"engine {name!r}: allowed {', '.join(ENGINES)}")
    if dist is None:
        from harness.resources import DIST
        dist = DIST
    return dataclasses.replace(ENGINES[name], dist=Path(dist))
