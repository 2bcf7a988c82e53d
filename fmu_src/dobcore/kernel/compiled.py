"""The controller on the compiled per-sample path (``backend = "compiled"``).

:class:`CompiledController` has the interface of :class:`dobcore.controller.Controller`
(``sample``, ``reset``, ``k``, ``time``, ``predictor_ready``, pickling) and runs the same
algorithm in C (``adob_kernel.c`` beside this file, bound to Python by ``_ckernel.c``, compiled
by ``attractor-dob build`` against the stable ABI into ``dobcore/_ckernel.abi3.so``, one binary
for CPython 3.9 and later). Parameters are validated here, in Python, and the observer's filter is
designed in closed form as for the Python controller (:func:`dobcore.observer.discretise_lowpass`);
the kernel receives them by name (:func:`dobcore.kernel.config.kernel_config`: the fields of its C
struct ``AdobConfig``). Nothing here needs numpy.

The FMU uses :meth:`CompiledController.run` on its exchange buffer (the layout of
:mod:`dobcore.fmu.exchange`), so that one call runs every sample of a communication step without
building Python objects.
"""
from __future__ import annotations

from dobcore.signals import ControllerOutput
from dobcore.errors import DobError, InputError, NumericalError, ParameterError
from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, EXCHANGE_SIZE
from dobcore.kernel.config import CONFIG_NAMES, kernel_config
from dobcore.params import ControllerParams

__all__ = ["CompiledController", "kernel_available", "kernel_max_q", "predict_series", "EXCHANGE_INPUTS",
           "EXCHANGE_OUTPUTS", "EXCHANGE_SIZE"]


try:
    from dobcore import _ckernel
except ImportError as exc:  # not built yet
    _ckernel = None
    _IMPORT_ERROR = str(exc)
else:
    _IMPORT_ERROR = ""
    _BUILT_FOR = tuple(tuple(getattr(_ckernel, name, ()))
                       for name in ("INPUT_NAMES", "OUTPUT_NAMES", "CONFIG_NAMES"))
    if _BUILT_FOR != (EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, CONFIG_NAMES):
        raise ImportError(f"dobcore._ckernel was built for inputs, outputs and configuration "
                          f"{_BUILT_FOR}, not dobcore.fmu.exchange's and dobcore.kernel.config's "
                          f"{(EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, CONFIG_NAMES)}: rebuild it "
                          "(attractor-dob build)")


def kernel_available() -> bool:
    """True when the compiled kernel imports (``attractor-dob build`` compiles it)."""
    return _ckernel is not None


def kernel_max_q() -> int:
    """The compiled kernel's largest embedding dimension (0 when it is not built)."""
    return _ckernel.MAX_Q if _ckernel is not None else 0


def predict_series(attractor, Ts: float, series):
    """One-step predictions of a recorded series through the compiled attractor predictor, as
    :func:`dobcore.predictors.predict_series` gives them through the specification (``out[k]``
    predicts ``series[k + 1]`` from ``series[: k + 1]``): the predictor alone, no evidence blend.
    ``attractor``: :class:`~dobcore.params.AttractorParams`; ``Ts`` in s; ``series``: floats.
    Returns an ``array.array('d')``. A bad setting raises :class:`ParameterError`, a non-finite
    value ValueError naming its index."""
    from array import array
    from dataclasses import replace

    if _ckernel is None:
        raise ParameterError("backend", "compiled", "a backend that is available here",
                             f"the compiled kernel is not built ({_IMPORT_ERROR})")
    p = replace(ControllerParams(), Ts=Ts, predictor="attractor", attractor=attractor).validate()
    if p.attractor.q > _ckernel.MAX_Q:
        raise ParameterError("q", p.attractor.q, f"<= {_ckernel.MAX_Q} with the compiled kernel")
    data = array("d", series)
    out = array("d")
    out.frombytes(_ckernel.predict_series(data.tobytes(), **kernel_config(p)))
    return out


class CompiledController:
    """Observer + predictor + PD for axes 1 and 2, per-sample path in C.

    Parameters
    ----------
    params : ControllerParams
        Validated here; a bad value raises :class:`~dobcore.errors.ParameterError`, as does
        ``q`` above the kernel's limit (``_ckernel.MAX_Q``, 32).
    """

    def __init__(self, params: ControllerParams | None = None):
        if _ckernel is None:
            raise ParameterError(
                "backend", "compiled", "a backend that is available here",
                f"the compiled kernel is not built ({_IMPORT_ERROR}); run `attractor-dob build`, "
                "which compiles fmu_src/dobcore/_ckernel.c (with adob_kernel.c), or set backend = python")
        self.params = p = (params or ControllerParams()).validate()
        if p.predictor.startswith("attractor") and p.attractor.q > _ckernel.MAX_Q:
            raise ParameterError("q", p.attractor.q, f"<= {_ckernel.MAX_Q} with backend = compiled",
                                 "or set backend = python")
        self._kernel = _ckernel.Kernel(**kernel_config(p))

    def reset(self) -> None:
        """Back to the state after construction (sample counter 0)."""
        self._kernel.reset()

    @property
    def k(self) -> int:
        """Index of the next sample."""
        return self._kernel.k

    @property
    def time(self) -> float:
        """Time of the next sample, s."""
        return self._kernel.k * self.params.Ts

    @property
    def predictor_ready(self) -> bool:
        return self._kernel.predictor_ready

    @property
    def output_delay_detected(self) -> int:
        """The output delay compensated in the last sample (see :class:`~dobcore.controller.Controller`)."""
        return self._kernel.output_delay_detected

    @property
    def delay_switch(self):
        """``output_delay = auto``: (sample, logEvents message) of the last switch, or None."""
        return self._kernel.delay_switch

    def library_count(self, axis: int) -> tuple[int, int]:
        """(rows ever appended, rows kept) of the attractor library of ``axis`` (0 or 1)."""
        return self._kernel.library_count(axis)

    def input_error(self, index: int, value: float) -> InputError:
        """The error :meth:`sample` raises for input ``index`` (0..5) = ``value``."""
        return InputError(f"input {EXCHANGE_INPUTS[index]} = {value!r} is not allowed: a "
                          f"finite number (sample {self.k}, t = {self.time:g} s)")

    def output_error(self, index: int) -> NumericalError:
        """The error :meth:`sample` and :meth:`run` raise when output ``index`` (0..7, tau1 ..
        ref2) of the next sample came out non-finite from finite inputs."""
        return NumericalError(f"output {EXCHANGE_OUTPUTS[index]} became non-finite at sample "
                              f"{self.k} (t = {self.time:g} s) although every input was finite "
                              "(an overflow); the sample was undone, the controller's state is as "
                              "before it")

    def sample_error(self, code: int, inputs) -> DobError:
        """The error for the kernel's negative ``code`` of a failed sample whose inputs were
        ``inputs`` (the exchange inputs, in order): ``-(i + 1)`` for input i not finite
        (:class:`InputError`), ``-(len(EXCHANGE_INPUTS) + j + 1)`` for output j non-finite
        (:class:`NumericalError`). The kernel has undone the sample either way."""
        i = -code - 1
        if i < len(EXCHANGE_INPUTS):
            return self.input_error(i, float(inputs[i]))
        return self.output_error(i - len(EXCHANGE_INPUTS))

    def sample(self, theta1: float, theta2: float, omega1: float, omega2: float,
               ref1_in: float = 0.0, ref2_in: float = 0.0) -> ControllerOutput:
        """As :meth:`dobcore.controller.Controller.sample`; in addition a sample whose output
        would be non-finite (an overflow from finite inputs) raises :class:`NumericalError`
        and is undone."""
        try:
            return ControllerOutput(*self._kernel.sample(theta1, theta2, omega1, omega2,
                                                         ref1_in, ref2_in))
        except _ckernel.SampleError as exc:
            meas = (theta1, theta2, omega1, omega2, ref1_in, ref2_in)
            raise self.sample_error(exc.args[1], meas) from None

    def run(self, buffer, n: int) -> int:
        """Run ``n`` samples on ``buffer`` (float64, at least :data:`EXCHANGE_SIZE`, laid out as
        :data:`EXCHANGE_INPUTS` + :data:`EXCHANGE_OUTPUTS`): the same inputs for each, outputs
        written after each. Returns ``n``, or raises :class:`InputError` for a non-finite input
        or :class:`NumericalError` for a non-finite output; the failing sample is undone (the
        controller's state is as before it, its outputs are not written), the samples before it
        stay done."""
        done = self._kernel.run(buffer, n)
        if done < 0:
            raise self.sample_error(done, buffer)
        return done

    # -- the kernel's running state as plain bytes (the FMU's state format carries it) --------
    def kernel_state(self) -> bytes:
        """The kernel's whole running state (filters, library, history, counters) as bytes."""
        return self._kernel.state()

    def set_kernel_state(self, image: bytes) -> None:
        """Restore a :meth:`kernel_state` of a controller of the same parameters; a damaged or
        foreign image raises ValueError and leaves the state as it was."""
        self._kernel.set_state(bytes(image))

    # -- pickling (in-process tools only; the FMU never unpickles): parameters + kernel state --
    def __getstate__(self):
        return {"params": self.params, "state": self._kernel.state()}

    def __setstate__(self, d):
        self.__init__(d["params"])
        self._kernel.set_state(d["state"])
