"""Hand-over of a controller instance's exchange buffer to the FMU's native loader.

The slave keeps its inputs and outputs in one float64 buffer (layout: :data:`EXCHANGE_INPUTS`
then :data:`EXCHANGE_OUTPUTS`, the one layout the controllers' ``run`` and the C kernel use). While
its ``__init__`` runs inside fmi2Instantiate (or fmi2Reset, which makes a new slave), it
:func:`publish`-es the buffer; right after the call returns, the loader, in the same thread, calls
:func:`take` and from then on answers fmi2SetReal of inputs and fmi2GetReal/GetBoolean of inputs
and outputs from that memory without entering Python. The buffer belongs to the slave and lives as
long as it does; the loader forgets it at fmi2FreeInstance and fmi2Reset.

The description is one line the loader parses (``fmu_src/loader/attractor_dob_loader.c``)::

    addr=<hex address>;n=<doubles>;real=<vr>:<slot>[:w],...;bool=<vr>:<slot>,...

``:w`` marks the value references whose fmi2SetReal the loader may serve (the inputs).
"""
from __future__ import annotations

import threading

__all__ = ["publish", "take", "describe", "EXCHANGE_INPUTS", "EXCHANGE_OUTPUTS", "EXCHANGE_SIZE"]

#: Layout of the exchange buffer (FMU variable names): the inputs of a sample, then its outputs
#: (``predictor_ready`` as 0.0/1.0). The C kernel takes counts and names from ``adob_config.h``,
#: generated from these tuples (``harness/kernel_header.py``); :mod:`dobcore.compiled` checks the
#: compiled names against them when it imports the kernel.
EXCHANGE_INPUTS = ("theta1", "theta2", "omega1", "omega2", "theta1_ref", "theta2_ref")
EXCHANGE_OUTPUTS = ("tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2", "ref1", "ref2",
                    "predictor_ready")
EXCHANGE_SIZE = len(EXCHANGE_INPUTS) + len(EXCHANGE_OUTPUTS)

_pending: dict[int, str] = {}


def describe(address: int, size: int, real: dict[int, tuple[int, bool]], boolean: dict[int, int]) -> str:
    """The loader's line for a buffer at ``address`` of ``size`` doubles; ``real`` maps a value
    reference to (slot, writable), ``boolean`` a value reference to its slot."""
    reals = ",".join(f"{vr}:{slot}" + (":w" if w else "") for vr, (slot, w) in sorted(real.items()))
    bools = ",".join(f"{vr}:{slot}" for vr, slot in sorted(boolean.items()))
    return f"addr={address:x};n={size};real={reals};bool={bools}"


def publish(line: str) -> None:
    """Offer ``line`` (see :func:`describe`) to the loader of the current thread."""
    _pending[threading.get_ident()] = line


def take() -> str:
    """The line published in this thread since the last call, or ``""``."""
    return _pending.pop(threading.get_ident(), "")
