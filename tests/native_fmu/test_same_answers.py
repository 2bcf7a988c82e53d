"""AttractorDOB-native.fmu against AttractorDOB.fmu: the same interface and the same answers to bad input.

Both FMUs come from the build step (the session's ``dist`` fixture). The native FMU must have the pythonfmu FMU's
variables (names, value references, types, causalities, units, min/max, starts), its own GUID and model
identifier, its sources inside (they compile alone), and give a host the same status and the same error message
for every refused call: the cases below are run on both FMUs through fmpy and compared.
"""
from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy import fmi2
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from dobcore.fmu.variables import VARIABLES

NATIVE, PYTHON = "AttractorDOB-native.fmu", "AttractorDOB.fmu"


def _vars(path):
    md = read_model_description(str(path))
    def start(v):  # as a value: pythonfmu writes a Real 0.0 as "0"
        if v.causality == "output":
            return None
        return float(v.start) if v.type == "Real" else v.start
    return md, [(v.name, v.valueReference, v.type, v.causality, v.variability, v.unit, v.min, v.max, start(v))
                for v in md.modelVariables]


def test_same_variables_other_guid_and_identifier(dist):
    md_n, vars_n = _vars(dist / NATIVE)
    md_p, vars_p = _vars(dist / PYTHON)
    assert vars_n == vars_p
    assert [v[0] for v in vars_n] == [v.name for v in VARIABLES]
    assert md_n.guid != md_p.guid
    assert md_n.coSimulation.modelIdentifier == "AttractorDOB_native" != md_p.coSimulation.modelIdentifier
    assert md_n.coSimulation.canGetAndSetFMUstate and md_n.coSimulation.canSerializeFMUstate


def test_no_python_in_the_binary(dist, tmp_path):
    """The linux64 library needs libc and libm only; no Python symbol anywhere; it exports fmi2* only."""
    so = Path(extract(str(dist / NATIVE), str(tmp_path / "x"))) / "binaries" / "linux64" / "AttractorDOB_native.so"
    needed = subprocess.run(["objdump", "-p", str(so)], capture_output=True, text=True).stdout
    libs = sorted(line.split()[-1] for line in needed.splitlines() if "NEEDED" in line)
    assert all(lib.startswith(("libc.so", "libm.so", "ld-linux")) for lib in libs), libs
    syms = subprocess.run(["nm", "-D", str(so)], capture_output=True, text=True).stdout
    assert "Py" not in syms
    exported = {line.split()[-1] for line in syms.splitlines() if " T " in line}
    assert exported and all(name.startswith("fmi2") for name in exported)


def test_sources_inside_compile_alone(dist, tmp_path):
    """sources/adob_fmu.c compiles by itself into a library the GUID of the modelDescription instantiates."""
    root = Path(extract(str(dist / NATIVE), str(tmp_path / "x")))
    names = zipfile.ZipFile(dist / NATIVE).namelist()
    assert {"sources/adob_fmu.c", "sources/adob_kernel.c", "sources/adob_predictor.c", "sources/adob_image.c",
            "sources/adob_vars.h", "sources/adob_config.h"} <= set(names)
    out = tmp_path / "binaries" / "linux64" / "AttractorDOB_native.so"
    out.parent.mkdir(parents=True)
    subprocess.run(["gcc", "-std=c99", "-O2", "-shared", "-fPIC", "-D_DEFAULT_SOURCE", f"-I{root / 'sources'}",
                    str(root / "sources" / "adob_fmu.c"), "-o", str(out), "-lm"], check=True)
    (tmp_path / "modelDescription.xml").write_bytes((root / "modelDescription.xml").read_bytes())
    s = _slave(tmp_path, "rebuilt")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    s.terminate()
    s.freeInstance()


# ------------------------------------------------------------------------------------------- same errors

def _slave(unzipped, name="c"):
    md = read_model_description(str(Path(unzipped) / "modelDescription.xml"))
    return FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), instanceName=name,
                     modelIdentifier=md.coSimulation.modelIdentifier)


class _Probe:
    """One instance of an FMU with its error messages collected."""

    def __init__(self, unzipped):
        self.messages = []
        self.s = _slave(unzipped)
        self.md = read_model_description(str(Path(unzipped) / "modelDescription.xml"))
        self.vr = {v.name: v for v in self.md.modelVariables}

        def logger(env, name, status, category, message):
            if status >= 3:
                self.messages.append(message.decode())
        cb = fmi2.fmi2CallbackFunctions()
        cb.logger = fmi2.fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        cb.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        self._cb = cb
        self.s.instantiate(callbacks=cb)

    def call(self, method, *args):
        """(status, messages) of one call; 0 when it passed."""
        del self.messages[:]
        try:
            getattr(self.s, method)(*args)
            return 0, []
        except FMICallException as exc:
            return int(exc.status), list(self.messages)

    def set(self, name, value):
        v = self.vr[name]
        return self.call({"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
                          "String": "setString"}[v.type], [v.valueReference], [value])


@pytest.fixture(scope="module")
def unzipped(dist, tmp_path_factory):
    d = tmp_path_factory.mktemp("native_vs_python")
    return {k: extract(str(dist / f), str(d / k)) for k, f in (("native", NATIVE), ("python", PYTHON))}


def _both(unzipped, script):
    out = {}
    for kind in ("native", "python"):
        p = _Probe(unzipped[kind])
        out[kind] = script(p)
        p.s.freeInstance()
    return out


BAD_PARAMETERS = [
    {"Ts": 0.0}, {"Jn1_cos": 1.3}, {"N": 3}, {"tau": 0.085}, {"theiler": 0.013}, {"library_size": 50},
    {"min_library": 10}, {"min_library": 5000},
    {"output_delay": 1, "theiler": 0.0}, {"predictor": "attractor_literal", "N": 60, "library_size": 70},
    {"Ts": 3e-3, "tau": 0.01}, {"q": 2, "tau": 0.0}, {"gate": 1e-3, "N": 1000},
    {"dob_cutoff": 0.0}, {"tau_max1": 0.0}, {"Jn2": 0.0}, {"actuated2": True}, {"actuated2": True, "Ts": 0.02},
]


@pytest.mark.parametrize("values", BAD_PARAMETERS, ids=lambda v: ",".join(f"{k}={v[k]}" for k in v))
def test_same_message_for_invalid_parameters(unzipped, values):
    def script(p):
        p.call("setupExperiment", None, 0.0)
        p.call("enterInitializationMode")
        for k, v in values.items():
            assert p.set(k, v) == (0, []), (k, v)
        return p.call("exitInitializationMode")
    got = _both(unzipped, script)
    assert got["native"] == got["python"]
    status, messages = got["native"]
    assert status == 3 and messages and messages[-1].startswith("invalid parameter: ")


BAD_WORDS = [{"ref_source": "outside"}, {"predictor": "kalman"}, {"expansion": "everywhere"}, {"solver": "qr"},
             {"search": "fast"}, {"shrink_to": "one"}, {"predictor": "Attractor"}]


@pytest.mark.parametrize("values", BAD_WORDS, ids=lambda v: ",".join(f"{k}={v[k]}" for k in v))
def test_same_message_for_a_word_not_allowed_at_the_set(unzipped, values):
    """A String parameter that is none of its words is refused by fmi2SetString (the gate), on both alike."""
    def script(p):
        p.call("setupExperiment", None, 0.0)
        p.call("enterInitializationMode")
        return [p.set(k, v) for k, v in values.items()]
    got = _both(unzipped, script)
    assert got["native"] == got["python"]
    (status, messages), = got["native"]
    assert status == 3 and messages[-1].startswith("fmi2SetString: ") and "is not allowed: one of" in messages[-1]


def test_valid_parameter_sets_are_accepted_by_both(unzipped):
    for values in ({"q": 1, "tau": 0.0, "N": 3, "min_library": 3}, {"Ts": 0.02, "tau": 0.06, "theiler": 0.1},
                   {"predictor": "attractor_literal"}, {"output_delay": 1}, {"ref_source": "input"}):
        def script(p):
            p.call("setupExperiment", None, 0.0)
            p.call("enterInitializationMode")
            for k, v in values.items():
                p.set(k, v)
            return p.call("exitInitializationMode")
        got = _both(unzipped, script)
        assert got["native"] == got["python"] == (0, []), values


CALL_SCRIPTS = {
    "doStep before initialisation": lambda p: [p.call("doStep", 0.0, 0.01)],
    "exit before enter": lambda p: [p.call("exitInitializationMode")],
    "parameter out of the table's range": lambda p: [p.set("Ts", 200.0), p.set("q", 40), p.set("Jn1", float("nan"))],
    "input out of range": lambda p: [p.set("omega1", 1e308), p.set("theta1", float("inf"))],
    "output and local set": lambda p: [p.set("tau1", 1.0), p.set("error_status", 1)],
    "long string": lambda p: [p.set("predictor", "x" * 65)],
    "unknown value reference and wrong type": lambda p: [p.call("setReal", [999], [1.0]), p.call("setReal", [49], [1.0]),
                                                        p.call("getInteger", [0])],
    "lifecycle": lambda p: [p.call("setupExperiment", None, 0.0), p.call("enterInitializationMode"),
                            p.call("exitInitializationMode"), p.set("Ts", 0.02), p.call("doStep", 0.5, 0.01),
                            p.call("doStep", 0.0, -0.01), p.call("doStep", 0.0, 1e5), p.call("doStep", 0.0, 0.01),
                            p.call("terminate"), p.call("terminate"), p.call("doStep", 0.01, 0.01),
                            p.call("reset"), p.call("doStep", 0.0, 0.01)],
    "start time": lambda p: [p.call("setupExperiment", None, float("inf")), p.call("setupExperiment", None, 0.0, 1.0),
                             p.call("setupExperiment", None, 5.0, 1.0)],
}


@pytest.mark.parametrize("name", list(CALL_SCRIPTS))
def test_same_status_and_message_for_refused_calls(unzipped, name):
    got = _both(unzipped, CALL_SCRIPTS[name])
    assert got["native"] == got["python"]
    assert any(status == 3 for status, _ in got["native"])


def test_same_refusals_of_damaged_state_blobs(unzipped):
    """A blob of either FMU, damaged four ways: both refuse with the same message."""
    def script(p):
        p.call("setupExperiment", None, 0.0)
        p.call("enterInitializationMode")
        p.call("exitInitializationMode")
        for k in range(30):
            p.s.doStep(k * 0.01, 0.01)
        blob = bytes(p.s.serializeFMUstate(p.s.getFMUstate()))
        flipped = bytearray(blob)
        flipped[-5] ^= 1
        bad_len = blob[:16] + (len(blob)).to_bytes(8, "little") + blob[24:]
        return [p.call("deSerializeFMUstate", bytes(b)) for b in (blob[:40], bytes(flipped), bad_len, b"x" * 80)]
    got = _both(unzipped, script)
    assert got["native"] == got["python"]
    assert all(status == 3 and msgs for status, msgs in got["native"])


# ------------------------------------------------------------------------------------------- SHA-256

def test_sha256_equals_hashlib(tmp_path):
    """fmu_src/native/adob_sha256.c against hashlib for every length 0..300 and a few large inputs."""
    import ctypes
    import hashlib
    import random

    src = tmp_path / "sha.c"
    src.write_text(f'#include "{Path(__file__).parents[2] / "fmu_src" / "native" / "adob_sha256.c"}"\n'
                   "void sha(const void *d, size_t n, unsigned char *o) { adob_sha256(d, n, o); }\n")
    lib = tmp_path / "libsha.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-shared", "-fPIC", "-Wall", "-Werror", str(src), "-o", str(lib)],
                   check=True)
    sha = ctypes.CDLL(str(lib)).sha
    rng = random.Random(7)
    for n in [*range(301), 4096, 65537, 1_000_003]:
        data = bytes(rng.getrandbits(8) for _ in range(n)) if n < 5000 else rng.randbytes(n)
        out = ctypes.create_string_buffer(32)
        sha(data, ctypes.c_size_t(n), out)
        assert out.raw == hashlib.sha256(data).digest(), n


# ------------------------------------------------------------------------------------------- crafted blobs

def _seal(payload: bytes, header: bytes) -> bytes:
    """A blob with this payload under header's fields, its length and checksum made right."""
    import hashlib
    import struct

    return header[:16] + struct.pack("<Q", len(payload)) + header[24:40] + hashlib.sha256(payload).digest() + payload


def _crafted(blob: bytes) -> dict:
    """Blobs with a valid envelope and checksum whose contents are wrong, each in another way."""
    import struct
    from dataclasses import replace

    from dobcore.fmu import state_format as sf
    from dobcore.fmu.variables import PARAMETERS

    s = sf.decode(blob)
    head, payload = blob[:sf.HEADER_SIZE], blob[sf.HEADER_SIZE:]
    x = list(s.exchange)
    x[0] = 2e6
    y = list(s.exchange)
    y[9] = float("nan")
    off = 16 + 8 * len(s.exchange)
    for v in PARAMETERS:  # the offset of actuated1 in the payload
        if v.name == "actuated1":
            break
        off += {"Real": 8, "Integer": 8, "Boolean": 1}.get(v.type, 0) or 2 + len(str(s.parameters[v.name]).encode())
    phase1 = bytearray(head)
    phase1[10] = 1
    return {
        "input out of range": sf.encode(replace(s, exchange=tuple(x))),
        "non-finite output": sf.encode(replace(s, exchange=tuple(y))),
        "non-finite time": sf.encode(replace(s, time=float("inf"))),
        "parameter out of range": sf.encode(replace(s, parameters={**s.parameters, "q": 40})),
        "string too long": sf.encode(replace(s, parameters={**s.parameters, "predictor": "x" * 70})),
        "invalid parameter set": sf.encode(replace(s, parameters={**s.parameters, "N": 3})),
        "kernel image truncated": sf.encode(replace(s, kernel=s.kernel[:-8])),
        "kernel image of other parameters": sf.encode(replace(s, parameters={**s.parameters, "library_size": 4000})),
        "phase without kernel": _seal(payload, bytes(phase1)),
        "trailing bytes": _seal(payload + b"\0\0", head),
        "boolean byte 2": _seal(payload[:off] + b"\x02" + payload[off + 1:], head),
        "payload cut": _seal(payload[:100], head),
    }


def test_same_refusals_of_crafted_state_blobs(unzipped):
    """Sealed blobs (right length and checksum) with wrong contents: both FMUs refuse each with the same message,
    and accept the untouched blob."""
    def script(p):
        p.call("setupExperiment", None, 0.0)
        p.call("enterInitializationMode")
        p.call("exitInitializationMode")
        for k in range(300):
            p.s.doStep(k * 0.01, 0.01)
        blob = bytes(p.s.serializeFMUstate(p.s.getFMUstate()))
        return {name: p.call("deSerializeFMUstate", b) for name, b in {"valid": blob, **_crafted(blob)}.items()}
    got = _both(unzipped, script)
    assert got["native"] == got["python"]
    for name, (status, msgs) in got["native"].items():
        assert (status == 0) == (name == "valid"), (name, msgs)


# ------------------------------------------------------------------------------------------- random parameter sets

def _random_sets(n: int, seed: int = 16) -> list[dict]:
    """Parameter sets drawn near the validation's edges: sample times with delays that are (or are not) whole
    multiples, q and N around N = q + 1, libraries around N + Theiler + 1, words right and wrong."""
    import random

    from dobcore.fmu.variables import BY_NAME

    rng = random.Random(seed)
    out = []
    for _ in range(n):
        Ts = rng.choice([0.001, 0.003, 0.005, 0.01, 0.02])
        q = rng.randint(1, 5)
        N = rng.randint(2, 24)
        bad = rng.random() < 0.4  # then one of the draws below may be out of bounds
        v = {"Ts": Ts, "q": q, "N": max(N, q + 1) if not bad else N,
             "tau": rng.choice([Ts, 2 * Ts, 8 * Ts] + ([0.0, 0.07, 8.5 * Ts] if bad else [])),
             "theiler": rng.choice([Ts, 10 * Ts] + ([0.0, 0.1, 0.013] if bad else [])),
             "library_size": rng.choice([200, 3000] + ([N + 1, N + 12] if bad else [])),
             "min_library": rng.choice([50, 200] + ([1, N, 3000] if bad else [])),
             "predictor": rng.choice(["none", "estimate", "linear", "attractor", "attractor_literal"]),
             "output_delay": rng.randint(0, 1), "Jn1_cos": rng.choice([0.5] + ([1.25, -1.3] if bad else [])),
             "dob_cutoff": rng.choice([50.0, 100.0, 1000.0]), "gate": rng.choice([0.0, 0.1, 2.0]),
             "expansion": rng.choice(["centroid", "nearest"] + (["neither"] if bad else [])),
             "search": rng.choice(["tracking", "exact"]), "solver": rng.choice(["normal", "lstsq"]),
             "reseed_every": rng.choice([0, 1, 37]), "ref_source": rng.choice(["internal", "input"])}
        if "blend_time" in BY_NAME:
            v["blend_time"] = rng.choice([0.0, 0.5, 1.0, 7.0])
        out.append(v)
    return out


def test_random_parameter_sets_same_verdict_and_outputs(unzipped):
    """60 random parameter sets: both FMUs accept or refuse each with the same message; when accepted, 120
    samples of a synthetic swing give the same outputs bit for bit (the configuration reached the kernel the same
    way: filter design, delays in samples, re-seed interval, prior, gate, blend)."""
    import math

    accepted = 0
    for values in _random_sets(60):
        def script(p):
            p.call("setupExperiment", None, 0.0)
            p.call("enterInitializationMode")
            refused = [r for r in (p.set(k, v) for k, v in values.items()) if r[0]]
            if refused:  # a word not allowed: refused at the set
                return refused, None
            verdict = p.call("exitInitializationMode")
            if verdict[0]:
                return verdict, None
            names = ["theta1", "theta2", "omega1", "omega2", "theta1_ref"]
            outs = []
            Ts = values["Ts"]
            for k in range(120):
                t = k * Ts
                p.s.setReal([p.vr[n].valueReference for n in names],
                            [0.3 * math.sin(4 * t), 0.1 * math.cos(3 * t), 1.2 * math.cos(4 * t), -0.3 * math.sin(3 * t),
                             0.2])
                p.s.doStep(t, Ts)
                outs.append(p.s.getReal([p.vr[n].valueReference for n in ("tau1", "d_est1", "d_fb1", "ref1")]))
            return verdict, outs
        got = _both(unzipped, script)
        assert got["native"] == got["python"], values
        accepted += got["native"][0][0] == 0
    assert 10 <= accepted <= 50, accepted  # both verdicts are exercised


def test_python_repr_in_c(tmp_path):
    """fmu_src/native/adob_pyfmt.c, which words the messages' values, against repr(): py_repr_double for random
    doubles of every magnitude, integers, powers of ten at the notation switches, signed zeros, inf and nan;
    py_repr_str for quotes, escapes and non-ASCII text."""
    import ctypes
    import random
    import struct

    src = tmp_path / "fmt.c"
    src.write_text(f'#include "{Path(__file__).parents[2] / "fmu_src" / "native" / "adob_pyfmt.c"}"\n'
                   "void fmt(double x, char *o, size_t n) { py_repr_double(x, o, n); }\n"
                   "void str(const char *s, char *o, size_t n) { py_repr_str(s, o, n); }\n")
    lib = tmp_path / "libfmt.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-shared", "-fPIC", "-D_DEFAULT_SOURCE", "-Wall", "-Werror", str(src),
                    "-o", str(lib), "-lm"], check=True)
    fmt = ctypes.CDLL(str(lib)).fmt
    fmt.argtypes = [ctypes.c_double, ctypes.c_char_p, ctypes.c_size_t]
    rng = random.Random(3)
    values = [0.0, -0.0, 1.0, -1.5, 1e16, 1e15, 9999999999999998.0, 1e-4, 1e-5, 0.0001234, 123456789012345678.0,
              5e-324, 1.7976931348623157e308, float("inf"), float("-inf"), float("nan"), 0.1, 0.085, 1e6, 2e6, 3e-3]
    values += [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(3000)]
    values += [rng.uniform(-1e3, 1e3) for _ in range(2000)] + [float(rng.randint(-10**9, 10**9)) for _ in range(500)]
    out = ctypes.create_string_buffer(64)
    for x in values:
        fmt(x, out, 64)
        assert out.value.decode() == repr(x), x
    rs = ctypes.CDLL(str(lib)).str
    rs.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t]
    buf = ctypes.create_string_buffer(256)
    for text in ("outside", "it's", 'say "hi"', "both ' and \"", "tab\tnew\nline\\", "\x01\x7f", "Stra\u00dfe"):
        rs(text.encode(), buf, 256)
        assert buf.value.decode() == repr(text), text
