"""What one controller sample reads and produces: the exchange layout and :class:`ControllerOutput`
(no numpy, no FMI)."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ControllerOutput", "EXCHANGE_INPUTS", "EXCHANGE_OUTPUTS", "EXCHANGE_SIZE"]

#: Layout of the exchange values (FMU variable names): the inputs of a sample, then its outputs
#: (``predictor_ready`` as 0.0/1.0). The C kernel takes counts and names from ``adob_config.h``,
#: generated from these tuples (``harness/build/kernel_header.py``); :mod:`dobcore.kernel.compiled` checks the
#: compiled names against them when it imports the kernel.
EXCHANGE_INPUTS = ("theta1", "theta2", "omega1", "omega2", "theta1_ref", "theta2_ref")
EXCHANGE_OUTPUTS = ("tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2", "ref1", "ref2",
                    "predictor_ready")
EXCHANGE_SIZE = len(EXCHANGE_INPUTS) + len(EXCHANGE_OUTPUTS)


@dataclass(frozen=True)
class ControllerOutput:
    """What one sample produces (N m for torques and disturbances, rad for references)."""

    tau1: float
    tau2: float
    d_est1: float
    d_est2: float
    d_fb1: float
    d_fb2: float
    ref1: float
    ref2: float
    predictor_ready: bool
