"""pythonfmu adapter of the controller: the FMU ``AttractorDOB`` (FMI 2.0 Co-Simulation).

A variable table (:mod:`dobcore.fmu.variables`) plus ``do_step`` delegating to the controller
core. The script's file name is unique to this project (pythonfmu FMUs whose scripts share a
file name break each other in one process).

Sampling: :mod:`dobcore.fmu.clock` (samples at k*Ts from the start time, for any sequence of
communication points; the count is computed from the times, with a tolerance of min(Ts, h)/4).

Exchange buffer: the inputs and outputs live in one float64 ``array.array`` (``self._x``, the
block of :mod:`dobcore.fmu.exchange`: the values, then a header describing them; never resized, so
its address is fixed); their attributes are properties on it. The controller runs all the
samples of a step in one call on that array (``run``), and the FMU's native loader, once it has
checked the header, answers fmi2SetReal of inputs and fmi2GetReal/GetBoolean of inputs and
outputs from it directly. That is the one fast path around pythonfmu.

Errors: nothing raises out of this class (pythonfmu would turn an exception into fmi2Fatal and
destroy its instance). Every entry point pythonfmu calls is guarded: a failure logs its message
with status error (the native loader returns fmi2Error for that call and forwards the message
to the host's logger even with logging off) and sets ``error_status``: 1 when the call was
refused and changed nothing, 2 when the instance's state is damaged (a sample produced a
non-finite output), which the loader turns into the FMI error state (fmi2Reset or
fmi2SetFMUstate recover). The FMI state machine itself is enforced by the loader; the slave
keeps its own phase for the FMU state it saves.

FMU state: bytes in the format of :mod:`dobcore.fmu.state_format` (no pickle).

Run-time needs: with ``backend = compiled`` (the default) this script and what it imports use the
Python standard library only (no numpy, scipy or python-control): :mod:`dobcore.fmu.runtime`.
"""
from __future__ import annotations

import functools
import math

from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from dobcore.fmu import exchange, state_format
from dobcore.fmu.clock import check_start, samples_in_step
from dobcore.fmu.runtime import make_controller
from dobcore.errors import DobError
from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, EXCHANGE_SIZE
from dobcore.fmu.variables import (
    OUTPUTS,
    PARAMETERS,
    VARIABLES,
    check_value,
    params_from_values,
    value_reference,
)
from dobcore.params import literal_overrides
from dobcore.two_axis import check_two_axis

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter, "local": Fmi2Causality.local}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "continuous": Fmi2Variability.continuous,
                "discrete": Fmi2Variability.discrete}
_PYTHON_TYPES = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_DEFAULTS = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}

#: error_status values (the loader reads them after a call that logged an error)
REFUSED, DAMAGED = 1, 2
#: the slave's life-cycle phase (the state_format header's phase codes)
INSTANTIATED, INITIALISING, RUNNING, TERMINATED = 1, 2, 3, 4

_N_IN = len(EXCHANGE_INPUTS)
#: what the exchange block's header tells the loader: (value reference, slot, kind, writable)
_EXCHANGE_ENTRIES = tuple(
    (value_reference(name), slot,
     exchange.KIND_BOOLEAN if name == "predictor_ready" else exchange.KIND_REAL, int(slot < _N_IN))
    for slot, name in enumerate(EXCHANGE_INPUTS + EXCHANGE_OUTPUTS))


def _guarded(kind: str | None = None):
    """Run the entry point; any exception is logged as an error (error_status = 1) and a
    harmless value of the right shape is returned to pythonfmu: a list of ``kind`` defaults for
    getters, False for do_step, None otherwise."""
    def wrap(fn):
        @functools.wraps(fn)
        def guarded(self, *args):
            if kind is None or kind == "step":  # each call reports its own failure; getters
                self.error_status = 0            # leave it for the loader to read
            try:
                return fn(self, *args)
            except DobError as exc:
                self._fail(str(exc))
            except Exception as exc:  # a bug or a host value nobody foresaw: still not Fatal
                self._fail(f"{fn.__name__}: {type(exc).__name__}: {exc}")
            if kind == "step":
                return False
            if kind is not None:
                return [_DEFAULTS[kind]] * len(args[0])
            return None
        return guarded
    return wrap


class AttractorDOB(Fmi2Slave):
    """Disturbance observer + reconstructed-attractor predictor + PD, two axes."""

    author = "attractor-dob"
    description = ("Disturbance observer with a reconstructed-attractor one-step disturbance "
                   "predictor (Bando & Hori) and acceleration-level PD, two axes")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=60.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "AttractorDOB"
        # inputs then outputs, then the header the loader checks; the attributes live here
        self._x = exchange.new_block(_EXCHANGE_ENTRIES)
        for v in VARIABLES:
            setattr(self, v.name, v.start)
        self.error_status = 0
        self._phase = INSTANTIATED
        self._controller = None
        self._delay_logged = -1  # output_delay = auto: the sample of the last switch logged
        self._check_outputs = False
        self._start = 0.0
        self._time = 0.0
        for v in VARIABLES:
            self._register(v)
        # value reference -> table entry, per type
        self._by_type = {t: {vr: VARIABLES[vr] for vr, var in self.vars.items() if isinstance(var, cls)}
                         for t, cls in _TYPES.items()}
        exchange.publish(self._x)

    def _fail(self, message: str, code: int = REFUSED) -> None:
        self.error_status = max(self.error_status, code)
        self.log(message, Fmi2Status.error)

    # -- registration from the table ----------------------------------------------------
    def _register(self, v):
        kw = dict(causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                  description=v.description)
        if v.causality in ("output", "local", "parameter"):
            kw["initial"] = Fmi2Initial.exact
        self.register_variable(_TYPES[v.type](v.name, **kw))

    # -- value access: every value reference and value checked against the table ---------
    def _vars(self, kind: str, vrs) -> list:
        table = self._by_type[kind]
        out = []
        for vr in vrs:
            v = table.get(vr)
            if v is None:
                raise DobError(f"value reference {vr} is not a {kind} variable of AttractorDOB")
            out.append(v)
        return out

    def _get(self, kind: str, vrs) -> list:
        conv = _PYTHON_TYPES[kind]
        return [conv(getattr(self, v.name)) for v in self._vars(kind, vrs)]

    def _set(self, kind: str, vrs, values) -> None:
        targets = self._vars(kind, vrs)
        if len(targets) != len(values):
            raise DobError(f"{len(targets)} value references but {len(values)} values")
        checked = []
        for v, value in zip(targets, values):
            if v.causality not in ("input", "parameter"):
                raise DobError(f"{v.name} is an {v.causality}; only inputs and parameters can be set")
            if v.causality == "parameter" and self._phase not in (INSTANTIATED, INITIALISING):
                raise DobError(f"parameter {v.name} cannot be set after initialisation (it is fixed); "
                               "call fmi2Reset first")
            checked.append((v.name, check_value(v, value)))
        for name, value in checked:  # all or nothing
            setattr(self, name, value)

    @_guarded("Real")
    def get_real(self, vrs):
        return self._get("Real", vrs)

    @_guarded("Integer")
    def get_integer(self, vrs):
        return self._get("Integer", vrs)

    @_guarded("Boolean")
    def get_boolean(self, vrs):
        return self._get("Boolean", vrs)

    @_guarded("String")
    def get_string(self, vrs):
        return self._get("String", vrs)

    @_guarded()
    def set_real(self, vrs, values):
        self._set("Real", vrs, values)

    @_guarded()
    def set_integer(self, vrs, values):
        self._set("Integer", vrs, values)

    @_guarded()
    def set_boolean(self, vrs, values):
        self._set("Boolean", vrs, values)

    @_guarded()
    def set_string(self, vrs, values):
        self._set("String", vrs, values)

    # -- FMI life cycle ------------------------------------------------------------------
    @_guarded()
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        start = check_start(start_time)
        if stop_time is not None and not (math.isfinite(stop_time) and stop_time >= start):
            raise DobError(f"stop time {stop_time!r} s is not allowed: a finite time >= the start time {start!r} s")
        self._start = self._time = start

    @_guarded()
    def enter_initialization_mode(self):
        self._phase = INITIALISING

    @_guarded()
    def exit_initialization_mode(self):
        try:
            params = params_from_values({v.name: check_value(v, getattr(self, v.name)) for v in PARAMETERS})
            controller = make_controller(params)
            check_two_axis(controller.params)
        except (DobError, TypeError, ValueError) as exc:
            raise DobError(f"invalid parameter: {exc}") from None
        self._controller = controller
        if params.predictor == "attractor_literal":
            for name, given, used in literal_overrides(params.attractor):
                self.log(f"predictor = attractor_literal sets {name} = {used!r}: the given {name} = "
                         f"{given!r} is not used (predictor = attractor uses it)", Fmi2Status.warning)
        # the compiled kernel refuses and undoes a sample with a non-finite output itself
        self._check_outputs = not hasattr(controller, "kernel_state")
        self._phase = RUNNING
        self._time = self._start
        self._delay_logged = -1
        for v in OUTPUTS:
            setattr(self, v.name, v.start)

    @_guarded()
    def terminate(self):
        self._phase = TERMINATED

    @_guarded("step")
    def do_step(self, current_time: float, step_size: float) -> bool:
        """Run every sample k*Ts due in [current_time, current_time + step_size); False on a
        failure (logged, error_status set), which the native loader turns into fmi2Error."""
        ctrl = self._controller
        if ctrl is None:
            raise DobError("doStep called before a successful initialisation")
        k = ctrl.k
        n = samples_in_step(self._start, ctrl.params.Ts, k, self._time, current_time, step_size)
        try:
            ctrl.run(self._x, n)
        except DobError as exc:
            # the kernel undoes the sample that fails (bad input, non-finite output); when earlier
            # samples of this step ran, the step is half done: the state is damaged
            self._fail(str(exc), REFUSED if ctrl.k == k else DAMAGED)
            return False
        if n and self._check_outputs and not all(math.isfinite(x) for x in self._x[_N_IN:EXCHANGE_SIZE]):
            self._fail(f"a sample produced a non-finite output at t = {current_time!r} s; the instance "
                       "needs fmi2Reset or fmi2SetFMUstate", DAMAGED)
            return False
        self._time = current_time + step_size
        self._delay_outputs(ctrl)
        return True

    def _delay_outputs(self, ctrl) -> None:
        """output_delay_detected, and the detector's switch logged once (logEvents)."""
        self.output_delay_detected = ctrl.output_delay_detected
        switch = ctrl.delay_switch
        if switch is not None and switch[0] != self._delay_logged:
            self._delay_logged = switch[0]
            self.log(switch[1], Fmi2Status.ok, "logEvents")

    # -- full state, as data (dobcore.fmu.state_format) ----------------------------------------
    @_guarded()
    def _get_fmu_state(self):
        ctrl = self._controller
        kernel = b""
        if ctrl is not None:
            if not hasattr(ctrl, "kernel_state"):
                raise DobError("the FMU state needs backend = compiled (backend = python has no state format)")
            kernel = ctrl.kernel_state()
        return state_format.encode(state_format.FmuState(
            self._phase, self._start, self._time, tuple(float(x) for x in self._x[:EXCHANGE_SIZE]),
            {v.name: getattr(self, v.name) for v in PARAMETERS}, kernel))

    @_guarded()
    def _set_fmu_state(self, blob):
        if not isinstance(blob, (bytes, bytearray)):
            raise DobError("fmi2SetFMUstate: not a state of this FMU")
        s = state_format.decode(blob)
        controller = None
        if s.kernel:
            controller = make_controller(params_from_values(s.parameters))
            if not hasattr(controller, "set_kernel_state"):
                raise DobError("the FMU state needs backend = compiled")
            try:
                controller.set_kernel_state(s.kernel)
            except ValueError as exc:
                raise DobError(f"state blob: kernel image refused: {exc}") from None
        # everything checked: commit
        for name, value in s.parameters.items():
            setattr(self, name, value)
        for i, v in enumerate(s.exchange):  # in place: the loader holds this memory
            self._x[i] = v
        self._controller, self._phase, self._start, self._time = controller, s.phase, s.start, s.time
        if controller is not None:  # the restored decision, its switch already told
            self.output_delay_detected = controller.output_delay_detected
            switch = controller.delay_switch
            self._delay_logged = -1 if switch is None else switch[0]
        self._check_outputs = controller is not None and not hasattr(controller, "kernel_state")

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return bytes(state) if isinstance(state, (bytes, bytearray)) else b""

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return bytes(state)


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
