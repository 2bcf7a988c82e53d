"""Cases of tests/controller_fmu/test_gate_hosts.py, one per process: ``python gate_cases.py CASE FMU TMPDIR``.

Hosts that do what FMI 2.0 forbids or leaves open (a logger that calls back into the FMU, frees its instance or
instantiates another one; a second thread on a busy instance), and fmi2LastSuccessfulTime across the life cycle.
Each case prints one JSON line of what it saw; a crash or a hang is the test's failure.
"""
from __future__ import annotations

import json
import sys
import threading
from ctypes import byref, c_char_p, c_double, c_int, c_uint, c_void_p
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hardening_cases import ERROR, OK, Host  # noqa: E402

TS = 0.01


class CallbackHost(Host):
    """Host whose logger records (status, message) and then runs ``on_message(status, message)`` once per
    message while ``armed``."""

    def __init__(self, fmu: Path, tmp: Path):
        self.on_message = None
        self.armed = False
        super().__init__(fmu, tmp)

    def _log(self, env, name, status, category, message):
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append((status, text))
        if self.armed and self.on_message is not None:
            self.armed = False
            self.on_message(status, text)


def _literal_setup(h: Host, c) -> None:
    """Initialisation mode with gate = 0.3 and predictor = attractor_literal: fmi2ExitInitializationMode then
    succeeds with a warning, its first message."""
    assert h.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert h.f["fmi2EnterInitializationMode"](c) == OK
    assert h.set_real(c, gate=0.3) == OK
    vr = (c_uint * 1)(h.vr["predictor"])
    assert h.f["fmi2SetString"](c, vr, 1, (c_char_p * 1)(b"attractor_literal")) == OK


def _get_ts(h: Host, c) -> int:
    out = (c_double * 1)()
    return h.f["fmi2GetReal"](c, h.reals("Ts"), 1, out)


def _exit_calling(h: CallbackHost, on_message) -> dict:
    """fmi2ExitInitializationMode of a new literal-form instance whose first message runs on_message(c, seen)."""
    c = h.instantiate(b"c", logging=1)
    _literal_setup(h, c)
    seen = {}
    h.on_message = lambda st, m: on_message(c, seen)
    h.armed = True
    exit_st = h.f["fmi2ExitInitializationMode"](c)
    return {"exit": exit_st, **seen, "messages": [m for _, m in h.messages], "usable": h.usable(c)}


def case_nested(h: CallbackHost) -> dict:
    """The logger reads a parameter during the warning of fmi2ExitInitializationMode (same thread)."""
    return _exit_calling(h, lambda c, seen: seen.setdefault("nested", _get_ts(h, c)))


def case_thread(h: CallbackHost) -> dict:
    """During that warning, another thread reads a parameter (and is joined before the logger returns)."""
    def on_message(c, seen):
        t = threading.Thread(target=lambda: seen.setdefault("thread", _get_ts(h, c)))
        t.start()
        t.join()

    return _exit_calling(h, on_message)


def case_self_free(h: CallbackHost) -> dict:
    """The logger frees the instance whose call is logging; a new instance then works as a fresh one."""
    c = h.instantiate(b"c", logging=1)
    _literal_setup(h, c)
    h.on_message = lambda st, m: h.f["fmi2FreeInstance"](c)
    h.armed = True
    exit_st = h.f["fmi2ExitInitializationMode"](c)
    d = h.instantiate(b"d")
    return {"exit": exit_st, "usable_after": d is not None and h.usable(d)}


def case_logger_instantiates(h: CallbackHost) -> dict:
    """With logging on, the logger instantiates and frees another instance during fmi2Instantiate and fmi2Reset."""
    made = []

    def other(st, m):
        d = h.instantiate(b"inner", logging=1)
        made.append(d is not None)
        if d is not None:
            h.f["fmi2FreeInstance"](d)

    h.on_message = other
    h.armed = True
    c = h.instantiate(b"c", logging=1)
    h.armed = True
    reset = h.f["fmi2Reset"](c) if c is not None else None
    return {"made": made, "outer": c is not None, "reset": reset, "usable": c is not None and h.usable(c)}


def _last_time(h: Host, c) -> tuple[int, float]:
    out = c_double()
    st = h.f["fmi2GetRealStatus"](c, c_int(2), byref(out))  # fmi2LastSuccessfulTime
    return st, out.value


def case_last_time(h: CallbackHost) -> dict:
    """fmi2LastSuccessfulTime: new instance, start time, after steps, after fmi2Reset, after fmi2SetFMUstate, on a
    new instance after a free (the pythonfmu FMU reuses the freed component)."""
    got = []
    c = h.instantiate(b"c")
    got.append(_last_time(h, c))
    assert h.f["fmi2SetupExperiment"](c, 0, 0.0, 2.0, 0, 0.0) == OK
    got.append(_last_time(h, c))
    assert h.f["fmi2EnterInitializationMode"](c) == OK and h.f["fmi2ExitInitializationMode"](c) == OK
    t = 2.0
    for _ in range(3):
        assert h.f["fmi2DoStep"](c, t, TS, 1) == OK, h.take()
        t += TS
    got.append(_last_time(h, c))
    s = c_void_p()
    assert h.f["fmi2GetFMUstate"](c, byref(s)) == OK
    assert h.f["fmi2Reset"](c) == OK
    got.append(_last_time(h, c))
    assert h.f["fmi2SetFMUstate"](c, s) == OK, h.take()
    got.append(_last_time(h, c))
    h.f["fmi2FreeFMUstate"](c, byref(s))
    h.f["fmi2FreeInstance"](c)
    d = h.instantiate(b"d")
    got.append(_last_time(h, d))
    return {"got": got, "t": t}


CASES = {name[5:]: f for name, f in globals().items() if name.startswith("case_")}

if __name__ == "__main__":
    name, fmu, tmp = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
    print(json.dumps(CASES[name](CallbackHost(fmu, tmp))), flush=True)
