"""The models that have reference results, and how each one's reference is made.

- ``ClosedLoop``: ``dist/ClosedLoop.ssp`` as it stands (the paper scenario's attractor run, the
  two FMUs stepped together, Jacobi, at the SSP's communication step Ts/10), 60 s, run on the
  harness's master, which every SSP host here reproduces bit for bit;
- ``DoublePendulum``: the plant FMU alone (Co-Simulation, parameters at their defaults) driven
  by the torque the closed loop applied over its first 10 s, held over each sample;
- ``AttractorDOB``: the controller FMU alone (parameters at their defaults) fed the plant
  outputs the closed loop recorded at the sample instants, 60 s.

The single-FMU references are simulated with fmpy's ``simulate_fmu`` (an importer that is not
ours), from the input CSV as written, so a tool that reads the same files can reproduce them.
A signal is ``continuous`` (checked in value at each reference time) or ``sampled`` (piecewise
constant between the controller's samples: checked with a time tolerance of one sample).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Model", "MODELS", "model_named", "SAMPLE_TIME"]

#: the controller's sample time in every reference (s; the FMUs' default Ts)
SAMPLE_TIME = 0.01


@dataclass(frozen=True)
class Model:
    """One reference: its name (also the files' stem), the FMU or SSP in ``dist/`` it is of,
    the signals of its reference result (continuous, then sampled), the span (s), the
    communication step (s) and the result's output interval (s)."""

    name: str
    artefact: str
    continuous: tuple[str, ...]
    sampled: tuple[str, ...]
    stop_time: float
    step: float
    output_interval: float
    inputs: tuple[str, ...] = ()
    description: str = ""

    @property
    def signals(self) -> tuple[str, ...]:
        return self.continuous + self.sampled


MODELS = (
    Model("ClosedLoop", "ClosedLoop.ssp", ("theta1", "theta2", "omega1", "omega2"),
          ("tau1", "d_est1", "d_fb1"), 60.0, SAMPLE_TIME / 10, SAMPLE_TIME,
          description="the SSP as built: plant and controller, Jacobi, communication step Ts/10"),
    Model("DoublePendulum", "DoublePendulum.fmu",
          ("theta1", "theta2", "omega1", "omega2", "alpha1", "alpha2", "energy"), (),
          10.0, SAMPLE_TIME / 10, SAMPLE_TIME, inputs=("tau1", "tau2"),
          description="the plant alone at its default parameters, torques held over each sample"),
    Model("AttractorDOB", "AttractorDOB.fmu", (),
          ("tau1", "d_est1", "d_fb1", "ref1", "predictor_ready"), 60.0, SAMPLE_TIME, SAMPLE_TIME,
          inputs=("theta1", "theta2", "omega1", "omega2"),
          description="the controller alone at its default parameters, fed recorded plant outputs"),
)


def model_named(name: str) -> Model:
    """The :class:`Model` called ``name``; another name is a ValueError listing the models."""
    for m in MODELS:
        if m.name == name:
            return m
    raise ValueError(f"model {name!r}: no reference of that name (models: "
                     f"{', '.join(m.name for m in MODELS)})")
