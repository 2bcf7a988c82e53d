"""The controller FMU (issue 4): built by the project's build step into a temp dir, driven through fmpy.

The FMU is built once per session with :func:`harness.build.build_controller` (the patched
modelDescription, the native loader with the error_status check). Every run is compared with the
core (:func:`dobcore.fmu.runtime.make_controller`, on the same backend as the FMU) or the reference loop;
the closed-loop and sampling comparisons run once per backend (compiled C kernel, Python).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.fmu

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,  # noqa: E402
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Error)

from dobcore.fmu.runtime import make_controller  # noqa: E402
from dobcore.fmu.variables import OUTPUTS, PARAMETERS, VARIABLES, value_reference  # noqa: E402
from dobcore.params import ControllerParams  # noqa: E402

TS = ControllerParams().Ts
MEAS = ("theta1", "theta2", "omega1", "omega2")
REFS = ("theta1_ref", "theta2_ref")
REAL_OUTPUTS = tuple(v.name for v in OUTPUTS if v.type == "Real")
VR = {v.name: value_reference(v.name) for v in VARIABLES}


# ---------------------------------------------------------------------------------------------------------------
# build + helpers
# ---------------------------------------------------------------------------------------------------------------

class BuiltFmu:
    def __init__(self, path: Path, unzipped: Path):
        self.path = path
        self.unzipped = unzipped
        with zipfile.ZipFile(path) as z:
            self.xml = z.read("modelDescription.xml").decode("utf-8")
            self.cfg = z.read("resources/attractor_dob_python.cfg").decode("utf-8")
            z.extractall(unzipped)
        self.root = ET.fromstring(self.xml)
        self.ident = self.root.find("CoSimulation").get("modelIdentifier")
        self.guid = self.root.get("guid")


@pytest.fixture(scope="session")
def controller(tmp_path_factory) -> BuiltFmu:
    import shutil

    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    from harness.build import build_controller

    tmp = tmp_path_factory.mktemp("controller_fmu")
    path = build_controller(tmp / "dist")
    return BuiltFmu(path, tmp / "unzipped")


class Slave:
    """fmpy FMU2Slave of the controller with a logger that records (status, message)."""

    def __init__(self, fmu: BuiltFmu, name: str = "ctrl"):
        from fmpy.fmi2 import calloc, free
        from fmpy.logging import addLoggerProxy

        self.messages: list[tuple[int, str]] = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))  # formats the printf-style message
        self._callbacks = cb
        self.s = FMU2Slave(guid=fmu.guid, unzipDirectory=str(fmu.unzipped), modelIdentifier=fmu.ident,
                           instanceName=name)
        self.s.instantiate(callbacks=cb, loggingOn=True)
        self.t = 0.0

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode("utf-8", "replace") if message else ""))

    def errors(self) -> list[str]:
        return [m for st, m in self.messages if st >= fmi2Error]

    def init(self, **params):
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self.set(**params)
        self.s.exitInitializationMode()
        self.t = 0.0

    def set(self, **values):
        for name, value in values.items():
            kind = VARIABLES[VR[name]].type
            getattr(self.s, "set" + kind)([VR[name]], [value])

    def get(self, *names):
        out = [getattr(self.s, "get" + VARIABLES[VR[n]].type)([VR[n]])[0] for n in names]
        return [v.decode("utf-8") if isinstance(v, bytes) else v for v in out]

    def step(self, h: float, inputs=None):
        if inputs:
            self.s.setReal([VR[k] for k in inputs], list(inputs.values()))
        self.s.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def outputs(self):
        return self.s.getReal([VR[n] for n in REAL_OUTPUTS]) + [float(self.s.getBoolean(
            [VR["predictor_ready"]])[0])]

    def free(self):
        try:
            self.s.terminate()
        except FMICallException:
            pass
        self.s.freeInstance()


def core_outputs(o):
    return [getattr(o, n) for n in REAL_OUTPUTS] + [float(o.predictor_ready)]


def synthetic(t: float) -> dict[str, float]:
    """A periodic measurement (two incommensurate tones per axis), so the attractor library fills."""
    w = 2 * math.pi
    th1 = 0.3 * math.sin(w * 0.5 * t) + 0.05 * math.sin(w * 1.7 * t)
    th2 = 0.2 * math.sin(w * 0.8 * t + 0.4)
    om1 = 0.3 * w * 0.5 * math.cos(w * 0.5 * t) + 0.05 * w * 1.7 * math.cos(w * 1.7 * t)
    om2 = 0.2 * w * 0.8 * math.cos(w * 0.8 * t + 0.4)
    return {"theta1": th1, "theta2": th2, "omega1": om1, "omega2": om2}


def rss_kib() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


# ---------------------------------------------------------------------------------------------------------------
# the FMU as built
# ---------------------------------------------------------------------------------------------------------------

def test_validate_fmu_clean(controller):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(controller.path)) == []


def test_loader_has_error_status_vr_and_the_generated_variable_table(controller):
    """The cfg names the error flag; the loader was compiled with the native FMU's generated variable table (the
    same header but for the GUID), which it ships with its sources and the gate's."""
    import zipfile

    from harness.build.native import vars_header

    lines = controller.cfg.splitlines()
    assert f"error_status_vr={value_reference('error_status')}" in lines
    assert not [ln for ln in lines if ln.startswith(("var=", "guid="))]  # no table parsed at run time
    with zipfile.ZipFile(controller.path) as z:
        shipped = z.read("resources/loader/adob_vars.h").decode()
        names = set(z.namelist())
    assert shipped == vars_header(controller.guid)
    assert f'#define ADOB_GUID "{controller.guid}"' in shipped
    assert {"resources/loader/adob_gate.c", "resources/loader/adob_gate.h", "resources/loader/python_boot.c",
            "resources/loader/exchange_block.c"} <= names


def test_model_description_matches_table(controller):
    root = controller.root
    svs = root.find("ModelVariables").findall("ScalarVariable")
    assert [sv.get("name") for sv in svs] == [v.name for v in VARIABLES]
    assert [int(sv.get("valueReference")) for sv in svs] == [value_reference(v.name) for v in VARIABLES]
    units = {u.get("name") for u in root.find("UnitDefinitions").findall("Unit")}
    assert units == {v.unit for v in VARIABLES if v.unit}
    for sv, v in zip(svs, VARIABLES):
        typed = sv[0]
        assert typed.tag == v.type, v.name
        assert sv.get("causality") == v.causality, v.name
        assert sv.get("variability") == v.variability, v.name
        if v.type == "Real" and v.unit:
            assert typed.get("unit") == v.unit, v.name
        if v.min is not None and v.type in ("Real", "Integer"):
            assert float(typed.get("min")) == v.min, v.name
        if v.max is not None and v.type in ("Real", "Integer"):
            assert float(typed.get("max")) == v.max, v.name
        if v.causality == "output":
            assert sv.get("initial") == "calculated" and typed.get("start") is None, v.name
        if v.causality == "parameter":
            start = typed.get("start")
            if v.type == "Real":
                assert float(start) == v.start, v.name
            elif v.type == "Integer":
                assert int(start) == v.start, v.name
            elif v.type == "Boolean":
                assert start == ("true" if v.start else "false"), v.name
            else:
                assert start == v.start, v.name
    cs = root.find("CoSimulation")
    assert cs.get("needsExecutionTool") == "false"  # the model runs in-process; PyFMI refuses "true"
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"

    index = {v.name: str(i + 1) for i, v in enumerate(VARIABLES)}
    ms = root.find("ModelStructure")
    outs = [(u.get("index"), u.get("dependencies")) for u in ms.find("Outputs").findall("Unknown")]
    assert outs == [(index[v.name], "") for v in OUTPUTS]
    deps = {"ref1": index["theta1_ref"], "ref2": index["theta2_ref"]}
    inits = [(u.get("index"), u.get("dependencies")) for u in ms.find("InitialUnknowns").findall("Unknown")]
    assert inits == [(index[v.name], deps.get(v.name, "")) for v in OUTPUTS]


def test_only_binaries_that_run_are_shipped(controller):
    """pythonfmu's stock win64/darwin64 binaries have no loader, cfg or kernel: not shipped."""
    with zipfile.ZipFile(controller.path) as z:
        platforms = {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") >= 2}
    assert platforms == {"linux64"}


def test_fmu_defaults_equal_core_defaults():
    p = ControllerParams()
    for v in PARAMETERS:
        obj, attr = (p.attractor, v.field.split(".", 1)[1]) if v.field.startswith("attractor.") else (p, v.field)
        assert getattr(obj, attr) == v.start, v.name
    assert p.predictor == "attractor"


# ---------------------------------------------------------------------------------------------------------------
# closed loop and sampling
# ---------------------------------------------------------------------------------------------------------------

BACKENDS = ("compiled", "python")


@pytest.mark.parametrize("backend", BACKENDS)
def test_cosim_with_python_plant_reproduces_reference_loop(controller, backend):
    from harness.engine.reference import PlantIntegrator, run_reference_loop
    from plant_model.reference import PlantParams

    t_end, solver_step = 10.0, 0.25e-3
    ref = run_reference_loop(ControllerParams(backend=backend), PlantParams(), t_end=t_end,
                             solver_step=solver_step)
    assert ref.error is None
    n = len(ref["tau1"])
    assert n == int(round(t_end / TS))
    integ = PlantIntegrator(PlantParams())
    s = Slave(controller)
    try:
        s.init(backend=backend)
        x = (0.0, 0.0, 0.0, 0.0)
        got = {k: np.empty(n) for k in ("tau1", "tau2", "d_fb1", "d_est1", "ref1", "predictor_ready")}
        for k in range(n):
            s.step(TS, dict(zip(MEAS, x)))
            tau1, tau2, d_fb1, d_est1, ref1 = s.get("tau1", "tau2", "d_fb1", "d_est1", "ref1")
            for name, v in zip(("tau1", "tau2", "d_fb1", "d_est1", "ref1"), (tau1, tau2, d_fb1, d_est1, ref1)):
                got[name][k] = v
            got["predictor_ready"][k] = float(s.get("predictor_ready")[0])
            x = integ.advance(x, tau1, tau2, TS, solver_step)
        assert not s.errors()
    finally:
        s.free()
    for name in got:
        np.testing.assert_allclose(got[name], ref[name], rtol=0, atol=1e-12, err_msg=name)
    assert ref["predictor_ready"][-1] == 1.0  # the attractor predictor was on in the compared run
    assert np.max(np.abs(ref["tau1"])) > 0.0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("ratio", [0.25, 3.0], ids=["Ts/4", "3Ts"])
def test_sampling_at_k_Ts_whatever_the_communication_step(controller, ratio, backend):
    h = ratio * TS
    t_end = 3.0
    n_steps = int(round(t_end / h))
    ctrl = make_controller(ControllerParams(backend=backend))
    s = Slave(controller)
    try:
        s.init(backend=backend)
        last = None
        k = 0
        for i in range(n_steps):
            t = i * h
            u = synthetic(t)
            s.step(h, u)
            # the core: every sample k with t <= k*Ts < t + h, with the inputs of this step
            while k * TS < t + h - 1e-9 * TS:
                last = core_outputs(ctrl.sample(*(u[m] for m in MEAS)))
                k += 1
            assert s.outputs() == last, f"step {i} (t = {t:g} s)"
        assert k == int(round(t_end / TS))
        assert not s.errors()
    finally:
        s.free()


# ---------------------------------------------------------------------------------------------------------------
# state, reset, instances
# ---------------------------------------------------------------------------------------------------------------

def _run(s: Slave, n: int):
    rows = []
    for _ in range(n):
        s.step(TS, synthetic(s.t))
        rows.append(s.outputs())
    return rows


def test_state_get_set_and_serialize_reproduce_outputs_bit_for_bit(controller):
    s = Slave(controller, "a")
    other = Slave(controller, "b")
    try:
        s.init()
        _run(s, 500)  # 5 s: the library has filled past min_library, the predictor is on
        assert s.get("predictor_ready")[0]
        state = s.s.getFMUstate()
        blob = s.s.serializeFMUstate(state)
        t_saved = s.t
        first = _run(s, 200)
        s.s.setFMUstate(state)
        s.t = t_saved
        again = _run(s, 200)
        assert again == first
        s.s.freeFMUstate(state)

        other.init()
        st2 = other.s.deSerializeFMUstate(blob)
        other.s.setFMUstate(st2)
        other.s.freeFMUstate(st2)
        other.t = t_saved
        restored = _run(other, 200)
        assert restored == first
        assert not s.errors() and not other.errors()
    finally:
        s.free()
        other.free()


def test_reset_restores_defaults(controller):
    s = Slave(controller)
    try:
        s.init(kp1=123.0, q=2, predictor="linear", actuated2=True, dob_cutoff=20.0)  # two axes: a stable g
        _run(s, 50)
        assert s.get("kp1", "q", "predictor", "actuated2") == [123.0, 2, "linear", True]
        s.s.reset()
        for v in PARAMETERS:
            assert s.get(v.name)[0] == v.start, v.name
        assert s.get("error_status") == [0]
        s.init()
        after_reset = _run(s, 300)
    finally:
        s.free()
    fresh = Slave(controller, "fresh")
    try:
        fresh.init()
        assert _run(fresh, 300) == after_reset
    finally:
        fresh.free()


def test_two_instances_are_independent(controller):
    pa, pb = ControllerParams(), ControllerParams(predictor="estimate", kp1=250.0)
    ca, cb = make_controller(pa), make_controller(pb)
    a, b = Slave(controller, "A"), Slave(controller, "B")
    try:
        a.init()
        b.init(predictor="estimate", kp1=250.0)
        for i in range(400):
            u = synthetic(i * TS)
            ub = {k: 0.5 * v for k, v in u.items()}
            a.step(TS, u)
            b.step(TS, ub)
            assert a.outputs() == core_outputs(ca.sample(*(u[m] for m in MEAS))), i
            assert b.outputs() == core_outputs(cb.sample(*(ub[m] for m in MEAS))), i
    finally:
        a.free()
        b.free()


# ---------------------------------------------------------------------------------------------------------------
# exchange buffer: the loader answers get/set of inputs and outputs from the slave's own memory
# ---------------------------------------------------------------------------------------------------------------

def _python_view(s: Slave) -> np.ndarray:
    """The slave's exchange buffer as Python sees it, read through the FMU state (dobcore.fmu.state_format)."""
    from dobcore.fmu.state_format import decode

    st = s.s.getFMUstate()
    state = decode(bytes(s.s.serializeFMUstate(st)))
    s.s.freeFMUstate(st)
    return np.array(state.exchange)


def test_loader_serves_inputs_and_outputs_from_the_slave_buffer(controller):
    from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS

    # the FMU's private copy of dobcore.fmu.exchange (harness.build.controller.private_layout)
    assert any(ln.startswith("exchange_module=adob_") and ln.endswith(".dobcore.fmu.exchange")
               for ln in controller.cfg.splitlines())
    names = EXCHANGE_INPUTS + EXCHANGE_OUTPUTS
    s = Slave(controller, "exchange")
    try:
        s.init()
        u = {"theta1": 0.11, "theta2": -0.7, "omega1": 1.5, "omega2": -2.25, "theta1_ref": 0.3,
             "theta2_ref": -0.1}
        s.s.setReal([VR[k] for k in u], list(u.values()))  # served by the loader
        assert s.s.getReal([VR[k] for k in u]) == list(u.values())
        view = _python_view(s)
        assert [view[names.index(k)] for k in u] == list(u.values())  # the slave sees the loader's writes
        for i in range(3):
            s.step(TS)
        view = _python_view(s)
        got = s.s.getReal([VR[k] for k in REAL_OUTPUTS])
        assert got == [view[names.index(k)] for k in REAL_OUTPUTS]
        assert got[0] != 0.0
        # a set that also touches a parameter is forwarded whole, to the checking setters
        s.s.reset()
        s.s.setupExperiment(startTime=0.0)
        s.s.enterInitializationMode()
        s.s.setReal([VR["theta1"], VR["kp1"]], [0.25, 200.0])
        assert s.s.getReal([VR["theta1"], VR["kp1"]]) == [0.25, 200.0]
        s.s.exitInitializationMode()
        s.t = 0.0
        # after fmi2Reset the loader holds the new slave's buffer: the sample sees these inputs
        u2 = {"theta1": -0.05, "theta2": 0.4, "omega1": 0.2, "omega2": 0.9}
        s.step(TS, u2)
        core = make_controller(ControllerParams(kp1=200.0))
        assert s.outputs() == core_outputs(core.sample(*(u2[m] for m in MEAS)))
        assert not s.errors()
    finally:
        s.free()


# ---------------------------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------------------------

BAD_PARAMETERS = {
    "q=0": ({"q": 0}, "q"),
    "N=2,q=3": ({"N": 2, "q": 3}, "N"),
    "tau not k*Ts": ({"tau": 0.085}, "tau"),
    "Ts=0": ({"Ts": 0.0}, "Ts"),
    "Ts<0": ({"Ts": -0.01}, "Ts"),
    "Jn1=NaN": ({"Jn1": float("nan")}, "Jn1"),
    "predictor=bogus": ({"predictor": "bogus"}, "predictor"),
}


@pytest.mark.parametrize("case", list(BAD_PARAMETERS), ids=list(BAD_PARAMETERS))
def test_invalid_parameter_exit_initialization_mode_error(controller, case):
    values, name = BAD_PARAMETERS[case]
    s = Slave(controller)
    try:
        s.s.setupExperiment(startTime=0.0)
        s.s.enterInitializationMode()
        try:  # a value outside the table's min/max is refused by the setter (and not stored) ...
            s.set(**values)
        except FMICallException as exc:
            assert exc.status == fmi2Error
            assert any(name in m and "not allowed" in m for m in s.errors()), s.messages
            assert s.get(name)[0] != values[name]
        else:  # ... a combination that is wrong (N < q + 1, tau not k*Ts) at initialisation
            with pytest.raises(FMICallException) as exc:
                s.s.exitInitializationMode()
            assert exc.value.status == fmi2Error
            errs = s.errors()
            assert errs and any("invalid parameter" in m and name in m for m in errs), s.messages
        # still usable: reset, then a successful run
        s.s.reset()
        s.messages.clear()
        s.init()
        rows = _run(s, 100)
        assert all(math.isfinite(v) for r in rows for v in r)
        assert not s.errors()
    finally:
        s.free()


@pytest.mark.parametrize("bad", [float("nan"), float("inf")], ids=["nan", "inf"])
def test_non_finite_measurement_is_a_dostep_error_never_a_nan_torque(controller, bad):
    s = Slave(controller)
    try:
        s.init()
        _run(s, 20)
        u = synthetic(s.t)
        before = s.get("omega1")[0]
        u["omega1"] = bad
        with pytest.raises(FMICallException) as exc:  # refused at the setter, nothing stored
            s.s.setReal([VR[k] for k in u], list(u.values()))
        assert exc.value.status == fmi2Error
        assert any("omega1" in m and "finite" in m for m in s.errors()), s.messages
        assert s.get("omega1") == [before]
        s.s.doStep(currentCommunicationPoint=s.t, communicationStepSize=TS)
        assert all(math.isfinite(v) for v in s.outputs())
    finally:
        s.free()


def test_parameter_after_initialisation_is_an_error(controller):
    s = Slave(controller)
    try:
        s.init()
        _run(s, 5)
        with pytest.raises(FMICallException) as exc:
            s.s.setReal([VR["Ts"]], [0.02])
        assert exc.value.status == fmi2Error
        assert any("Ts" in m and "after initialisation" in m for m in s.errors()), s.messages
        assert s.get("Ts") == [TS]
        # the failure is reported once: the next calls succeed
        s.messages.clear()
        _run(s, 5)
        assert not s.errors()
        with pytest.raises(FMICallException):
            s.s.setString([VR["predictor"]], ["none"])
        with pytest.raises(FMICallException):
            s.s.setInteger([VR["q"]], [2])
        with pytest.raises(FMICallException):
            s.s.setBoolean([VR["actuated2"]], [True])
    finally:
        s.free()


def test_step_not_at_current_time_is_an_error(controller):
    s = Slave(controller)
    try:
        s.init()
        _run(s, 3)
        with pytest.raises(FMICallException) as exc:
            s.s.doStep(currentCommunicationPoint=s.t + 0.5, communicationStepSize=TS)
        assert exc.value.status == fmi2Error
        assert any("does not start at the current time" in m for m in s.errors()), s.messages
    finally:
        s.free()


# ---------------------------------------------------------------------------------------------------------------
# long run
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_one_hour_at_10ms_memory_bounded_outputs_finite(controller):
    n = int(round(3600.0 / TS))
    lib = ControllerParams().attractor.library_size
    s = Slave(controller, "long")
    vr_in = [VR[k] for k in MEAS]
    vr_out = [VR[k] for k in REAL_OUTPUTS]
    try:
        s.init()
        rss = {}
        worst = 0.0
        for i in range(n):
            t = i * TS
            u = synthetic(t)
            s.s.setReal(vr_in, [u[k] for k in MEAS])
            s.s.doStep(currentCommunicationPoint=t, communicationStepSize=TS)
            if i % 50 == 0 or i == n - 1:
                out = s.s.getReal(vr_out)
                assert all(math.isfinite(v) for v in out), (t, out)
                worst = max(worst, max(abs(v) for v in out))
            if i in (10 * lib, n // 2, n - 1):  # library full long before the first mark
                rss[i] = rss_kib()
        assert not s.errors()
        # the library cap, read from the full FMU state (dobcore.fmu.state_format: the kernel image)
        from dobcore.fmu.variables import params_from_values
        from dobcore.fmu.state_format import decode

        st = s.s.getFMUstate()
        state = decode(bytes(s.s.serializeFMUstate(st)))
        s.s.freeFMUstate(st)
        ctrl = make_controller(params_from_values(state.parameters))
        ctrl.set_kernel_state(state.kernel)
        assert ctrl.k == n
        appended, kept = ctrl.library_count(0)  # the compiled kernel, the FMU's default backend
        assert appended > 10 * lib and kept == lib
        marks = sorted(rss)
        growth = rss[marks[-1]] - rss[marks[0]]
        print(f"\nRSS (KiB) at sample: {rss}; growth {growth} KiB; max |output| {worst:.3g}")
        assert growth < 20 * 1024, f"RSS grew by {growth} KiB after the library filled: {rss}"
    finally:
        s.free()


def test_resources_hold_exactly_the_runtime(controller):
    """What ships is what runs: the core in the FMU is the set the build declares (CORE_RUNTIME), no
    offline analysis (embedding_selection), no C source of the kernel, no byte-code."""
    from harness.build.core_files import CORE_RUNTIME

    with zipfile.ZipFile(controller.path) as z:
        names = [n for n in z.namelist() if n.startswith("resources/")]
    core = {n.split("/dobcore/", 1)[1] for n in names if "/dobcore/" in n}
    assert core == set(CORE_RUNTIME)
    assert {n.split("/")[1] for n in names if n.count("/") == 1} == {
        "attractor_dob_python.cfg", "slavemodule.txt", next(n.split("/")[1] for n in names
                                                             if n.startswith("resources/attractor_dob_fmu_"))}
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", "selection.py"))]
