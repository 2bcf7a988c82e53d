"""Cases of tests/controller_fmu/test_hardening.py, one per process: ``python hardening_cases.py CASE FMU TMPDIR``.

Each case drives the controller FMU through fmpy's raw ctypes functions (a status is returned, never raised;
NULL pointers and raw bytes can be passed), records what it saw and prints it as one JSON line.
"""
from __future__ import annotations

import json
import math
import os
import pickle
import sys
import time
import zipfile
from ctypes import byref, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
from fmpy.logging import addLoggerProxy

OK, ERROR, FATAL = 0, 3, 4


class Host:
    """One extracted FMU, its raw functions and a recording logger."""

    def __init__(self, fmu: Path, tmp: Path):
        self.dir = tmp / "fmu"
        if not self.dir.exists():
            with zipfile.ZipFile(fmu) as z:
                z.extractall(self.dir)
        md = read_model_description(str(fmu))
        self.guid, self.ident = md.guid, md.coSimulation.modelIdentifier
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.slave = FMU2Slave(guid=self.guid, unzipDirectory=str(self.dir), modelIdentifier=self.ident)
        self.f = self.slave._functions
        self.messages: list[tuple[int, str]] = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self.cb = cb
        self.uri = self.dir.joinpath("resources").as_uri()

    def _log(self, env, name, status, category, message):
        self.messages.append((status, message.decode("utf-8", "replace") if message else ""))

    def take(self) -> list[str]:
        out = [m for st, m in self.messages if st >= ERROR]
        self.messages.clear()
        return out

    def instantiate(self, name: bytes | None = b"c", guid: bytes | None = None, uri: bytes | None = None,
                    kind: int = 1, logging: int = 0, callbacks=True):
        guid = self.guid.encode() if guid is None else guid
        uri = self.uri.encode() if uri is None else uri
        return self.f["fmi2Instantiate"](name, kind, guid, uri, byref(self.cb) if callbacks else None, 0, logging)

    def reals(self, *names):
        return (c_uint * len(names))(*[self.vr[n] for n in names])

    def set_real(self, c, **values) -> int:
        vr = self.reals(*values)
        return self.f["fmi2SetReal"](c, vr, len(values), (c_double * len(values))(*values.values()))

    def get_real(self, c, *names):
        out = (c_double * len(names))()
        st = self.f["fmi2GetReal"](c, self.reals(*names), len(names), out)
        return st, list(out)

    def init(self, c, **params) -> int:
        st = self.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0)
        st = max(st, self.f["fmi2EnterInitializationMode"](c))
        for k, v in params.items():
            st = max(st, self.set_real(c, **{k: v}))
        return max(st, self.f["fmi2ExitInitializationMode"](c))

    def clean_run(self, c, n: int = 50) -> list[float]:
        """fmi2Reset + a short run; the outputs after each step (the usability check)."""
        assert self.f["fmi2Reset"](c) == OK, self.take()
        assert self.init(c) == OK, self.take()
        rows = []
        for i in range(n):
            assert self.set_real(c, theta1=0.01 * math.sin(i), omega1=0.1 * math.cos(i)) == OK
            assert self.f["fmi2DoStep"](c, i * 0.01, 0.01, 1) == OK, self.take()
            rows += self.get_real(c, "tau1", "d_est1", "d_fb1")[1]
        return rows

    def fresh_reference(self) -> list[float]:
        c = self.instantiate(b"reference")
        try:
            return self.clean_run(c)
        finally:
            self.f["fmi2FreeInstance"](c)

    def usable(self, c) -> bool:
        return self.clean_run(c) == self.fresh_reference()

    def state_blob(self, c) -> bytes:
        s = c_void_p()
        assert self.f["fmi2GetFMUstate"](c, byref(s)) == OK, self.take()
        n = c_size_t()
        assert self.f["fmi2SerializedFMUstateSize"](c, s, byref(n)) == OK
        buf = (c_char * n.value)()
        assert self.f["fmi2SerializeFMUstate"](c, s, buf, n) == OK
        self.f["fmi2FreeFMUstate"](c, byref(s))
        return bytes(buf)

    def deserialize(self, c, blob: bytes) -> int:
        s = c_void_p()
        st = self.f["fmi2DeSerializeFMUstate"](c, blob, len(blob), byref(s))
        if st == OK:
            st = self.f["fmi2SetFMUstate"](c, s)
            self.f["fmi2FreeFMUstate"](c, byref(s))
        return st


def running(h: Host, steps: int = 300):
    c = h.instantiate()
    assert h.init(c) == OK, h.take()
    for i in range(steps):
        h.set_real(c, theta1=0.01 * math.sin(i), omega1=0.1 * math.cos(i))
        assert h.f["fmi2DoStep"](c, i * 0.01, 0.01, 1) == OK, h.take()
    return c


# ---------------------------------------------------------------------------------------------------------------

class _Marker:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def case_pickle_blob(h: Host, tmp: Path) -> dict:
    marker = tmp / "marker"
    c = running(h, 20)
    h.take()
    st = h.deserialize(c, pickle.dumps(_Marker(marker)))
    return {"marker_exists": marker.exists(), "status": st, "messages": h.take(), "usable": h.usable(c)}


def case_bad_kernel_image(h: Host, tmp: Path) -> dict:
    """A valid envelope (checksum recomputed) around kernel images with fields overwritten."""
    sys.path.insert(0, str(h.dir / "resources"))
    from dobcore.fmu import state_format

    c = running(h, 300)
    blob = h.state_blob(c)
    s = state_format.decode(blob)
    img = bytearray(s.kernel)
    cases = refused = with_message = accepted_bad = 0
    for off in range(64, min(len(img), 64 + 8 * 40), 8):  # after the image header: counters, heads, indices
        for value in (-1, 1 << 40):
            bad = bytearray(img)
            bad[off:off + 8] = value.to_bytes(8, "little", signed=True)
            if bytes(bad) == bytes(img):
                continue
            st = h.deserialize(c, state_format.encode(state_format.FmuState(
                s.phase, s.start, s.time, s.exchange, s.parameters, bytes(bad))))
            msgs = h.take()
            cases += 1
            if st == OK:  # accepted (a value within its bounds): it must still run, finite, or refuse
                for i in range(50):
                    rc = h.f["fmi2DoStep"](c, s.time + i * 0.01, 0.01, 1)
                    outs = h.get_real(c, "tau1", "d_est1", "d_fb1")[1]
                    if rc == OK and not all(math.isfinite(v) for v in outs) or rc == FATAL:
                        accepted_bad += 1
                    if rc != OK:
                        break
                h.take()
                h.f["fmi2Reset"](c)
                h.init(c)
                h.deserialize(c, blob)
            else:
                refused += st == ERROR
                with_message += bool(msgs)
    return {"cases": cases, "refused": refused, "with_message": with_message, "accepted_bad": accepted_bad,
            "usable": h.usable(c)}


def case_host_mistakes(h: Host, tmp: Path) -> dict:
    c = running(h, 10)
    h.take()
    one = (c_uint * 1)
    statuses, messages = {}, {}

    def record(name, st):
        statuses[name] = st
        messages[name] = h.take()

    record("unknown_vr_get", h.f["fmi2GetReal"](c, one(999), 1, (c_double * 1)()))
    record("unknown_vr_set", h.f["fmi2SetReal"](c, one(999), 1, (c_double * 1)(1.0)))
    record("wrong_type_set", h.f["fmi2SetInteger"](c, one(h.vr["theta1"]), 1, (c_int * 1)(1)))
    record("wrong_type_get", h.f["fmi2GetBoolean"](c, one(h.vr["tau1"]), 1, (c_int * 1)()))
    record("set_null_state", h.f["fmi2SetFMUstate"](c, None))
    record("malformed_blob", h.deserialize(c, b"ADOBSTAT" + b"\x01\x00" * 40))
    record("random_blob", h.deserialize(c, os.urandom(300)))
    record("null_values", h.f["fmi2GetReal"](c, one(0), 1, None))
    h.f["fmi2Reset"](c)
    h.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0)
    h.f["fmi2EnterInitializationMode"](c)
    h.take()
    bad_utf8 = (c_char_p * 1)(b"attr\xff\xfeactor")
    record("invalid_utf8", h.f["fmi2SetString"](c, one(h.vr["predictor"]), 1, bad_utf8))
    repeated = fatal = 0
    for i in range(5000):
        st = h.f["fmi2GetReal"](c, one(1000 + i % 7), 1, (c_double * 1)())
        repeated += 1
        fatal += st == FATAL
    h.messages.clear()
    return {"statuses": statuses, "messages": messages, "repeated": repeated, "repeated_fatal": fatal,
            "usable": h.usable(c)}


def case_hangs(h: Host, tmp: Path) -> dict:
    c = running(h, 10)
    t = 0.1
    t0 = time.perf_counter()
    out = {"1e308": h.f["fmi2DoStep"](c, t, 1e308, 1),
           "nan": h.f["fmi2DoStep"](c, float("nan"), 0.01, 1),
           "inf": h.f["fmi2DoStep"](c, float("inf"), 0.01, 1)}
    return {"statuses": out, "seconds": time.perf_counter() - t0, "usable": h.usable(c)}


def case_nan_time(h: Host, tmp: Path) -> dict:
    c = h.instantiate()
    setup = h.f["fmi2SetupExperiment"](c, 0, 0.0, float("nan"), 0, 0.0)
    h.f["fmi2Reset"](c)
    assert h.init(c) == OK
    step = h.f["fmi2DoStep"](c, float("nan"), 0.01, 1)
    return {"setup_nan": setup, "dostep_nan_t": step, "usable": h.usable(c)}


def case_overflow(h: Host, tmp: Path) -> dict:
    c = h.instantiate()
    h.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0)
    h.f["fmi2EnterInitializationMode"](c)
    refused = {}
    for name in ("Jn1", "ref_freq1", "ref_amp1"):
        h.take()
        st = h.set_real(c, **{name: 1e308})
        refused[name] = (st, " ".join(h.take()))
    assert h.f["fmi2ExitInitializationMode"](c) == OK
    st = h.set_real(c, omega1=1e308)
    refused["omega1"] = (st, " ".join(h.take()))
    finite = True
    for i in range(20):
        h.f["fmi2DoStep"](c, i * 0.01, 0.01, 1)
        finite &= all(math.isfinite(v) for v in h.get_real(c, "tau1", "d_est1", "d_fb1")[1])
    return {"refused": refused, "outputs_finite": finite, "usable": h.usable(c)}


def case_instantiate(h: Host, tmp: Path) -> dict:
    def attempt(**kw):
        h.take()
        c = h.instantiate(**kw)
        if c:
            h.f["fmi2FreeInstance"](c)
        return {"null": not c, "messages": h.take()}

    missing = (tmp / "no such folder" / "resources").as_uri().encode()
    return {"missing_resources": attempt(uri=missing), "null_name": attempt(name=None),
            "empty_name": attempt(name=b""), "wrong_guid": attempt(guid=b"{00000000-0000-0000-0000-000000000000}"),
            "model_exchange": attempt(kind=0), "null_callbacks": attempt(callbacks=False)}


def _rss_kib() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def case_leak(h: Host, tmp: Path) -> dict:
    for _ in range(50):  # warm-up: imports, first allocations
        h.f["fmi2FreeInstance"](h.instantiate())
    before = _rss_kib()
    for _ in range(2000):
        c = h.instantiate()
        h.f["fmi2FreeInstance"](c)
    return {"growth_kib": _rss_kib() - before}


def case_state_machine(h: Host, tmp: Path) -> dict:
    statuses, messages = {}, {}

    def record(name, st):
        statuses[name] = st
        messages[name] = h.take()

    c = h.instantiate(logging=0)
    h.take()
    record("exit_before_enter", h.f["fmi2ExitInitializationMode"](c))
    record("dostep_before_init", h.f["fmi2DoStep"](c, 0.0, 0.01, 1))
    assert h.init(c) == OK
    record("set_output", h.set_real(c, tau1=1.0))
    record("setup_after_init", h.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0))
    assert h.f["fmi2Terminate"](c) == OK
    record("dostep_after_terminate", h.f["fmi2DoStep"](c, 0.0, 0.01, 1))
    record("set_input_after_terminate", h.set_real(c, theta1=0.1))
    logged = bool(messages["dostep_after_terminate"])
    return {"statuses": statuses, "messages": messages, "error_logged_with_logging_off": logged,
            "usable": h.usable(c)}


def main(argv: list[str]) -> int:
    name, fmu, tmp = argv[1], Path(argv[2]), Path(argv[3])
    h = Host(fmu, tmp)
    result = globals()["case_" + name](h, tmp)
    print(json.dumps(result))
    sys.stdout.flush()
    os._exit(0)  # skip interpreter teardown with FMU instances alive


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
