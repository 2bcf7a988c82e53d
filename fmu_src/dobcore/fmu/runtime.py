"""The controller the FMU runs: :func:`make_controller` picks the backend.

This module and what it imports for ``backend = "compiled"`` (params, the compiled kernel, the
closed-form DOB filter) need nothing but the Python standard library, so that the FMU runs on a
target Python with no packages installed. ``backend = "python"`` imports the readable reference
(:class:`dobcore.controller.Controller`), which needs numpy.
"""
from __future__ import annotations

from dobcore.params import ControllerParams

__all__ = ["make_controller"]


def make_controller(params: ControllerParams | None = None):
    """The controller of ``params.backend``: :class:`dobcore.controller.Controller` (``"python"``)
    or :class:`dobcore.kernel.compiled.CompiledController` (``"compiled"``, the default); both have the
    same interface."""
    p = (params or ControllerParams()).validate()
    if p.backend == "python":
        from dobcore.controller import Controller
        return Controller(p)
    from dobcore.kernel.compiled import CompiledController
    return CompiledController(p)
