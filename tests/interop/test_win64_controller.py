"""The native controller's win64 DLL in the closed loop under Wine: AttractorDOB-native.fmu and
DoublePendulum.fmu, both binaries/win64 (MinGW-w64), through tests/interop/c_host/loop_host.c cross-compiled for
win64, against the same host, source and FMUs on linux64: the same angles within 1e-9 rad over 60 s for every
predictor mode but attractor_literal, which is compared over its first 10 s. Not bit for bit: MinGW's sin, cos,
exp and tanh differ from glibc's in the last bit (the first difference appears at sample 25), and a loop
amplifies that. Measured over 60 s: none/estimate/attractor 1e-16..1e-14 rad (torques 1e-12 N m), linear
1.5e-10 rad (its chattering torque 2e-7 N m); attractor_literal (no gate, ridge toward zero, its torque at the
limit) 4e-11 rad at 10 s, 4e-7 rad at 20 s and 6e-3 rad at 30 s: two runs of a sensitive loop part as any two
libm make them part. Skips with the reason without MinGW-w64 or Wine."""
from __future__ import annotations

import zipfile

import pytest

from ._support import C_HOST_DIR, compile_c, describe, run_clean
from ._win64 import Wine, compile_win64

MODES = ("none", "estimate", "linear", "attractor", "attractor_literal")
N, H = 6000, 0.01  # 60 s at Ts
TOL = 1e-9  # rad
#: samples compared per mode (all N but for the literal form, see the module docstring)
COMPARED = {"attractor_literal": 1000}
MEAS = ("theta1", "theta2", "omega1", "omega2")
PLANT_OUT = ("theta1", "theta2")
CTRL_OUT = ("tau1", "d_est1", "d_fb1")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    from harness.build.native import build_native_fmu
    from plant_model.build import build_fmu, mingw_cc

    if mingw_cc() is None:
        pytest.skip("MinGW-w64 not installed: the native FMUs have no win64 binaries")
    tmp = tmp_path_factory.mktemp("win64_loop")
    return (describe(build_fmu(tmp / "dist"), tmp / "plant"),
            describe(build_native_fmu(tmp / "dist"), tmp / "controller"))


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    d = tmp_path_factory.mktemp("loop_hosts")
    return (compile_c(C_HOST_DIR / "loop_host.c", d / "loop_host", f"-I{C_HOST_DIR}", "-ldl"),
            compile_win64(C_HOST_DIR / "loop_host.c", d / "loop_host.exe"))


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    return Wine(tmp_path_factory.mktemp("wine") / "prefix")


def _vrs(fmu, names):
    return ",".join(str(fmu.vr[n]) for n in names)


def _args(plant, ctrl, plant_dir, ctrl_dir, mode):
    return [plant_dir, plant.ident, plant.guid, ctrl_dir, ctrl.ident, ctrl.guid, str(N), repr(H),
            "--p2c", f"{_vrs(plant, MEAS)}={_vrs(ctrl, MEAS)}", "--c2p", f"{_vrs(ctrl, ('tau1', 'tau2'))}="
            f"{_vrs(plant, ('tau1', 'tau2'))}", "--get-p", _vrs(plant, PLANT_OUT), "--get-c", _vrs(ctrl, CTRL_OUT),
            "--str-c", f"{ctrl.vr['predictor']}={mode}"]


def _trace(stdout: str):
    rows = [[float(x) for x in line.split()[2:]] for line in stdout.splitlines() if line.startswith("step ")]
    assert stdout.rstrip().endswith("done"), stdout[-2000:]
    return rows


def test_native_fmus_ship_win64(fmus):
    for fmu in fmus:
        assert f"binaries/win64/{fmu.ident}.dll" in zipfile.ZipFile(fmu.path).namelist()


@pytest.mark.parametrize("mode", MODES)
def test_closed_loop_under_wine_equals_linux64(fmus, hosts, wine, mode):
    plant, ctrl = fmus
    linux, win = hosts
    ref = run_clean([linux, *_args(plant, ctrl, str(plant.unzipped), str(ctrl.unzipped), mode)])
    got = wine.run(win, *_args(plant, ctrl, wine.path(plant.unzipped), wine.path(ctrl.unzipped), mode))
    assert ref.returncode == 0, ref.stdout[-2000:] + ref.stderr
    assert got.returncode == 0, got.stdout[-2000:] + got.stderr
    a, b = _trace(ref.stdout), _trace(got.stdout)
    assert len(a) == len(b) == N
    angles = range(1, 1 + len(PLANT_OUT))  # columns: time, theta1, theta2, then the controller's
    n = COMPARED.get(mode, N)
    worst = max(abs(ra[j] - rb[j]) for ra, rb in zip(a[:n], b[:n]) for j in angles)
    assert worst <= TOL, f"{mode}: win64 under Wine differs from linux64 by {worst:.3g} rad in {n * H:g} s"
    assert max(abs(r[0]) for r in a) > 0.2  # the loop tracked the 0.3 rad reference


def test_win64_controller_state_and_instances_under_wine(fmus, tmp_path, wine):
    """The win64 DLL through host.c under Wine: two instances agree, the FMU state (get, set, serialize,
    deserialize) replays the second half exactly, and the trace equals the linux64 build's within 1e-9."""
    from ._pythons import CONTROLLER_OUT, CONTROLLER_START, host_args
    from ._support import parse_host_output

    _, ctrl = fmus
    linux = compile_c(C_HOST_DIR / "host.c", tmp_path / "host", "-ldl", "-lpthread")
    win = compile_win64(C_HOST_DIR / "host.c", tmp_path / "host.exe", "-lpthread")
    args = host_args(ctrl, 600, 0.01, CONTROLLER_START, CONTROLLER_OUT, "--trace", "--instances", "2",
                     "--state-check")
    ref = parse_host_output(run_clean([linux, *args]).stdout)
    got = parse_host_output(wine.run(win, wine.path(ctrl.unzipped), *args[1:]).stdout)
    assert got["done"] and got["state_check"] == 1 and ref["state_check"] == 1
    assert got["trace"]["inst0"] == got["trace"]["inst1"]
    worst = max(abs(x - y) for ra, rb in zip(ref["trace"]["inst0"], got["trace"]["inst0"]) for x, y in zip(ra, rb))
    assert len(got["trace"]["inst0"]) == 600 and worst <= 1e-9, worst


def test_win64_controller_messages_read_as_on_linux64(fmus, tmp_path, wine):
    """Refused values and parameter sets: the same status and message from the DLL under Wine as from the .so
    (the Python repr of values and %g both through MinGW's C99 printf)."""
    _, ctrl = fmus
    linux = compile_c(C_HOST_DIR / "host.c", tmp_path / "host", "-ldl", "-lpthread")
    win = compile_win64(C_HOST_DIR / "host.c", tmp_path / "host.exe", "-lpthread")
    for bad in ({"Ts": 0.0}, {"tau": 0.085}, {"Jn1_cos": 1.3}, {"omega1": 1e300}, {"Ts": 200.0}, {"theiler": 1e-7}):
        sets = [a for k, v in bad.items() for a in ("--set", f"{ctrl.vr[k]}={v!r}")]
        tail = [ctrl.ident, ctrl.guid, "1", "0.01", *sets, "--get", "0"]
        a = run_clean([linux, str(ctrl.unzipped), *tail])
        b = wine.run(win, wine.path(ctrl.unzipped), *tail)
        logs = [[ln for ln in r.stdout.splitlines() if ln.startswith("LOG")] for r in (a, b)]
        assert logs[0] and logs[0] == logs[1], (bad, logs)
