"""The native controller's FMU state across platforms: a state serialized by the win64 DLL under Wine restores in
the linux64 native FMU and in the pythonfmu FMU, and the other way round.

The controller alone (tests/interop/c_host/host.c, linux64 and win64 builds) is fed the same inputs, raw
float64 rows recorded from a linux64 closed loop (the plant's measurements and the controller's reference), for
1200 samples; its FMU state is serialized after 800 (the attractor's library holds ~770 rows, the predictor and
the evidence blend run), then the restored instances run samples 800..1199.

- Where the arithmetic of the two builds agrees (ref_source = input: no sin per sample; both axes actuated),
  the win64 and linux64 blobs after the same inputs are byte-identical, and the win64 blob restored in linux64
  (native and pythonfmu) continues bit for bit as the uninterrupted linux64 run.
- With the internal reference (the paper's settings), MinGW's sin differs from glibc's in the last bit (first at
  sample 26), so the two runs, and their blobs, differ by rounding: the win64 blob restored in linux64 continues
  within 1e-9 of the uninterrupted linux64 run (the tolerance of test_win64_controller.py; measured: 5e-13 apart
  at the save, 4e-12 after 400 more samples), the
  native and the pythonfmu FMU continue from it bit for bit alike, and a blob re-serialized right after it was
  restored is the same bytes, on linux64 for the win64 blob and under Wine for the linux64 blob.

Skips with the reason without MinGW-w64 or Wine.
"""
from __future__ import annotations

import struct
from pathlib import Path

import pytest

from ._support import C_HOST_DIR, compile_c, describe, parse_host_output, run_clean
from ._win64 import Wine, compile_win64

N, SAVE, H = 1200, 800, 0.01
TOL = 1e-9  # as test_win64_controller_state_and_instances_under_wine
INPUTS = ("theta1", "theta2", "omega1", "omega2", "theta1_ref", "theta2_ref")
OUTPUTS = ("tau1", "tau2", "d_est1", "d_est2", "d_fb1", "d_fb2", "ref1", "ref2")
#: (Real/Integer/Boolean/String settings) of the two cases
AGREED = {"ref_source": "input", "actuated2": True, "dob_cutoff": 20.0}  # two axes: g inside the stable range
PAPER: dict = {}


@pytest.fixture(scope="module")
def fmus(dist, tmp_path_factory):
    from plant_model.build import mingw_cc

    if mingw_cc() is None:
        pytest.skip("MinGW-w64 not installed: the native FMU has no win64 binary")
    tmp = tmp_path_factory.mktemp("win64_state")
    return {name: describe(dist / f, tmp / name) for name, f in
            (("native", "AttractorDOB-native.fmu"), ("python", "AttractorDOB.fmu"), ("plant", "DoublePendulum.fmu"))}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    d = tmp_path_factory.mktemp("state_hosts")
    # MinGW's C99 printf: %.17g prints every double exactly as glibc does
    return (compile_c(C_HOST_DIR / "host.c", d / "host", "-ldl", "-lpthread"),
            compile_win64(C_HOST_DIR / "host.c", d / "host.exe", "-D__USE_MINGW_ANSI_STDIO=1", "-lpthread"))


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    return Wine(tmp_path_factory.mktemp("wine") / "prefix")


@pytest.fixture(scope="module")
def inputs(fmus, tmp_path_factory) -> Path:
    """N rows of the controller's 6 inputs: a linux64 closed loop's measurements and references, as raw <f8."""
    d = tmp_path_factory.mktemp("state_inputs")
    loop = compile_c(C_HOST_DIR / "loop_host.c", d / "loop_host", "-ldl")
    p, c = fmus["plant"], fmus["native"]
    meas = ",".join(str(p.vr[n]) for n in INPUTS[:4])
    r = run_clean([loop, p.unzipped, p.ident, p.guid, c.unzipped, c.ident, c.guid, N, repr(H),
                   "--p2c", f"{meas}={','.join(str(c.vr[n]) for n in INPUTS[:4])}",
                   "--c2p", f"{c.vr['tau1']},{c.vr['tau2']}={p.vr['tau1']},{p.vr['tau2']}",
                   "--get-p", meas, "--get-c", f"{c.vr['ref1']},{c.vr['ref2']}"])
    assert r.returncode == 0, r.stdout[-2000:]
    rows = [[float(x) for x in line.split()[3:]] for line in r.stdout.splitlines() if line.startswith("step ")]
    path = d / "inputs.f8"
    path.write_bytes(b"".join(struct.pack("<6d", *row) for row in [rows[0]] + rows[:-1]))
    return path


def _settings(fmu, settings: dict) -> list[str]:
    out = []
    for name, value in settings.items():
        kind = ("--bool" if isinstance(value, bool) else "--int" if isinstance(value, int) else
                "--set" if isinstance(value, float) else "--str")
        out += [kind, f"{fmu.vr[name]}={int(value) if kind == '--bool' else value}"]
    return out


def _host(run, fmu, path, inputs: str, settings: dict, *extra: str) -> dict:
    """One host run of the native controller: its trace (t, OUTPUTS) by step; ``run`` a callable(argv)."""
    args = [path(fmu.unzipped), fmu.ident, fmu.guid, str(N), repr(H), "--get",
            ",".join(str(fmu.vr[n]) for n in OUTPUTS), "--trace", "--inputs",
            f"{','.join(str(fmu.vr[n]) for n in INPUTS)}={inputs}", *_settings(fmu, settings), *extra]
    r = run(args)
    out = parse_host_output(r.stdout)
    assert r.returncode == 0 and out["done"], r.stdout[-2000:] + r.stderr
    return out


class Runs:
    """The linux64 and win64 host runs of one case, blobs in ``tmp``."""

    def __init__(self, fmus, hosts, wine, inputs, tmp: Path):
        self.fmu, self.hosts, self.wine, self.inputs, self.tmp = fmus["native"], hosts, wine, inputs, tmp

    def linux(self, settings, *extra):
        return _host(lambda a: run_clean([self.hosts[0], *a]), self.fmu, str, str(self.inputs), settings, *extra)

    def win(self, settings, *extra):
        return _host(lambda a: self.wine.run(self.hosts[1], *a), self.fmu, Wine.path, Wine.path(self.inputs),
                     settings, *extra)

    def blob(self, name: str, win: bool = False) -> tuple[str, Path]:
        """(the argument naming file ``name`` for the host, the file)."""
        path = self.tmp / name
        return (Wine.path(path) if win else str(path)), path


def _pythonfmu_continues(fmu, blob: bytes, inputs: Path) -> list[list[float]]:
    """The pythonfmu controller (fmpy, in process) restored from ``blob``, stepped over samples SAVE..N-1."""
    from fmpy.fmi2 import FMU2Slave

    rows = list(struct.iter_unpack("<6d", inputs.read_bytes()))
    s = FMU2Slave(guid=fmu.guid, unzipDirectory=str(fmu.unzipped), modelIdentifier=fmu.ident, instanceName="py")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    st = s.deSerializeFMUstate(blob)
    s.setFMUstate(st)
    s.freeFMUstate(st)
    trace = []
    for k in range(SAVE, N):
        s.setReal([fmu.vr[n] for n in INPUTS], list(rows[k]))
        s.doStep(k * H, H)
        trace.append([(k + 1) * H, *s.getReal([fmu.vr[n] for n in OUTPUTS])])
    s.terminate()
    s.freeInstance()
    return trace


def _worst(a, b) -> float:
    assert len(a) == len(b)
    return max(abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra[1:], rb[1:]))


@pytest.fixture(scope="module")
def runs(fmus, hosts, wine, inputs, tmp_path_factory):
    return Runs(fmus, hosts, wine, inputs, tmp_path_factory.mktemp("blobs"))


def test_where_the_arithmetic_agrees_the_two_images_are_the_same_bytes(runs, fmus, inputs):
    win_arg, win_blob = runs.blob("agreed_win.bin", win=True)
    lin_arg, lin_blob = runs.blob("agreed_linux.bin")
    lin = runs.linux(AGREED, "--save-state", f"{SAVE}={lin_arg}")
    win = runs.win(AGREED, "--save-state", f"{SAVE}={win_arg}")
    assert lin["trace"]["inst0"] == win["trace"]["inst0"]  # bit for bit, all N samples
    assert win_blob.read_bytes() == lin_blob.read_bytes()
    assert max(abs(r[1]) for r in lin["trace"]["inst0"]) > 1.0  # a torque, the loop did something
    # the win64 blob in linux64: native and pythonfmu continue as the uninterrupted linux64 run
    back = runs.linux(AGREED, "--load-state", f"{SAVE}={win_blob}")
    assert back["trace"]["inst0"] == lin["trace"]["inst0"][SAVE:]
    assert _pythonfmu_continues(fmus["python"], win_blob.read_bytes(), inputs) == lin["trace"]["inst0"][SAVE:]


def test_a_win64_state_restores_in_linux64_and_continues_within_the_win64_tolerance(runs, fmus, inputs):
    win_arg, win_blob = runs.blob("paper_win.bin", win=True)
    lin_arg, lin_blob = runs.blob("paper_linux.bin")
    lin = runs.linux(PAPER, "--save-state", f"{SAVE}={lin_arg}")
    win = runs.win(PAPER, "--save-state", f"{SAVE}={win_arg}")
    assert win_blob.read_bytes() != lin_blob.read_bytes()  # the case this test is about: sin differs
    assert 0 < _worst(lin["trace"]["inst0"][:SAVE], win["trace"]["inst0"][:SAVE]) <= TOL
    again_arg, again = runs.blob("paper_again.bin")
    back = runs.linux(PAPER, "--load-state", f"{SAVE}={win_blob}", "--save-state", f"{SAVE}={again_arg}")
    assert again.read_bytes() == win_blob.read_bytes()  # read and written back: the same bytes
    worst = _worst(back["trace"]["inst0"], lin["trace"]["inst0"][SAVE:])
    assert worst <= TOL, f"the win64 state continued in linux64 {worst:.3g} from the uninterrupted linux64 run"
    assert _pythonfmu_continues(fmus["python"], win_blob.read_bytes(), inputs) == back["trace"]["inst0"]


def test_a_linux64_state_restores_under_wine(runs):
    lin_arg, lin_blob = runs.blob("paper_linux2.bin")
    runs.linux(PAPER, "--save-state", f"{SAVE}={lin_arg}")
    again_arg, again = runs.blob("paper_linux_in_win.bin", win=True)
    runs.win(PAPER, "--load-state", f"{SAVE}={Wine.path(lin_blob)}", "--save-state", f"{SAVE}={again_arg}")
    assert again.read_bytes() == lin_blob.read_bytes()
