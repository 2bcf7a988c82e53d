"""The loader FMU in hosts that already run Python (fmpy, libcosimpy) and through libcosim's C library."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ._support import describe, fmpy_trace, parse_host_output, run_clean

pytestmark = pytest.mark.interop

ECHO_OUT = ["u", "gain", "y", "z", "root", "t_end"]


def _slave(fmu, name, unzip=None):
    from fmpy.fmi2 import FMU2Slave

    return FMU2Slave(guid=fmu.guid, unzipDirectory=str(unzip or fmu.unzipped), modelIdentifier=fmu.ident,
                     instanceName=name)


def _logging_callbacks(sink: list):
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)
    from fmpy import calloc, free

    def log(env, name, status, category, message):
        sink.append((status, (category or b"").decode(), message.decode()))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb


def test_fmpy_uses_the_host_interpreter(echo_fmu):
    logs: list = []
    s = _slave(echo_fmu, "logged")
    cb = _logging_callbacks(logs)
    s.instantiate(callbacks=cb, loggingOn=True)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal(echo_fmu.vrs("u"), [0.25])
    s.exitInitializationMode()
    for i in range(10):
        s.doStep(i * 0.1, 0.1)
    y, z, root = s.getReal(echo_fmu.vrs("y", "z", "root"))
    s.terminate()
    s.freeInstance()
    assert (y, z, root) == (0.5, math.erf(0.25), math.sqrt(10))
    assert any("using the host process's Python" in m and sys.executable in m for _, _, m in logs), logs


def test_fmpy_simulate_fmu(echo_fmu):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(echo_fmu.path), start_values={"u": -0.5, "gain": 4.0}, stop_time=1.0,
                       output_interval=0.01, step_size=0.01, output=["y", "root", "n_steps"])
    assert res["y"][-1] == -2.0
    assert res["n_steps"][-1] == 100 and res["root"][-1] == 10.0


def test_fmpy_several_instances(echo_fmu, tmp_path):
    """Instances of one extraction and of a second extraction of the same FMU, interleaved."""
    other = describe(echo_fmu.path, tmp_path / "second")
    slaves = [_slave(echo_fmu, "a"), _slave(echo_fmu, "b"), _slave(other, "c", other.unzipped)]
    for k, s in enumerate(slaves):
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal(echo_fmu.vrs("u", "gain"), [float(k + 1), 10.0 ** k])
        s.exitInitializationMode()
    for i in range(7 * 3):
        k = i % 3
        slaves[k].doStep((i // 3) * 0.5, 0.5)
    got = [s.getReal(echo_fmu.vrs("y", "root", "t_end")) for s in slaves]
    for s in slaves:
        s.terminate()
        s.freeInstance()
    assert got == [[1.0, math.sqrt(7), 3.5], [20.0, math.sqrt(7), 3.5], [300.0, math.sqrt(7), 3.5]]


def test_fmpy_fmu_state(echo_fmu):
    s = _slave(echo_fmu, "state")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal(echo_fmu.vrs("u"), [1.5])
    s.exitInitializationMode()
    vrs = echo_fmu.vrs("y", "root", "t_end")
    for i in range(5):
        s.doStep(i * 0.1, 0.1)
    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    for i in range(5, 9):
        s.doStep(i * 0.1, 0.1)
    end = s.getReal(vrs)
    s.setFMUstate(state)
    assert s.getReal(vrs)[1] == math.sqrt(5)
    for i in range(5, 9):
        s.doStep(i * 0.1, 0.1)
    assert s.getReal(vrs) == end
    restored = s.deSerializeFMUstate(blob)
    s.setFMUstate(restored)
    assert s.getReal(vrs)[1] == math.sqrt(5)
    s.freeFMUstate(restored)
    s.freeFMUstate(state)
    s.terminate()
    s.freeInstance()


_BESIDE = textwrap.dedent("""
    import json, sys
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave

    def load(path, name):
        md = read_model_description(path)
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
        return s, vr

    echo, evr = load(sys.argv[1], "echo")
    plain, pvr = load(sys.argv[2], "plain")
    echo2, _ = load(sys.argv[1], "echo2")
    for i in range(100):
        t, h = i * 0.01, 0.01
        echo.setReal([evr["u"]], [t])
        echo.doStep(t, h)
        (y,) = echo.getReal([evr["y"]])
        plain.setReal([pvr["x"]], [y])
        plain.doStep(t, h)
        echo2.doStep(t, h)
    out = {"y": echo.getReal([evr["y"]])[0], "acc": plain.getReal([pvr["acc"]])[0],
           "root2": echo2.getReal([evr["root"]])[0]}
    for s in (echo, plain, echo2):
        s.terminate(); s.freeInstance()
    print("RESULT " + json.dumps(out))
""")


def test_fmpy_beside_plain_pythonfmu_fmu(echo_fmu, plain_fmu, tmp_path):
    """The loader FMU and a plain pythonfmu FMU (pythonfmu's own binary) in one fmpy process, wired together."""
    script = tmp_path / "beside.py"
    script.write_text(_BESIDE)
    r = subprocess.run([sys.executable, str(script), str(echo_fmu.path), str(plain_fmu)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    out = json.loads(line[7:])
    # echo: y_i = 2 * t_i (u set to t before the step); plain integrates x + 1 = y + 1 with h = 0.01
    expected_acc = 0.0
    for i in range(100):
        expected_acc += (2.0 * (i * 0.01) + 1.0) * 0.01
    assert out["y"] == 2.0 * 0.99
    assert out["acc"] == expected_acc
    assert out["root2"] == 10.0


# ---------------------------------------------------------------------------------------------------------------
# libcosim


def _same_except_time(rows, ref, time_cols=(0, 6)):
    """libcosim keeps time in integer nanoseconds, so t and t_end (= t + h as the FMU saw them) may differ from
    fmpy's float arithmetic in the last bit; every other value must be identical."""
    assert len(rows) == len(ref)
    for a, b in zip(rows, ref):
        for j, (x, y) in enumerate(zip(a, b)):
            if j in time_cols:
                assert x == pytest.approx(y, rel=1e-14, abs=1e-15)
            else:
                assert x == y
    return True


def _libcosimpy_run(fmu_path, vr, n, h, start, outputs, instances=1):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    ex = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    idx = []
    for k in range(instances):
        i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path), instance_name=f"inst{k}"))
        assert i >= 0
        for name, v in start.items():
            assert ex.real_initial_value(i, vr[name], v)
        idx.append(i)
    obs = CosimObserver.create_last_value()
    assert ex.add_observer(obs)
    rows = {k: [] for k in range(instances)}
    for step in range(n):
        assert ex.step()
        for k, i in enumerate(idx):
            rows[k].append([(step + 1) * h, *obs.last_real_values(i, [vr[o] for o in outputs])])
    return rows


def test_libcosimpy_equals_fmpy(echo_fmu):
    pytest.importorskip("libcosimpy")
    n, h, start = 200, 0.01, {"u": 0.75, "gain": -2.0}
    rows = _libcosimpy_run(echo_fmu.path, echo_fmu.vr, n, h, start, ECHO_OUT, instances=2)
    ref = fmpy_trace(echo_fmu, n, h, start, ECHO_OUT)
    assert _same_except_time(rows[0], ref) and _same_except_time(rows[1], ref)
    assert rows[0][-1][3:6] == [-1.5, math.erf(0.75), math.sqrt(200)]


def test_libcosim_c_host_equals_fmpy(cosim_host, echo_fmu):
    n, h, start = 1000, 0.001, {"u": 0.5, "gain": 3.0}
    args = [cosim_host, echo_fmu.path, n, h, "--get", ",".join(map(str, echo_fmu.vrs(*ECHO_OUT))), "--trace",
            "--instances", "2"]
    for k, v in start.items():
        args += ["--set", f"{echo_fmu.vr[k]}={v!r}"]
    r = run_clean(args)
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    assert out["done"]
    ref = fmpy_trace(echo_fmu, n, h, start, ECHO_OUT)
    assert _same_except_time(out["trace"]["inst0"], ref) and _same_except_time(out["trace"]["inst1"], ref)
    assert out["final"]["inst0"][:5] == [0.5, 3.0, 1.5, math.erf(0.5), math.sqrt(1000)]


# ---------------------------------------------------------------------------------------------------------------
# the project's controller


def _controller_io(fmu):
    inputs = {k: v for k, v in {"theta1": 0.05, "theta2": -0.02, "omega1": 0.0, "omega2": 0.0}.items()
              if k in fmu.vr}
    outputs = [o for o in ["tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2", "ref1", "ref2"] if o in fmu.vr]
    return inputs, outputs


@pytest.mark.slow
def test_controller_libcosim_c_host_equals_fmpy(cosim_host, controller_fmu):
    inputs, outputs = _controller_io(controller_fmu)
    n, h = 1000, 0.001
    args = [cosim_host, controller_fmu.path, n, h, "--get", ",".join(map(str, controller_fmu.vrs(*outputs))),
            "--trace"]
    for k, v in inputs.items():
        args += ["--set", f"{controller_fmu.vr[k]}={v!r}"]
    r = run_clean(args, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    trace = parse_host_output(r.stdout)["trace"]["inst0"]
    assert len(trace) == n and all(math.isfinite(x) for row in trace for x in row)
    ref = fmpy_trace(controller_fmu, n, h, inputs, outputs)
    # libcosim's integer-nanosecond clock may move a value by rounding of t; torques agree to 1e-9
    np.testing.assert_allclose(np.array(trace), np.array(ref), rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_controller_libcosimpy_equals_fmpy(controller_fmu):
    pytest.importorskip("libcosimpy")
    inputs, outputs = _controller_io(controller_fmu)
    n, h = 300, 0.001
    rows = _libcosimpy_run(controller_fmu.path, controller_fmu.vr, n, h, inputs, outputs)
    ref = fmpy_trace(controller_fmu, n, h, inputs, outputs)
    np.testing.assert_allclose(np.array(rows[0]), np.array(ref), rtol=1e-9, atol=1e-12)
