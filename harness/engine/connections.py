"""The closed loop's wiring: the one description that the master and the SSP file are built from.

Two components, each an FMU in ``dist/``:

========== ======================= ==========================================================
name       FMU                     role
========== ======================= ==========================================================
plant      ``DoublePendulum.fmu``  the two-link arm; inputs tau1, tau2; outputs the state
controller ``AttractorDOB.fmu``    DOB + predictor + PD; inputs the measured state; outputs tau
========== ======================= ==========================================================

:data:`CONNECTIONS` lists every signal from an output of one component to an input of the
other (plant.theta1 -> controller.theta1, ..., controller.tau1 -> plant.tau1, ...).
:data:`RECORDED` lists, per component, the outputs the harness records (connected or not);
they become the SSP connectors too, so that SSP runners that record connectors (fmpy's) see
them. Names are those of the FMU variable tables (:mod:`plant_model.variables`,
:mod:`dobcore.fmu.variables`); :func:`check_against_tables` checks that they agree.

Examples
--------
>>> [f"{c.start}->{c.end}" for c in CONNECTIONS][:2]
['plant.theta1->controller.theta1', 'plant.theta2->controller.theta2']
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Component", "Connection", "PLANT", "CONTROLLER", "NATIVE_CONTROLLER_FMU", "COMPONENTS", "CONNECTIONS",
           "RECORDED", "inputs_of", "check_against_tables"]


@dataclass(frozen=True)
class Component:
    """A component of the system: its instance name and its FMU file (in dist/)."""

    name: str
    fmu: str


@dataclass(frozen=True)
class Connection:
    """A signal from ``start_element.start_connector`` (an output) to
    ``end_element.end_connector`` (an input); all signals here are Real."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    type: str = "Real"

    @property
    def start(self) -> str:
        return f"{self.start_element}.{self.start_connector}"

    @property
    def end(self) -> str:
        return f"{self.end_element}.{self.end_connector}"


PLANT = Component("plant", "DoublePendulum.fmu")
CONTROLLER = Component("controller", "AttractorDOB.fmu")
#: the Python-free controller FMU (the same variables; ``run --controller native`` runs it as CONTROLLER)
NATIVE_CONTROLLER_FMU = "AttractorDOB-native.fmu"
#: In the order the SSP lists them.
COMPONENTS: tuple[Component, ...] = (PLANT, CONTROLLER)

_MEASURED = ("theta1", "theta2", "omega1", "omega2")
_ACTUATION = ("tau1", "tau2")

#: Every connection of the closed loop.
CONNECTIONS: tuple[Connection, ...] = (
    *(Connection(PLANT.name, s, CONTROLLER.name, s) for s in _MEASURED),
    *(Connection(CONTROLLER.name, s, PLANT.name, s) for s in _ACTUATION),
)

#: Outputs recorded per component (name -> variable names, with their FMU types).
RECORDED: dict[str, tuple[tuple[str, str], ...]] = {
    PLANT.name: tuple((n, "Real") for n in
                      ("theta1", "theta2", "omega1", "omega2", "alpha1", "alpha2", "energy")),
    CONTROLLER.name: tuple((n, "Real") for n in
                           ("tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2", "ref1", "ref2"))
    + (("predictor_ready", "Boolean"),),
}


def inputs_of(component: str) -> tuple[str, ...]:
    """Names of the inputs of ``component`` that a connection drives, in connection order."""
    return tuple(c.end_connector for c in CONNECTIONS if c.end_element == component)


def check_against_tables() -> list[str]:
    """Problems (empty when none) between this wiring and the two FMU variable tables: every
    start is an output of its component, every end an input, types agree, each input has
    one driver."""
    causality = _causality_tables()
    problems = []
    seen = set()
    for c in CONNECTIONS:
        problems += _connection_problems(c, causality)
        if c.end in seen:
            problems.append(f"{c.end} has more than one driver")
        seen.add(c.end)
    return problems + _recorded_problems(causality)


def _causality_tables() -> dict[str, dict[str, tuple[str, str]]]:
    """Per component, variable name -> (causality, FMU type), from the two variable tables (the
    plant's states count as outputs; all its variables are Real)."""
    from dobcore.fmu import variables as cv
    from plant_model import variables as pv

    return {
        PLANT.name: {v.name: ("input" if v.kind == "input" else
                              "output" if v.kind in ("state", "output") else v.kind, "Real")
                     for v in pv.VARIABLES},
        CONTROLLER.name: {v.name: (v.causality, v.type) for v in cv.VARIABLES},
    }


def _connection_problems(c: Connection, causality: dict) -> list[str]:
    """What is wrong with one connection: its start not an output, its end not an input, or the
    two types differ."""
    problems = []
    s = causality[c.start_element].get(c.start_connector)
    e = causality[c.end_element].get(c.end_connector)
    if s is None or s[0] != "output":
        problems.append(f"{c.start} is not an output of {c.start_element}")
    if e is None or e[0] != "input":
        problems.append(f"{c.end} is not an input of {c.end_element}")
    if s and e and s[1] != e[1]:
        problems.append(f"{c.start} ({s[1]}) -> {c.end} ({e[1]}): types differ")
    return problems


def _recorded_problems(causality: dict) -> list[str]:
    """The :data:`RECORDED` variables that are not outputs of their component, of the stated type."""
    problems = []
    for comp, outs in RECORDED.items():
        for name, typ in outs:
            v = causality[comp].get(name)
            if v is None or v[0] != "output" or v[1] != typ:
                problems.append(f"recorded {comp}.{name} ({typ}) is not an output of that type")
    return problems
