"""Runs of a scenario on one engine, through the public engine seam (``make_engine`` + ``spec_of``)."""
from __future__ import annotations

from harness.engine import make_engine
from harness.scenario.runspec import spec_of


def engine_runs(engine: str, scenario, dist=None):
    """``run(ctrl, plant) -> LoopResult`` of runs of ``scenario`` on ``make_engine(engine, dist)``;
    a master, comm_divisor or exogenous input the engine cannot honour is refused (EngineError)
    here, before any run."""
    eng = make_engine(engine, dist)
    eng.check(scenario)
    return lambda ctrl, plant: eng.run(spec_of(scenario, ctrl, plant))
