"""The plant's win64 DLL (binaries/win64/DoublePendulum.dll, MinGW-w64) under Wine, through the C host
(tests/interop/c_host/host.c) cross-compiled for win64, against the linux64 .so through the same host
compiled with gcc: the same trajectory within 1e-9 (the two C math libraries may differ in the last bit).
Starts that are not chaotic: from a chaotic one (theta1_0 = 2.5, omega2_0 = 3, b2 = 0.01) last-bit differences
grow to 4e-8 in 20 s, as between any two libm."""
from __future__ import annotations

import zipfile

import pytest

from ._support import C_HOST_DIR, compile_c, describe, parse_host_output, run_clean
from ._win64 import Wine, compile_win64

N, H = 2000, 0.01  # 20 s
TOL = 1e-9
OUT = ["theta1", "theta2", "omega1", "omega2", "alpha1", "alpha2", "energy"]


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    return Wine(tmp_path_factory.mktemp("wine") / "prefix")


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    from plant_model.build import build_fmu, mingw_cc

    if mingw_cc() is None:
        pytest.skip("MinGW-w64 not installed: the plant FMU has no win64 binary")
    tmp = tmp_path_factory.mktemp("plant_win64")
    return describe(build_fmu(tmp / "dist"), tmp / "unzipped")


def _args(fmu, root: str, start: dict, extra=()):
    sets = [a for name, v in start.items() for a in ("--set", f"{fmu.vr[name]}={v!r}")]
    return [root, fmu.ident, fmu.guid, str(N), repr(H), *sets, "--get", ",".join(map(str, fmu.vrs(*OUT))),
            "--trace", *extra]


def test_fmu_ships_win64_dll(plant):
    names = zipfile.ZipFile(plant.path).namelist()
    assert "binaries/win64/DoublePendulum.dll" in names
    assert "binaries/linux64/DoublePendulum.so" in names


@pytest.mark.parametrize("start", [
    {"theta1_0": 1.2, "theta2_0": -0.7, "tau1": 0.3},
    {"theta1_0": 0.8, "omega2_0": 1.5, "b2": 0.05, "d_ext2": -0.2},
], ids=["swing", "damped_with_d_ext"])
def test_win64_plant_under_wine_equals_linux64(plant, wine, tmp_path, start):
    linux = compile_c(C_HOST_DIR / "host.c", tmp_path / "host", "-ldl", "-lpthread")
    win = compile_win64(C_HOST_DIR / "host.c", tmp_path / "host.exe", "-lpthread")
    ref = run_clean([linux, *_args(plant, str(plant.unzipped), start, ["--state-check"])])
    got = wine.run(win, *_args(plant, wine.path(plant.unzipped), start, ["--state-check"]))
    assert ref.returncode == 0, ref.stdout + ref.stderr
    assert got.returncode == 0, got.stdout + got.stderr
    ref_out, got_out = parse_host_output(ref.stdout), parse_host_output(got.stdout)
    assert got_out["done"] and got_out["state_check"] == 1  # the win64 FMU state round trip is exact
    a, b = ref_out["trace"]["inst0"], got_out["trace"]["inst0"]
    assert len(a) == len(b) == N
    worst = max(abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra, rb))
    assert worst <= TOL, f"win64 under Wine differs from linux64 by {worst:.3g} (allowed {TOL})"
    assert any(abs(r[1]) > 0.5 for r in a)  # the pendulum really swings


def test_win64_plant_error_messages_read_as_on_linux64(plant, wine, tmp_path):
    """Refused values (at fmi2SetReal, and a parameter set refused at initialisation): the same status and
    message from the DLL under Wine as from the .so (MinGW's C99 printf, not msvcrt's, whose %g writes 1e+006)."""
    linux = compile_c(C_HOST_DIR / "host.c", tmp_path / "host", "-ldl", "-lpthread")
    win = compile_win64(C_HOST_DIR / "host.c", tmp_path / "host.exe", "-lpthread")
    for bad in ({"m1": -1e300}, {"solver_step": -1.0}, {"omega_max": 0.0}, {"l1": 1e7}):
        (name, value), = bad.items()
        tail = [plant.ident, plant.guid, "1", repr(H), "--set", f"{plant.vr[name]}={value!r}", "--get", "0"]
        a = run_clean([linux, str(plant.unzipped), *tail])
        b = wine.run(win, wine.path(plant.unzipped), *tail)
        logs = [[ln for ln in r.stdout.splitlines() if ln.startswith("LOG")] for r in (a, b)]
        assert logs[0] and logs[0] == logs[1], (bad, logs)
