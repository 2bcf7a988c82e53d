"""The co-simulation master: the plant and controller FMUs on fmpy's ``FMU2Slave``.

A :class:`CosimSession` extracts both FMUs once, resolves every value reference once and keeps
the loaded libraries; each :meth:`CosimSession.run` instantiates fresh FMU instances (the
previous ones are freed, the libraries stay loaded), sets the parameters, initialises and
steps the closed loop wired by :mod:`harness.engine.connections`. Sweeps reuse one session per worker.

Time is an integer count of communication steps: t_i = i * h with h = Ts / comm_divisor.

Orderings (``master=``):

``"gauss-seidel"`` (default)
    At each communication point t_i the controller is stepped first, with the plant's outputs
    at t_i; its outputs are then set on the plant, which steps over [t_i, t_i + h). With
    ``comm_divisor = 1`` this is the sampled-control loop of the paper and of
    :func:`harness.engine.reference.run_reference_loop`: u(k) from x(t_k) acts on [t_k, t_k+Ts).
``"jacobi"``
    Both FMUs step from the values exchanged at t_i (what libcosim and fmpy's SSP runner do):
    the plant sees the controller's output one communication step later.
``"plant-first"``
    Gauss-Seidel the other way round (the Python runner only): the plant steps over
    [t_i, t_i + h) with the torques it holds, then the controller steps at t_i with the plant's
    outputs at t_i + h, and its torques go to the plant for the next step. The controller's
    sample at t_k sees the state of t_k + h: its loop is the sampled one, h late against its
    own clock and reference (docs/fmu/master-orderings.md).

The record has one row per controller sample k (t_k = k * Ts) with the columns of
:data:`harness.engine.record.COLUMNS`: the plant's state at t_k, the controller's outputs of
sample k, and the true interval disturbance d_true_i(k) = tau_i - Jn_i(theta2(t_k)) *
(omega_i(t_k+1) - omega_i(t_k)) / Ts, with tau_i the torque the plant actually received,
averaged over the interval (Jacobi delays it).

Errors: a call that returns fmi2Error or fmi2Fatal, or a doStep that returns fmi2Discard
(the FMU cannot complete the step; the standard lets the master stop there), stops the run;
``LoopResult.error`` gives the component, the call, the time and the FMU's logged message;
the rows recorded so far are kept (the caller writes them, e.g. with :func:`harness.report.write_csv`).
fmi2Warning is kept in ``CosimSession.warnings`` and the run continues. A call that returns
fmi2OK but logs a message with status fmi2Error also stops the run: the controller's native
loader is meant to turn the slave's logged errors into fmi2Error, and until it does (its
build config lacks ``error_status_vr``) this is how a bad controller parameter is caught.

Exogenous inputs (:mod:`harness.scenario.disturbances`): ``disturbance`` sets the plant's ``d_ext1``,
``d_ext2`` at every communication point t_i to the series' value there (a second plant
fmi2SetReal after the torques, before the plant's doStep; Jacobi too, d_ext being known at t_i);
``noise`` adds its draw of sample k to the plant's outputs on their way to the controller at every
communication step of sample k (the record keeps the true outputs and adds the controller's
inputs at t_k as ``theta1_meas`` ...). Without them the loop makes exactly the calls it made
before they existed.

Inner loop: one :class:`_LoopPlan` per run (the wiring's value references and buffers, the
exogenous inputs, the records), run by one of two runners that make the same fmi2 calls in the
same order and fill the same records: ``loop="compiled"`` (the default when
``harness/engine/_cosim.c`` is built, as ``attractor-dob build`` does; :func:`_run_compiled`) makes
them from C through the function pointers fmpy loaded, ``loop="python"`` (:func:`_run_python`)
from Python with ctypes. The two give identical records (``tests/harness/engine/test_master.py``); the C one
is 2-4x faster per run (``harness/bench/bench_harness.py --loops-only``,
docs/fmu/master-orderings.md). A failed call in the C runner is named from the module's own
``PHASES`` table.

Messages: both FMUs log through one router that files each message under its instance
(fmpy's native logger proxy keeps a single, process-wide Python logger; each run re-takes
it). The controller is instantiated with loggingOn (pythonfmu forwards no message without
it), the plant without (it logs errors regardless, and an info line per step with it).
"""
from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.engine.connections import CONNECTIONS, CONTROLLER, PLANT, RECORDED
from harness.scenario.disturbances import communication_times
from harness.scenario.encoder import ENCODER_ARRAYS, read_sample
from harness.engine.record import COLUMNS, DISTURBANCE_COLUMNS, LoopResult
from harness.scenario.runspec import fold_plant

try:
    from harness.engine import _cosim
except ImportError:  # not built: the Python loop runs the same calls
    _cosim = None

__all__ = ["CosimSession", "CosimError", "MASTERS", "LOOPS", "shared_session"]

MASTERS = ("gauss-seidel", "jacobi", "plant-first")
#: implementations of the inner loop: the C one (``harness/engine/_cosim.c``) and the Python one; they
#: make the same fmi2 calls in the same order and give the same record
LOOPS = ("auto", "compiled", "python")
#: samples per call of the C loop (the progress callback runs between calls)
_CHUNK = 2000

_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_OK, _WARNING, _DISCARD, _ERROR, _FATAL = 0, 1, 2, 3, 4
_FMI2_LAST_SUCCESSFUL_TIME = 2


class CosimError(RuntimeError):
    """An FMU call failed; ``component``, ``function``, ``status`` ("discard", "error", ...),
    ``time`` (s) and the FMU's logged ``messages`` say which, when and why."""

    def __init__(self, component, function, status, time, messages, extra=""):
        self.component, self.function, self.status = component, function, status
        self.time, self.messages = time, list(messages)
        said = "; ".join(self.messages) or "the FMU logged no message"
        super().__init__(f"{component}: {function} returned fmi2{_STATUS[status].capitalize()} "
                         f"at t = {time:.10g} s: {said}{extra}")


class _LogRouter:
    """One logger for every FMU instance of this process, routing by instance name.

    fmpy's native logger proxy (which formats the variadic message) keeps a single global
    Python logger: the last one registered receives every FMU's messages. So there is one
    callbacks structure, shared, and messages of instances that are not ours go to fmpy's
    default printer as before.
    """

    def __init__(self):
        self.sinks: dict[str, list] = {}
        self.callbacks = None

    def register(self, instance_name: str, sink: list):
        self.sinks[instance_name] = sink
        if self.callbacks is None:
            from fmpy.fmi1 import printLogMessage
            from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
            self._print = printLogMessage
            self._logger = fmi2CallbackLoggerTYPE(self._log)
            cb = fmi2CallbackFunctions()
            cb.allocateMemory = defaultCallbacks.allocateMemory
            cb.freeMemory = defaultCallbacks.freeMemory
            self.callbacks = cb
            self.activate()
        return self.callbacks

    def activate(self):
        """(Re)point fmpy's global proxy at this router: anything else that registers a
        logger with fmpy in this process (``fmpy.simulate_fmu(logger=...)``) takes it over."""
        from fmpy.logging import addLoggerProxy
        self.callbacks.logger = self._logger
        addLoggerProxy(ctypes.byref(self.callbacks))  # proxy -> self._logger; logger -> proxy

    def _log(self, env, instance, status, category, message):
        name = instance.decode("utf-8", "replace") if instance else ""
        sink = self.sinks.get(name)
        if sink is None:
            self._print(env, instance, status, category, message)
        else:
            sink.append((status, message.decode("utf-8", "replace")))


_LOG_ROUTER = _LogRouter()


class _Fmu:
    """One component: the FMU extracted once, its variables and raw fmi2 functions."""

    def __init__(self, name: str, fmu_path: Path, unzip_root: Path, logging_on: bool):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        if not fmu_path.is_file():
            raise FileNotFoundError(f"{fmu_path} does not exist: run `attractor-dob build` first")
        self.name = name
        self.md = read_model_description(str(fmu_path), validate=False)
        if self.md.coSimulation is None:
            raise ValueError(f"{fmu_path.name} does not support Co-Simulation")
        unzip = extract(str(fmu_path), unzipdir=str(unzip_root / name))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.messages: list[tuple[int, str]] = []
        self.callbacks = _LOG_ROUTER.register(name, self.messages)
        f = self.slave._functions
        self.fn = {k: f[k] for k in ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal", "fmi2GetBoolean",
                                     "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString",
                                     "fmi2SetupExperiment", "fmi2EnterInitializationMode",
                                     "fmi2ExitInitializationMode", "fmi2Terminate",
                                     "fmi2FreeInstance", "fmi2GetRealStatus")}
        self.component = None
        self.state = "none"  # none | running | error | fatal
        self.logging_on = logging_on
        self.seen = 0  # messages already inspected

    def vr(self, name: str) -> int:
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise KeyError(f"{self.name} ({self.md.modelName}) has no variable {name!r}") from None

    def vr_array(self, names):
        return (ctypes.c_uint * len(names))(*(self.vr(n) for n in names))

    # -- life cycle ----------------------------------------------------------------------
    def fresh_instance(self):
        """Free the previous instance (the library stays loaded) and instantiate a new one."""
        if self.state == "fatal":
            raise RuntimeError(f"{self.name}: an earlier call returned fmi2Fatal; the FMU "
                               f"cannot be used again in this process")
        if self.component is not None:
            if self.state == "running":
                self.fn["fmi2Terminate"](self.component)
            self.fn["fmi2FreeInstance"](self.component)
            self.component = None
        self.messages.clear()
        self.seen = 0
        self.slave.instantiate(callbacks=self.callbacks, loggingOn=self.logging_on)
        self.component = self.slave.component
        self.state = "running"

    def free(self):
        if self.component is not None and self.state != "fatal":
            if self.state == "running":
                self.fn["fmi2Terminate"](self.component)
            self.fn["fmi2FreeInstance"](self.component)
        self.component = None

    def check(self, status, function, time, extra=""):
        """Raise :class:`CosimError` for discard/error/fatal, and for a call that returned
        OK but logged an fmi2Error message (see the module docstring); keep warnings."""
        if len(self.messages) > self.seen:
            new = self.messages[self.seen:]
            self.seen = len(self.messages)
            if status < _ERROR and any(s >= _ERROR for s, _ in new):
                status = max(s for s, _ in new)
                extra += " (the call itself returned fmi2OK/fmi2Warning but logged this error)"
        if status <= _WARNING:
            return
        self.state = "fatal" if status == _FATAL else "error"
        msgs = [m for s, m in self.messages if s >= _WARNING] or [m for _, m in self.messages]
        raise CosimError(self.name, function, status, time, msgs[-5:], extra)

    def set_values(self, values: dict, time=0.0):
        """Set parameters/inputs by name (types from the modelDescription)."""
        for name, value in values.items():
            v = self.variables.get(name)
            if v is None:
                raise KeyError(f"{self.name} ({self.md.modelName}) has no variable {name!r}; "
                               f"known: {', '.join(sorted(self.variables))}")
            ref = (ctypes.c_uint * 1)(v.valueReference)
            if v.type == "Real":
                st = self.fn["fmi2SetReal"](self.component, ref, 1, (ctypes.c_double * 1)(float(value)))
            elif v.type in ("Integer", "Enumeration"):
                st = self.fn["fmi2SetInteger"](self.component, ref, 1, (ctypes.c_int * 1)(int(value)))
            elif v.type == "Boolean":
                st = self.fn["fmi2SetBoolean"](self.component, ref, 1, (ctypes.c_int * 1)(int(bool(value))))
            elif v.type == "String":
                st = self.fn["fmi2SetString"](self.component, ref, 1,
                                              (ctypes.c_char_p * 1)(str(value).encode()))
            else:
                raise TypeError(f"{self.name}.{name}: unsupported type {v.type}")
            self.check(st, f"fmi2Set{v.type} {name} = {value!r}", time)

    def initialise(self, values: dict, start: float, stop: float):
        c = self.component
        self.check(self.fn["fmi2SetupExperiment"](c, 0, 0.0, start, 1, stop), "fmi2SetupExperiment", start)
        self.set_values(values, start)
        self.check(self.fn["fmi2EnterInitializationMode"](c), "fmi2EnterInitializationMode", start)
        self.check(self.fn["fmi2ExitInitializationMode"](c), "fmi2ExitInitializationMode", start)

    def step_failed(self, status, t, h, warnings):
        """After a doStep that returned anything but OK or logged something: keep a
        warning; for discard ask for the last successful time (FMI 2.0 sec. 4.2.3); raise
        for discard/error/fatal or a logged error."""
        if status == _WARNING:
            msgs = [m for s, m in self.messages[self.seen:] if s == _WARNING]
            warnings.append(f"{self.name} at t = {t:.10g} s: fmi2Warning: "
                            f"{msgs[-1] if msgs else 'no message'}")
        extra = ""
        if status == _DISCARD:
            last = ctypes.c_double(float("nan"))
            if self.fn["fmi2GetRealStatus"](self.component, _FMI2_LAST_SUCCESSFUL_TIME,
                                            ctypes.byref(last)) == _OK:
                extra = f" (last successful time {last.value:.10g} s; the run stops there)"
        self.check(status, f"fmi2DoStep(t = {t:.10g} s, h = {h:.6g} s)", t, extra)


class CosimSession:
    """Both FMUs of ``dist_dir``, extracted and resolved once; :meth:`run` many times.

    Parameters
    ----------
    dist_dir : path
        Folder with ``DoublePendulum.fmu`` and ``AttractorDOB.fmu`` (``attractor-dob build``).

    Examples
    --------
    >>> with CosimSession("dist") as s:                               # doctest: +SKIP
    ...     r = s.run({"Ts": 0.01, "predictor": "attractor"}, {"Jm1": 0.5}, t_end=5.0)
    >>> r["theta1"].shape                                             # doctest: +SKIP
    (500,)
    """

    def __init__(self, dist_dir):
        self.dist = Path(dist_dir)
        self._tmp = Path(tempfile.mkdtemp(prefix="adob-cosim-"))
        try:
            # pythonfmu forwards even error messages only with loggingOn; the plant logs
            # errors always and an info line per step with it
            self.plant = _Fmu(PLANT.name, self.dist / PLANT.fmu, self._tmp, logging_on=False)
            self.controller = _Fmu(CONTROLLER.name, self.dist / CONTROLLER.fmu, self._tmp,
                                   logging_on=True)
        except BaseException:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise
        self.warnings: list[str] = []
        #: benchmark hook: a float64 array of 3 makes the C loop accumulate the wall time of the
        #: controller's and the plant's fmi2DoStep calls into [0] and [1] (s) and put the cost of
        #: one clock pair into [2] (harness/bench/bench_harness.py)
        self.step_timing = None
        #: wall time of the last run: {"init_s", "loop_s", "comm_steps"}
        self.last_timing: dict = {}
        self._wire()

    def _wire(self) -> None:
        """The value references and exchange buffers of the wiring of harness.engine.connections."""
        p, c = self.plant, self.controller
        (self._p_out_names, self._c_in_names, self._c_out_names, self._p_in_names,
         self._c_bool_names) = _wiring_names(p.name, c.name)
        self._p_out_vr = p.vr_array(self._p_out_names)
        self._c_in_vr = c.vr_array(self._c_in_names)
        self._c_out_vr = c.vr_array(self._c_out_names)
        self._p_in_vr = p.vr_array(self._p_in_names)
        self._c_bool_vr = c.vr_array(self._c_bool_names)
        self._pbuf = (ctypes.c_double * len(self._p_out_names))()
        self._cbuf = (ctypes.c_double * len(self._c_out_names))()
        self._bbuf = (ctypes.c_int * max(1, len(self._c_bool_names)))()
        for need in ("theta2", "omega1", "omega2"):
            if need not in self._p_out_names:
                raise ValueError(f"the wiring does not carry plant.{need}, which the record needs")

    # -- context manager -------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Free the instances and remove the extracted FMUs."""
        for f in (getattr(self, "plant", None), getattr(self, "controller", None)):
            if f is not None:
                f.free()
        shutil.rmtree(self._tmp, ignore_errors=True)

    # -- one run -----------------------------------------------------------------------------
    def _parameter(self, fmu: _Fmu, values: dict, name: str) -> float:
        if name in values:
            return float(values[name])
        return float(fmu.variables[name].start)

    def run_spec(self, spec, *, loop: str = "auto") -> LoopResult:
        """Run a :class:`harness.scenario.runspec.RunSpec` (its values, experiment and exogenous
        inputs); see :meth:`run`."""
        from harness.scenario.disturbances import loop_inputs
        return self.run(spec.controller, spec.plant, t_end=spec.t_end, master=spec.master,
                        comm_divisor=spec.comm_divisor, loop=loop, **loop_inputs(spec))

    def run(self, controller_values: dict, plant_values: dict, *, t_end: float,
            master: str = "gauss-seidel", comm_divisor: int = 1, x0=None,
            solver_step: float | None = None, loop: str = "auto", noise=None,
            disturbance=None, encoder=None, reference=None) -> LoopResult:
        """Run the closed loop for ``t_end`` s (whole controller samples) and return the
        per-sample record.

        ``controller_values`` and ``plant_values`` are parameter values by FMU name (the
        plant's may include theta1_0..omega2_0 and solver_step, as scenarios give them);
        ``x0 = (theta1, theta2, omega1, omega2)`` and ``solver_step`` are the defaults for
        those, used where ``plant_values`` does not set them (so a sweep over
        ``plant.theta1_0`` takes effect with the scenario's x0 passed as well). The run
        stops at the first failed FMU call; then ``error`` says why and the record holds the
        samples completed before it. ``loop`` picks the inner loop (:data:`LOOPS`; ``"auto"``:
        the C one when it is built). ``noise`` (:class:`harness.scenario.disturbances.MeasurementNoise`)
        and ``disturbance`` (:class:`harness.scenario.disturbances.DisturbanceSeries`, covering the
        run), ``encoder`` (:class:`harness.scenario.encoder.Encoder`) and ``reference``
        (:class:`harness.scenario.reference_input.ScenarioReference`): see the module docstring; both
        loops apply them identically.
        """
        compiled = self._check_options(loop, master, comm_divisor)
        c = self.controller
        pvals = fold_plant(plant_values, x0, solver_step)  # the plant table's own entries win
        Ts = self._parameter(c, controller_values, "Ts")
        if not (math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"controller Ts = {Ts!r} s: must be > 0")
        n = int(round(t_end / Ts))
        Jn = [(self._parameter(c, controller_values, f"Jn{i}"),
               self._parameter(c, controller_values, f"Jn{i}_cos")) for i in (1, 2)]
        exo = self._exogenous(noise, disturbance, n, comm_divisor, Ts)
        exo.update(self._sensor_inputs(encoder, reference, n, comm_divisor, Ts))
        plan = _LoopPlan(self, n, comm_divisor, Ts / comm_divisor, master == "jacobi", exo)
        plan.plant_first = master == "plant-first"
        error = None
        _LOG_ROUTER.activate()
        t_start = t_loop = time.perf_counter()
        try:
            self._initialise(pvals, controller_values, n * Ts)
            plan.bind()
            t_loop = time.perf_counter()
            (_run_compiled if compiled else _run_python)(plan, self.warnings)
        except CosimError as exc:
            error = str(exc)
        t_end_wall = time.perf_counter()
        self.last_timing = {"init_s": t_loop - t_start, "loop_s": t_end_wall - t_loop,
                            "comm_steps": plan.done * comm_divisor,
                            "loop": "compiled" if compiled else "python"}
        return LoopResult(self._record(plan, Ts, Jn), error)

    @staticmethod
    def _check_options(loop, master, comm_divisor) -> bool:
        """ValueError for a bad option; whether the C loop runs."""
        if loop not in LOOPS:
            raise ValueError(f"loop = {loop!r}: allowed {', '.join(LOOPS)}")
        if loop == "compiled" and _cosim is None:
            raise ValueError("loop = 'compiled' but harness/engine/_cosim.c is not built: run `attractor-dob build`")
        if master not in MASTERS:
            raise ValueError(f"master = {master!r}: allowed {', '.join(MASTERS)}")
        if isinstance(comm_divisor, bool) or not isinstance(comm_divisor, int) or comm_divisor < 1:
            raise ValueError(f"comm_divisor = {comm_divisor!r}: a whole number >= 1")
        if master == "plant-first":  # the Python runner only
            if loop == "compiled":
                raise ValueError("master = 'plant-first' runs on loop = 'python' only (harness/engine/_cosim.c has "
                                 "the controller-first orderings)")
            return False
        return loop == "compiled" or (loop == "auto" and _cosim is not None)

    def _initialise(self, plant_values: dict, controller_values: dict, stop: float) -> None:
        """Fresh instances of both FMUs, set up, initialised and their outputs at t = 0 read."""
        p, c = self.plant, self.controller
        for f in (p, c):
            f.fresh_instance()
        p.initialise(plant_values, 0.0, stop)
        c.initialise(controller_values, 0.0, stop)
        p.check(p.fn["fmi2GetReal"](p.component, self._p_out_vr, len(self._p_out_vr), self._pbuf),
                "fmi2GetReal", 0.0)
        c.check(c.fn["fmi2GetReal"](c.component, self._c_out_vr, len(self._c_out_vr), self._cbuf),
                "fmi2GetReal", 0.0)

    def _exogenous(self, noise, disturbance, n, M, Ts) -> dict:
        """The arrays the loops apply: ``noise`` (n, outputs) per sample or None (no noise, or
        zero sigmas), ``dext`` (n M, 2) per communication point or None, ``dvr`` the plant's
        d_ext value references. Raises before any call when the series does not cover the
        run or the plant has no d_ext inputs."""
        out = {"noise": None, "dext": None, "dvr": None}
        if noise is not None and noise.active:
            out["noise"] = np.ascontiguousarray(noise.for_outputs(n, self._p_out_names),
                                                dtype=np.float64)
        if disturbance is not None:
            try:
                out["dvr"] = self.plant.vr_array(DISTURBANCE_COLUMNS)
            except KeyError:
                raise ValueError(f"the plant FMU in {self.dist} has no inputs d_ext1, d_ext2 "
                                 f"(built before they existed): run `attractor-dob build`") from None
            out["dext"] = np.ascontiguousarray(disturbance.at(communication_times(n, M, Ts)),
                                               dtype=np.float64)
        return out

    def _sensor_inputs(self, encoder, reference, n, M, Ts) -> dict:
        """The encoder's arrays (:meth:`harness.scenario.encoder.Encoder.arrays`, ``enc_ts`` = Ts) and
        the reference per communication point ``rext`` (n M, 2) with the controller's
        theta1_ref, theta2_ref value references ``rvr``; None where not asked for."""
        out = {"enc": None, "enc_ts": float(Ts), "rext": None, "rvr": None}
        if encoder is not None:
            out["enc"] = encoder.arrays(self._p_out_names)
        if reference is not None:
            from harness.scenario.reference_input import REFERENCE_INPUTS
            out["rvr"] = self.controller.vr_array(REFERENCE_INPUTS)
            out["rext"] = np.ascontiguousarray(reference.at(communication_times(n, M, Ts)),
                                               dtype=np.float64)
        return out

    def _record(self, plan: "_LoopPlan", Ts: float, Jn) -> dict:
        """The per-sample columns of :data:`COLUMNS` (then the d_ext / *_meas ones) from the
        plan's records, as far as they go."""
        k, done = plan.recorded, plan.done
        data = {"time": np.arange(k) * Ts}
        for rows, names in ((plan.rec_p, self._p_out_names), (plan.rec_c, self._c_out_names),
                            (plan.rec_b, self._c_bool_names)):
            for j, name in enumerate(names):
                data[name] = rows[:k, j].copy()
        cth = np.cos(data["theta2"])
        for i, (a, b) in enumerate(Jn):
            w = data[f"omega{i + 1}"]
            tau, w_next = np.full(k, np.nan), np.full(k, np.nan)
            tau[:done], w_next[:done] = plan.rec_tau[:done, i], plan.omega_next[:done, i]
            data[f"d_true{i + 1}"] = tau - (a + b * cth) * (w_next - w) / Ts
        data = {name: data[name] for name in COLUMNS}
        if plan.dext is not None:
            d = np.full((k, 2), np.nan)
            d[:done] = plan.drec[:done]
            data.update({name: d[:, j].copy() for j, name in enumerate(DISTURBANCE_COLUMNS)})
        if plan.meas is not None:
            data.update({f"{name}_meas": plan.meas[:k, j].copy()
                         for j, name in enumerate(self._p_out_names)})
        return data


def _wiring_names(plant: str, controller: str) -> tuple[list, list, list, list, list]:
    """From harness.engine.connections, the names of: the plant's outputs and the controller's inputs
    they feed; the controller's Real outputs (the connected ones first, in connection order,
    then the other recorded ones) and the plant's inputs; the controller's recorded Booleans.
    Each direction goes through one shared buffer."""
    p2c = [k for k in CONNECTIONS if k.start_element == plant]
    c2p = [k for k in CONNECTIONS if k.start_element == controller]
    connected = [k.start_connector for k in c2p]
    c_real = [n for n, t in RECORDED[controller] if t == "Real" and n not in connected]
    return ([k.start_connector for k in p2c], [k.end_connector for k in p2c], connected + c_real,
            [k.end_connector for k in c2p],
            [n for n, t in RECORDED[controller] if t == "Boolean"])


class _LoopPlan:
    """One run's inner loop, built once and run by either runner (:func:`_run_python`,
    :func:`_run_compiled`), which make the same fmi2 calls in the same order and fill the
    same records: ``rec_p`` (plant outputs at t_k), ``rec_c`` (controller outputs of sample
    k), ``rec_b`` (its Booleans), ``rec_tau`` (the torque the plant received, averaged over
    the sample), ``omega_next`` (omega at t_k+1), ``meas`` / ``drec`` (what the controller
    read; d_ext averaged over the sample), one row per sample, NaN where not reached.
    ``recorded``: samples with the controller's outputs recorded; ``done``: samples completed.

    ``harness.engine._cosim.advance`` reads the attributes by name (see ``harness/engine/_cosim.c``).
    """

    def __init__(self, session: CosimSession, n: int, M: int, h: float, jacobi: bool, exo: dict):
        s = session
        self.p, self.c = s.plant, s.controller
        self.n, self.M, self.h, self.jacobi = n, M, h, int(jacobi)
        self.plant_first = 0
        self.p_out_vr, self.p_in_vr, self.c_in_vr = s._p_out_vr, s._p_in_vr, s._c_in_vr
        self.c_out_vr, self.c_bool_vr = s._c_out_vr, s._c_bool_vr
        self.pbuf, self.cbuf, self.bbuf = s._pbuf, s._cbuf, s._bbuf
        self.iw1, self.iw2 = s._p_out_names.index("omega1"), s._p_out_names.index("omega2")
        npo, npi, nco, nb = len(self.p_out_vr), len(self.p_in_vr), len(self.c_out_vr), len(self.c_bool_vr)
        self.rec_p, self.rec_c = np.full((n, npo), np.nan), np.full((n, nco), np.nan)
        self.rec_b, self.rec_tau = np.full((n, max(nb, 1)), np.nan), np.full((n, npi), np.nan)
        self.omega_next, self.tsum = np.full((n, 2), np.nan), np.zeros(npi)
        self.noise, self.dext, self.dvr = exo["noise"], exo["dext"], exo["dvr"]
        enc = exo.get("enc")
        for name in ENCODER_ARRAYS:
            setattr(self, name, None if enc is None else enc[name])
        self.enc_ts = float(exo.get("enc_ts", 0.0))
        self.rext, self.rvr = exo.get("rext"), exo.get("rvr")
        self.rbuf = np.zeros(2)
        self.rbuf_ptr = self.rbuf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        sensed = self.noise is not None or enc is not None
        self.meas = np.full((n, npo), np.nan) if sensed else None
        self.mbuf = np.zeros(npo)
        self.mbuf_ptr = self.mbuf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self.dbuf = (ctypes.c_double * 2)()
        self.drec = np.full((n, 2), np.nan) if self.dext is not None else None
        self.dsum = np.zeros(2)
        self.timing = s.step_timing
        self.k = self.j = self.phase = 0
        self.recorded = self.done = 0

    def bind(self) -> None:
        """The instances and the raw fmi2 functions of this run (after instantiation)."""
        p, c = self.p, self.c
        self.pc, self.cc = (v if isinstance(v, int) else v.value for v in (p.component, c.component))
        self.p_messages, self.c_messages = p.messages, c.messages
        self.fn = {"c_set": c.fn["fmi2SetReal"], "c_step": c.fn["fmi2DoStep"],
                   "c_get": c.fn["fmi2GetReal"], "c_getb": c.fn["fmi2GetBoolean"],
                   "p_set": p.fn["fmi2SetReal"], "p_step": p.fn["fmi2DoStep"],
                   "p_get": p.fn["fmi2GetReal"]}
        for name, f in self.fn.items():  # the C runner's function pointers, by name
            setattr(self, name, ctypes.cast(f, ctypes.c_void_p).value)

    @property
    def c_seen(self) -> int:
        return self.c.seen

    @property
    def p_seen(self) -> int:
        return self.p.seen


def _run_compiled(plan: _LoopPlan, warnings: list) -> None:
    """The C runner: ``harness.engine._cosim.advance`` in chunks of :data:`_CHUNK` samples; an event
    it returns is handled as the Python runner handles a failed call (raise
    :class:`CosimError`, or keep a warning and go on)."""
    try:
        while plan.k < plan.n:
            k, j, phase, status = _cosim.advance(plan, min(plan.n, plan.k + _CHUNK))
            plan.k, plan.j, plan.phase = k, j, phase
            if status >= 0:
                _event(plan, phase, status, warnings)
                plan.phase = phase + 1
    finally:
        # the controller's outputs of sample k are recorded from PHASE_RECORD_C of its step 0 on
        started = plan.j > 0 or plan.phase >= _cosim.PHASE_RECORD_C
        plan.recorded, plan.done = min(plan.n, plan.k + started), plan.k


def _event(plan: _LoopPlan, phase: int, status: int, warnings: list) -> None:
    """A failed call of the C runner at ``phase`` (its PHASES table says which call)."""
    who, call, after = _cosim.PHASES[phase]
    fmu = plan.c if who == "controller" else plan.p
    t = (plan.k * plan.M + plan.j) * plan.h
    if call == "fmi2DoStep":  # a warning is kept and the loop goes on, else raise
        fmu.step_failed(status, t, plan.h, warnings)
    else:
        fmu.check(status, call, t + plan.h if after else t)


def _run_python(plan: _LoopPlan, warnings: list) -> None:
    """The Python runner: the same calls as ``harness/engine/_cosim.c`` through ctypes."""
    try:
        for k in range(plan.n):
            plan.k = k
            plan.rec_p[k] = plan.pbuf
            sums = [0.0] * (len(plan.p_in_vr) + 2)  # the torques', then d_ext's, over the sample
            for j in range(plan.M):
                _python_step(plan, k, j, (k * plan.M + j) * plan.h, warnings, sums)
            npi = len(plan.p_in_vr)
            plan.rec_tau[k] = [v / plan.M for v in sums[:npi]]
            plan.omega_next[k] = plan.pbuf[plan.iw1], plan.pbuf[plan.iw2]
            if plan.dext is not None:
                plan.drec[k] = [v / plan.M for v in sums[npi:]]
            plan.done = k + 1
    finally:
        plan.recorded = max(plan.recorded, plan.done)


def _python_step(plan: _LoopPlan, k: int, j: int, t: float, warnings: list, sums: list) -> None:
    """Communication step j of sample k at t (the phases of ``harness/engine/_cosim.c`` in order);
    ``sums`` accumulates the torques the plant got, then d_ext. ``plant-first`` (this runner
    only): the plant steps first with the torques held from the last step, then the controller
    at t reads the plant's outputs at t + h."""
    if plan.plant_first:
        _set_plant(plan, t, sums)
        _plant_phase(plan, k, j, t, warnings, sums)
        _controller_phase(plan, k, j, t, warnings, sums)
        return
    _controller_phase(plan, k, j, t, warnings, sums)
    _plant_phase(plan, k, j, t, warnings, sums)


def _controller_phase(plan: _LoopPlan, k: int, j: int, t: float, warnings: list, sums: list) -> None:
    """The controller's set, doStep at t and gets (Jacobi: the plant's inputs set before its doStep;
    Gauss-Seidel: after its gets)."""
    c, h, fn = plan.c, plan.h, plan.fn
    cc, cbuf, npi = plan.cc, plan.cbuf, len(plan.p_in_vr)
    inputs = plan.pbuf
    if plan.meas is not None:  # what the sensors give: the encoder's reading, plus the draw
        inputs = _measured(plan, k, j)
    _ok(c, fn["c_set"](cc, plan.c_in_vr, len(plan.c_in_vr), inputs), "fmi2SetReal", t)
    if plan.rext is not None:  # the scenario's reference at t
        plan.rbuf[:] = plan.rext[k * plan.M + j]
        _ok(c, fn["c_set"](cc, plan.rvr, 2, plan.rbuf_ptr), "fmi2SetReal", t)
    if plan.jacobi:  # the plant gets the controller's outputs exchanged at t
        _set_plant(plan, t, sums)
    st = fn["c_step"](cc, t, h, 1)
    if st or len(c.messages) > c.seen:
        c.step_failed(st, t, h, warnings)
    _ok(c, fn["c_get"](cc, plan.c_out_vr, len(plan.c_out_vr) if j == 0 else npi, cbuf),
        "fmi2GetReal", t + h)
    if j == 0:
        plan.rec_c[k] = cbuf
        plan.recorded = k + 1
        nb = len(plan.c_bool_vr)
        if nb:
            _ok(c, fn["c_getb"](cc, plan.c_bool_vr, nb, plan.bbuf), "fmi2GetBoolean", t + h)
            plan.rec_b[k, :nb] = plan.bbuf[:nb]
    if not plan.jacobi and not plan.plant_first:  # Gauss-Seidel: the plant gets the new outputs
        _set_plant(plan, t, sums)


def _plant_phase(plan: _LoopPlan, k: int, j: int, t: float, warnings: list, sums: list) -> None:
    """The external disturbance at t, the plant's doStep over [t, t + h) and its gets."""
    p, h, fn, pc, npi = plan.p, plan.h, plan.fn, plan.pc, len(plan.p_in_vr)
    if plan.dext is not None:  # the external disturbance at t, held over [t, t + h)
        d1, d2 = plan.dext[k * plan.M + j].tolist()
        plan.dbuf[0], plan.dbuf[1] = d1, d2
        _ok(p, fn["p_set"](pc, plan.dvr, 2, plan.dbuf), "fmi2SetReal", t)
        sums[npi] += d1
        sums[npi + 1] += d2
    st = fn["p_step"](pc, t, h, 1)
    if st or len(p.messages) > p.seen:
        p.step_failed(st, t, h, warnings)
    _ok(p, fn["p_get"](pc, plan.p_out_vr, len(plan.p_out_vr), plan.pbuf), "fmi2GetReal", t + h)


def _measured(plan: _LoopPlan, k: int, j: int):
    """The controller's inputs at step (k, j): the encoder read at t_k (j == 0) and held, or
    the outputs, plus the noise draw of sample k; recorded as ``meas[k]`` at j == 0."""
    base = np.frombuffer(plan.pbuf)
    if plan.enc_lsb is not None:
        if j == 0:
            read_sample({n: getattr(plan, n) for n in ENCODER_ARRAYS}, base, k, plan.enc_ts)
        base = plan.enc_hold
    plan.mbuf[:] = base + plan.noise[k] if plan.noise is not None else base
    if j == 0:
        plan.meas[k] = plan.mbuf
    return plan.mbuf_ptr


def _set_plant(plan: _LoopPlan, t: float, sums: list) -> None:
    npi = len(plan.p_in_vr)
    _ok(plan.p, plan.fn["p_set"](plan.pc, plan.p_in_vr, npi, plan.cbuf), "fmi2SetReal", t)
    cbuf = plan.cbuf
    for q in range(npi):
        sums[q] += cbuf[q]


def _ok(fmu: "_Fmu", status: int, call: str, t: float) -> None:
    """Raise for a set/get that returned more than fmi2Warning (a warning is ignored, as the
    C runner does)."""
    if status > 1:
        fmu.check(status, call, t)


_SESSIONS: dict[str, CosimSession] = {}


def shared_session(dist_dir) -> CosimSession:
    """One :class:`CosimSession` per process and dist folder (for Dask workers: each worker
    process extracts and loads the FMUs once and reuses them for every task)."""
    key = str(Path(dist_dir).resolve())
    s = _SESSIONS.get(key)
    if s is None:
        import atexit
        s = _SESSIONS[key] = CosimSession(key)
        # at exit remove only the extracted files: freeing embedded-Python FMU instances
        # while the interpreter shuts down is not safe
        atexit.register(shutil.rmtree, s._tmp, True)
    return s
