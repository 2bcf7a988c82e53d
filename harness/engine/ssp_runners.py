"""The two SSP tools behind the engines ``fmpy-ssp`` and ``libcosim`` (:mod:`harness.engine`):
fmpy's SSP runner and OSP libcosim (libcosimpy).

Both run the SSP as it is (its parameter bindings, its connections, by default its
communication step) and return the same per-controller-sample record as :mod:`harness.engine.master`
(``time``, theta/omega at t_k, the controller's outputs of sample k, ``predictor_ready``,
d_true from the plant's omega at consecutive samples and the torque the plant actually
received). Both are Jacobi masters: at every communication point all FMUs step from the values
exchanged at the previous one. What each needs to be told, and where it departs from the
standard, is handled here and listed so that a difference in results can be traced:
fmpy 0.3.32, ``fmpy.ssp.simulation.simulate_ssp``
    * does not apply the SSD's ParameterBindings itself; it takes a ``parameter_set`` whose
      names carry the component prefix ("controller.Ts"). :func:`run_ssp_fmpy` builds it
      from the bindings of the SSD, read with fmpy's own reader.
    * its ``set_value`` cannot set String variables and turns any Boolean text into True.
      Values are passed as Python numbers/bools; a String parameter that differs from the
      FMU's start value raises :class:`EngineError` (the paper SSP's only String,
      predictor = "attractor", equals the start value and is left to it).
    * starts every connector at 0.0, not at the FMUs' initial outputs (same result when
      x0 = 0, as in the paper scenario), counts time by ``time += step`` (drift ~3e-12 s
      after 6000 steps of 10 ms, inside both FMUs' 1e-9-relative time tolerance) and
      records each row after the step under the time at its start.
    * leaves its unzip folders behind when a step fails; :func:`run_ssp_fmpy` removes them.
libcosim (libcosimpy 0.0.6)
    * time is integer nanoseconds; the time-series observer's sample reader drops one
      sample per zero step number it sees, so samples are read from step 1 and the initial
      values from step 0 separately.
    * the time-series observer reads only Real and Integer variables. Booleans
      (``predictor_ready``) are read as Booleans through a last-value observer
      (``last_boolean_values``) after the communication step at which the record samples
      them, the execution being stepped up to there; they are not NaN-filled, which the
      metrics would count as a divergence.
"""
from __future__ import annotations

import shutil
import tempfile
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np

from harness.engine.connections import CONNECTIONS, CONTROLLER, PLANT, RECORDED
from harness.engine.record import COLUMNS

__all__ = ["run_ssp_fmpy", "run_ssp_libcosim", "EngineError", "ssp_parameters", "ssp_step",
           "SSP_RUNNERS"]

_STATE = ("theta1", "theta2", "omega1", "omega2")


class EngineError(RuntimeError):
    """An engine cannot run the SSP as asked; the message says what and why."""


def ssp_step(ssp_path) -> float:
    """The communication step [s] the SSP carries (its DefaultExperiment's OSP
    FixedStepAlgorithm baseStepSize, see :mod:`harness.engine.ssp`)."""
    import xml.etree.ElementTree as ET
    import zipfile
    with zipfile.ZipFile(ssp_path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    for de in root.iter("{http://ssp-standard.org/SSP1/SystemStructureDescription}DefaultExperiment"):
        for el in de.iter("{http://opensimulationplatform.com/SSP/OSPAnnotations}FixedStepAlgorithm"):
            if el.get("baseStepSize"):
                return float(el.get("baseStepSize"))
    raise EngineError(f"{ssp_path}: no communication step (osp:FixedStepAlgorithm baseStepSize) "
                      "in its DefaultExperiment; pass step explicitly")


def ssp_parameters(ssp_path) -> dict[str, dict[str, tuple[str, str]]]:
    """``{component: {name: (type, value text)}}`` from the SSD's inline parameter sets."""
    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(ssp_path))
    out = {}
    for comp in ssd.system.elements:
        vals = out.setdefault(comp.name, {})
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    vals[p.name] = (p.type, p.value)
    return out


def _python_value(typ, text):
    if typ == "Real":
        return float(text)
    if typ in ("Integer", "Enumeration"):
        return int(text)
    if typ == "Boolean":
        if text not in ("true", "false", "1", "0"):
            raise EngineError(f"Boolean parameter value {text!r}: expected true or false")
        return text in ("true", "1")
    return text


def _fmu_starts(ssp_path) -> dict[str, dict]:
    """Start values and types of the FMUs inside the SSP, per component."""
    import zipfile
    from fmpy import read_model_description
    out = {}
    with zipfile.ZipFile(ssp_path) as z, tempfile.TemporaryDirectory() as tmp:
        for comp, fmu in ((PLANT.name, PLANT.fmu), (CONTROLLER.name, CONTROLLER.fmu)):
            path = z.extract(f"resources/{fmu}", tmp)
            md = read_model_description(path, validate=False)
            out[comp] = {v.name: (v.type, v.start) for v in md.modelVariables}
    return out


def _sample_controller_params(params, starts):
    ctrl = {n: _python_value(t, v) for n, (t, v) in params.get(CONTROLLER.name, {}).items()}

    def get(name):
        if name in ctrl:
            return float(ctrl[name])
        return float(starts[CONTROLLER.name][name][1])
    return get


def _record_from_grid(state, ctrl, applied, *, Ts, M, Jn, extra=None):
    """Per-sample record from per-communication-step arrays.

    ``state[name][i]``: plant output at t_i (i = 0..N); ``ctrl[name][i]``: controller output
    after its step from t_i (i = 0..N-1); ``applied[name][i]``: torque the plant received over
    [t_i, t_i+1). N = n * M.
    """
    N = len(next(iter(ctrl.values())))
    n = N // M
    data = {"time": np.arange(n) * Ts}
    for name in _STATE:
        data[name] = np.asarray(state[name][: n * M + 1: M][:n], dtype=float)
    for name, arr in ctrl.items():
        data[name] = np.asarray(arr[: n * M: M], dtype=float)
    cth = np.cos(data["theta2"])
    for i, (a, b) in enumerate(Jn, start=1):
        w = np.asarray(state[f"omega{i}"][: n * M + 1: M], dtype=float)
        tau = np.asarray(applied[f"tau{i}"][: n * M], dtype=float).reshape(n, M).mean(axis=1)
        data[f"d_true{i}"] = tau - (a + b * cth) * (w[1:n + 1] - w[:n]) / Ts
    return {c: data[c] for c in COLUMNS if c in data}


def _divisor(Ts, step):
    M = round(Ts / step)
    if M < 1 or abs(M * step - Ts) > 1e-9 * Ts:
        raise EngineError(f"step {step!r} s is not Ts / M for a whole M (Ts = {Ts!r} s)")
    return M


@contextmanager
def _fmpy_string_parameters():
    """Let fmpy's SSP runner set String variables (its ``set_value`` raises for them); the
    runner is otherwise unchanged. Used only when a String parameter differs from the
    FMU's start value."""
    import fmpy.ssp.simulation as sim
    original = sim.set_value

    def set_value(component, name, value):
        variable = component.variables[name]
        if variable.type == "String":
            component.fmu.setString([variable.valueReference], [str(value)])
        else:
            original(component, name, value)
    sim.set_value = set_value
    try:
        yield
    finally:
        sim.set_value = original


@contextmanager
def _fmpy_unzip_folders_removed():
    """Remove the folders fmpy's SSP runner unzips the SSP and its FMUs into, also when a
    step fails (the runner removes them only after a complete run)."""
    import fmpy.ssp.simulation as sim
    original = sim.extract
    made = []

    def extract(filename, unzipdir=None, *args, **kwargs):
        path = original(filename, unzipdir, *args, **kwargs)
        if unzipdir is None:
            made.append(path)
        return path
    sim.extract = extract
    try:
        yield
    finally:
        sim.extract = original
        for path in made:
            shutil.rmtree(path, ignore_errors=True)


def run_ssp_fmpy(ssp_path, t_end: float, step: float | None = None, *,
                 allow_strings: bool = False) -> dict:
    """Run the SSP with fmpy's ``simulate_ssp`` from 0 to ``t_end`` s at communication step
    ``step`` s (default: the SSP's own, :func:`ssp_step`); return the per-sample record
    (numpy arrays by column name).

    fmpy 0.3.32 cannot set String parameters; with ``allow_strings`` a String parameter
    that differs from the FMU's start value is set through a small shim of its
    ``set_value`` (:func:`_fmpy_string_parameters`), else it raises :class:`EngineError`.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet
    from fmpy.ssp.simulation import simulate_ssp

    ssp_path = Path(ssp_path)
    step = ssp_step(ssp_path) if step is None else step
    params = ssp_parameters(ssp_path)
    starts = _fmu_starts(ssp_path)
    pset = ParameterSet(name="from-ssd")
    needs_shim = False
    for comp, vals in params.items():
        for name, (typ, text) in vals.items():
            if typ == "String":
                start = starts[comp].get(name, (None, None))[1]
                if text == start:
                    continue  # equal to the FMU's start value: nothing to set
                if not allow_strings:
                    raise EngineError(f"fmpy's SSP runner cannot set String parameters "
                                      f"({comp}.{name} = {text!r}, FMU start {start!r}); "
                                      f"allow_strings=True sets them through a shim")
                needs_shim = True
            pset.parameters.append(Parameter(name=f"{comp}.{name}", type=typ,
                                             value=_python_value(typ, text)))
    get = _sample_controller_params(params, starts)
    Ts = get("Ts")
    M = _divisor(Ts, step)
    n_steps = int(round(t_end / Ts)) * M
    with _fmpy_string_parameters() if needs_shim else nullcontext(), _fmpy_unzip_folders_removed():
        res = simulate_ssp(str(ssp_path), start_time=0.0, stop_time=float(t_end),
                           step_size=float(step), parameter_set=pset)
    if len(res) < n_steps:
        raise EngineError(f"fmpy returned {len(res)} rows, expected {n_steps}")
    res = res[:n_steps]
    # row r: after the step from t_r -> plant state at t_(r+1), controller outputs of step r,
    # plant inputs = the values it receives for the *next* step
    x0 = {n: float(params.get(PLANT.name, {}).get(f"{n}_0", ("Real", 0.0))[1]) for n in _STATE}
    state = {n: np.concatenate(([x0[n]], res[f"{PLANT.name}.{n}"])) for n in _STATE}
    ctrl = {n: res[f"{CONTROLLER.name}.{n}"] for n, _ in RECORDED[CONTROLLER.name]}
    applied = {}
    for c in CONNECTIONS:
        if c.end_element == PLANT.name:
            applied[c.end_connector] = np.concatenate(([0.0], res[c.end][:-1]))
    Jn = [(get(f"Jn{i}"), get(f"Jn{i}_cos")) for i in (1, 2)]
    return _record_from_grid(state, ctrl, applied, Ts=Ts, M=M, Jn=Jn)


def _libcosim_error(ex, what: str) -> EngineError:
    from libcosimpy._internal import get_last_error_message
    t = ex.status().current_time * 1e-9
    return EngineError(f"libcosim: {what} at t = {t:.10g} s: {get_last_error_message()}")


def run_ssp_libcosim(ssp_path, t_end: float, step: float | None = None) -> dict:
    """Run the SSP with libcosim (``CosimExecution.from_ssp_file``, fixed step ``step`` s,
    default the SSP's own, :func:`ssp_step`) from 0 to ``t_end`` s; return the per-sample
    record. Real variables come from a time-series observer; Boolean ones
    (``predictor_ready``) from a last-value observer read at each sample's step (the
    time-series observer has no Booleans)."""
    from libcosimpy.CosimObserver import CosimObserver

    ssp_path = Path(ssp_path)
    step = ssp_step(ssp_path) if step is None else step
    get = _sample_controller_params(ssp_parameters(ssp_path), _fmu_starts(ssp_path))
    Ts = get("Ts")
    M = _divisor(Ts, step)
    n = int(round(t_end / Ts))
    n_steps = n * M
    step_ns = int(round(step * 1e9))
    if abs(step_ns * 1e-9 - step) > 1e-12 * max(1.0, step):
        raise EngineError(f"step {step!r} s is not a whole number of nanoseconds (libcosim's clock)")
    ex = _libcosim_execution(ssp_path, step_ns)
    obs = CosimObserver.create_time_series(buffer_size=n_steps + 16)
    ex.add_observer(obs)
    index, booleans = _libcosim_observe(ex, obs)
    bool_rows = _libcosim_run(ex, booleans, n, M, step_ns)
    done = ex.status().current_time // step_ns
    if done < n_steps:
        raise EngineError(f"libcosim stopped after {done} of {n_steps} steps")
    state = {nm: _libcosim_series(obs, index, PLANT.name, nm, n_steps) for nm in _STATE}
    c_all = {nm: _libcosim_series(obs, index, CONTROLLER.name, nm, n_steps)
             for (comp, nm) in index if comp == CONTROLLER.name}
    # value at t_(i+1) = controller output after its step from t_i; the plant received, over
    # [t_i, t_i+1), the controller output transferred at t_i
    ctrl = {nm: v[1:] for nm, v in c_all.items()}
    applied = {c.end_connector: c_all[c.start_connector][:-1] for c in CONNECTIONS
               if c.end_element == PLANT.name}
    Jn = [(get(f"Jn{i}"), get(f"Jn{i}_cos")) for i in (1, 2)]
    record = _record_from_grid(state, ctrl, applied, Ts=Ts, M=M, Jn=Jn)
    for (_, name), rows in bool_rows.items():
        record[name] = rows
    return {c: record[c] for c in COLUMNS if c in record}


def _libcosim_execution(ssp_path: Path, step_ns: int):
    """A libcosim execution of the SSP at a fixed step of ``step_ns`` ns (errors logged only)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    try:
        return CosimExecution.from_ssp_file(str(ssp_path), step_size=step_ns)
    except AssertionError as exc:  # libcosimpy reports a failed load by assert
        raise EngineError(f"libcosim could not load {ssp_path}: {exc}") from None


def _libcosim_observe(ex, obs) -> tuple[dict, dict]:
    """Start the time series of every recorded Real variable; return ``{(component, name):
    (slave index, value reference)}`` of those and of the recorded Booleans."""
    from libcosimpy.CosimEnums import CosimVariableType
    index, booleans = {}, {}
    for comp in (PLANT.name, CONTROLLER.name):
        si = ex.slave_index_from_instance_name(comp)
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(si)}
        for name, typ in RECORDED[comp]:
            if typ == "Boolean":
                booleans[(comp, name)] = (si, refs[name])
            elif typ == "Real":
                if not obs.start_time_series(si, refs[name], CosimVariableType.REAL):
                    raise EngineError(f"libcosim: cannot observe {comp}.{name}")
                index[(comp, name)] = (si, refs[name])
    return index, booleans


def _libcosim_run(ex, booleans: dict, n: int, M: int, step_ns: int) -> dict:
    """Step the execution through n samples of M steps; return each Boolean's value per row
    (0.0 / 1.0), read after the step at which the record samples it: row k holds the
    controller's outputs of its step from t_kM, i.e. the values at step k M + 1 (as the Real
    series)."""
    from libcosimpy.CosimObserver import CosimObserver
    if not booleans:
        if not ex.simulate_until(n * M * step_ns):
            raise _libcosim_error(ex, "the simulation failed")
        return {}
    last = CosimObserver.create_last_value()
    ex.add_observer(last)
    rows = {key: np.zeros(n) for key in booleans}
    done = 0
    for k in range(n):
        if not ex.step(k * M + 1 - done):
            raise _libcosim_error(ex, "the simulation failed")
        done = k * M + 1
        for key, (si, vr) in booleans.items():
            rows[key][k] = float(bool(last.last_boolean_values(si, [vr])[0]))
    if done < n * M and not ex.step(n * M - done):
        raise _libcosim_error(ex, "the simulation failed")
    return rows


def _libcosim_series(obs, index: dict, comp: str, name: str, n_steps: int) -> np.ndarray:
    """The value of ``comp.name`` at t_i, i = 0..n_steps (step 0 read apart: the sample reader
    drops one sample per zero step number)."""
    si, vr = index[(comp, name)]
    _, s0, v0 = obs.time_series_real_samples(si, vr, 0, 2)
    _, steps, vals = obs.time_series_real_samples(si, vr, 1, n_steps)
    if list(s0[:1]) != [0] or len(vals) != n_steps or steps[0] != 1:
        raise EngineError(f"libcosim: {comp}.{name}: unexpected samples "
                          f"(step 0: {s0}, {len(vals)} of {n_steps} from step 1)")
    return np.asarray(list(v0[:1]) + list(vals))


#: The tools behind the SSP engines: ``(ssp path, t_end s, step s) -> record``.
SSP_RUNNERS = {"fmpy-ssp": lambda path, t_end, step: run_ssp_fmpy(path, t_end, step,
                                                                    allow_strings=True),
                "libcosim": run_ssp_libcosim}
