"""pythonfmu adapter of the controller: the FMU ``AttractorDOB`` (FMI 2.0 Co-Simulation).

A variable table (:mod:`dobcore.fmu_variables`) plus ``do_step`` delegating to
:class:`dobcore.controller.Controller`. The script's file name is unique to this project
(pythonfmu FMUs whose scripts share a file name break each other in one process).

Sampling: the controller samples at k*Ts whatever the communication step. ``do_step(t, h)``
executes every sample k with t <= k*Ts < t + h (times compared with a tolerance of 1e-9 Ts),
with the inputs as set before the call; a step shorter than Ts that contains no sample holds
the outputs.

Exchange buffer: the inputs and outputs live in one float64 array (``self._x``, layout of
:mod:`dobcore.exchange`); their attributes are views of it. The controller runs all the samples
of a step in one call on that array (``run``), and the FMU's native loader answers fmi2SetReal of
inputs and fmi2GetReal/GetBoolean of inputs and outputs from it directly (:mod:`dobcore.exchange`).

Errors: nothing a user can cause escapes as a Python exception (pythonfmu would turn it into
fmi2Fatal). A bad parameter, a non-finite input, a step that does not start at the current
time, or a parameter set after initialisation logs the message with status error and sets
``error_status`` to 1 (and ``do_step`` returns False, which pythonfmu reports as fmi2Discard);
the native loader of the FMU then returns fmi2Error for that call. The instance stays usable
(fmi2Reset, fmi2FreeInstance).
"""
from __future__ import annotations

import math
import pickle

import numpy as np

from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from dobcore import exchange
from dobcore.exchange import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, EXCHANGE_SIZE
from dobcore.controller import make_controller
from dobcore.errors import DobError
from dobcore.fmu_variables import OUTPUTS, PARAMETERS, VARIABLES, params_from_values, value_reference

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter, "local": Fmi2Causality.local}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "continuous": Fmi2Variability.continuous,
                "discrete": Fmi2Variability.discrete}


class AttractorDOB(Fmi2Slave):
    """Disturbance observer + reconstructed-attractor predictor + PD, two axes."""

    author = "attractor-dob"
    description = ("Disturbance observer with a reconstructed-attractor one-step disturbance "
                   "predictor (Bando & Hori) and acceleration-level PD, two axes")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=60.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "AttractorDOB"
        self._x = np.zeros(EXCHANGE_SIZE)  # inputs then outputs; the attributes are views of it
        for v in VARIABLES:
            setattr(self, v.name, v.start)
        self.error_status = 0
        self._initialized = False
        self._controller = None
        self._start = 0.0
        self._time = 0.0
        for v in VARIABLES:
            self._register(v)
        # value reference -> attribute, for the per-step fast paths below
        self._real_names = {vr: var.name for vr, var in self.vars.items() if isinstance(var, Real)}
        self._real_input_names = {vr: var.name for vr, var in self.vars.items()
                                  if isinstance(var, Real) and var.causality == Fmi2Causality.input}
        exchange.publish(self._exchange_line())

    def _exchange_line(self) -> str:
        """The buffer's description for the native loader (see :mod:`dobcore.exchange`)."""
        n_in = len(EXCHANGE_INPUTS)
        real = {value_reference(name): (i, i < n_in)
                for i, name in enumerate(EXCHANGE_INPUTS + EXCHANGE_OUTPUTS)
                if name != "predictor_ready"}
        boolean = {value_reference("predictor_ready"): EXCHANGE_SIZE - 1}
        return exchange.describe(self._x.ctypes.data, EXCHANGE_SIZE, real, boolean)

    # -- per-step value exchange: same results as pythonfmu's, without its per-variable
    # isinstance checks and getter/setter closures (measured: the controller's get/set calls
    # were two thirds of the harness's per-step overhead); anything else takes pythonfmu's path
    def get_real(self, vrs):
        names = self._real_names
        try:
            return [float(getattr(self, names[vr])) for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        names = self._real_input_names
        try:
            pairs = [(names[vr], value) for vr, value in zip(vrs, values)]
        except KeyError:  # not only inputs: parameters go through their checking setters
            return super().set_real(vrs, values)
        for name, value in pairs:
            setattr(self, name, value)

    # -- registration from the table ----------------------------------------------------
    def _register(self, v):
        kw = dict(causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                  description=v.description)
        if v.causality in ("output", "local", "parameter"):
            kw["initial"] = Fmi2Initial.exact
        if v.causality == "parameter":
            kw["setter"] = self._parameter_setter(v)
        elif v.causality == "input":
            kw["setter"] = self._input_setter(v)
        self.register_variable(_TYPES[v.type](v.name, **kw))

    def _parameter_setter(self, v):
        def setter(value):
            if self._initialized:
                self._fail(f"parameter {v.name} cannot be set after initialisation "
                           f"(it is fixed); call fmi2Reset first")
                return
            setattr(self, v.name, value)
        return setter

    def _input_setter(self, v):
        def setter(value):
            setattr(self, v.name, value)
        return setter

    def _fail(self, message: str) -> None:
        self.error_status = 1
        self.log(message, Fmi2Status.error)

    # -- FMI life cycle ------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start = float(start_time)
        self._time = self._start

    def exit_initialization_mode(self):
        self.error_status = 0
        try:
            params = params_from_values({v.name: getattr(self, v.name) for v in PARAMETERS})
            self._controller = make_controller(params)
        except DobError as exc:
            self._fail(f"invalid parameter: {exc}")
            return
        except (TypeError, ValueError) as exc:
            self._fail(f"invalid parameter: {exc}")
            return
        self._initialized = True
        self._time = self._start
        self._publish_initial()

    def _publish_initial(self):
        for v in OUTPUTS:
            setattr(self, v.name, v.start)

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Run every sample k*Ts in [current_time, current_time + step_size); False on a failure
        (logged, error_status = 1), which pythonfmu reports as fmi2Discard and the native loader
        turns into fmi2Error; the outputs then keep their last values."""
        self.error_status = 0
        ctrl = self._controller
        if ctrl is None:
            self._fail("doStep called before a successful initialisation")
            return False
        Ts = ctrl.params.Ts
        tol = 1e-9 * Ts
        if not (math.isfinite(step_size) and step_size >= 0.0):
            self._fail(f"communication step {step_size!r} s is not allowed: a finite step >= 0")
            return False
        if abs(current_time - self._time) > tol:
            self._fail(f"doStep at t = {current_time!r} s does not start at the current time "
                       f"{self._time!r} s")
            return False
        end = current_time + step_size
        t0 = self._start
        k = ctrl.k
        n = 0
        while t0 + (k + n) * Ts < end - tol:
            n += 1
        try:
            ctrl.run(self._x, n)
        except DobError as exc:
            self._fail(str(exc))
            return False
        self._time = end
        return True

    # -- full state: the controller object, not only the registered variables --------------
    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        state["__internal__"] = pickle.dumps(
            (self._controller, self._initialized, self._start, self._time, self.error_status,
             self._x.tobytes()))
        return state

    def _set_fmu_state(self, state):
        state = dict(state)
        internal = state.pop("__internal__", None)
        initialized = self._initialized
        self._initialized = False  # let the parameter setters restore the parameters
        super()._set_fmu_state(state)
        self._initialized = initialized
        if internal is not None:
            (self._controller, self._initialized, self._start, self._time,
             self.error_status, x) = pickle.loads(internal)
            self._x[:] = np.frombuffer(x)  # in place: the loader holds this memory

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return pickle.loads(state)


def _exchange_property(slot: int, boolean: bool):
    """An attribute stored in slot ``slot`` of the exchange buffer."""
    if boolean:
        return property(lambda self: bool(self._x[slot]),
                        lambda self, v: self._x.__setitem__(slot, 1.0 if v else 0.0))
    return property(lambda self: float(self._x[slot]),
                    lambda self, v: self._x.__setitem__(slot, v))


for _slot, _name in enumerate(EXCHANGE_INPUTS + EXCHANGE_OUTPUTS):
    setattr(AttractorDOB, _name, _exchange_property(_slot, _name == "predictor_ready"))
del _slot, _name
