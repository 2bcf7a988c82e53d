"""The plant's own fuzz surfaces, one ``sequence`` op among the others (weight in fuzz_cases.choose_op, plant only):
FMU-state handles that are not the instance's own (another instance's of either interface, a host object, a freed
one), the Model Exchange interface (a second instance of type fmi2ModelExchange driven through random ME calls
with random states and inputs), and teardown orders (instances freed with states held, states freed out of
order or after their instance's reset). Besides the Recorder's rules, a foreign or freed handle that is
accepted, a host object that the FMU writes into, fmi2OK derivatives that are not finite, and an ME instance
that accepts fmi2DoStep are failures. :func:`reseal` makes mutated DPENDv2 blobs reach the payload checks."""
from __future__ import annotations

import math
import struct
from ctypes import POINTER, addressof, byref, c_char, c_double, c_int, c_size_t, c_void_p

from fuzz_host import FMI2_CS, FMI2_ME, OK, WARNING

N_STATES = 4
#: the ME functions fmpy's FMU2Slave does not declare: name -> argument types after the instance
ME_SIGNATURES = {
    "fmi2EnterEventMode": [], "fmi2EnterContinuousTimeMode": [], "fmi2SetTime": [c_double],
    "fmi2NewDiscreteStates": [c_void_p],
    "fmi2SetContinuousStates": [POINTER(c_double), c_size_t], "fmi2GetContinuousStates": [POINTER(c_double), c_size_t],
    "fmi2GetDerivatives": [POINTER(c_double), c_size_t], "fmi2GetEventIndicators": [POINTER(c_double), c_size_t],
    "fmi2GetNominalsOfContinuousStates": [POINTER(c_double), c_size_t],
    "fmi2CompletedIntegratorStep": [c_int, POINTER(c_int), POINTER(c_int)],
}
PLANT_MAGIC = b"DPENDv2\0"


def reseal(blob: bytes) -> bytes | None:
    """A DPENDv2 blob with its FNV-1a checksum (the last 8 bytes, of everything before them) recomputed; None
    when ``blob`` is not one."""
    if not blob.startswith(PLANT_MAGIC) or len(blob) < 24:
        return None
    h = 0xcbf29ce484222325
    for b in blob[:-8]:
        h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return blob[:-8] + struct.pack("<Q", h)


def _declare_me(host) -> None:
    if "fmi2GetDerivatives" in host.F:
        return
    for name, args in ME_SIGNATURES.items():
        f = getattr(host.slave.dll, name)
        f.argtypes, f.restype = [c_void_p, *args], c_int
        host.F[name] = f


def _refused(c, status, what: str) -> None:
    c.check(status)
    if status in (OK, WARNING):
        c.host.recorder.fail("foreign_state_accepted", detail=f"{what} returned {status}")


def _use(c, handle: c_void_p, what: str) -> None:
    """Every state call of the case's instance with a handle it must refuse."""
    i = c.inst
    op = c.pick(("set", "get", "free", "size", "serialize", "deserialize_into"))
    if op == "set":
        _refused(c, i.set_state(handle), f"fmi2SetFMUstate({what})")
    elif op == "get":
        _refused(c, i.call("fmi2GetFMUstate", byref(c_void_p(handle.value)), text=what), f"fmi2GetFMUstate({what})")
    elif op == "free":
        _refused(c, i.call("fmi2FreeFMUstate", byref(c_void_p(handle.value)), text=what), f"fmi2FreeFMUstate({what})")
    elif op == "size":
        _refused(c, i.call("fmi2SerializedFMUstateSize", handle, byref(c_size_t()), text=what),
                 f"fmi2SerializedFMUstateSize({what})")
    elif op == "serialize":
        buf = (c_char * 4096)()
        _refused(c, i.call("fmi2SerializeFMUstate", handle, buf, 4096, text=what), f"fmi2SerializeFMUstate({what})")
    elif c.s.real_blobs:
        blob = c.s.real_blobs["stepped"][0]
        buf = (c_char * len(blob)).from_buffer_copy(blob)
        _refused(c, i.call("fmi2DeSerializeFMUstate", buf, len(blob), byref(c_void_p(handle.value)), text=what),
                 f"fmi2DeSerializeFMUstate(into {what})")


def _other_instance(c, fmu_type: int, init_p: float = 0.0):
    """A second instance of the FMU, initialised with probability init_p."""
    other = c.host.instantiate(name=b"other", fmu_type=fmu_type, logging_on=int(c.chance(0.5)))
    if other is None:
        c.host.recorder.fail("not_usable", detail=f"fmi2Instantiate(type {fmu_type}) of a second instance refused")
    elif c.chance(init_p):
        other.setup(0.0), other.enter(), other.exit()
    return other


def _foreign_instance(c) -> None:
    other = _other_instance(c, c.pick((FMI2_CS, FMI2_ME)), 0.6)
    if other is None:
        return
    r, st = other.get_state()
    if r in (OK, WARNING):
        for _ in range(int(c.rng.integers(1, 4))):
            _use(c, st, "another instance's state")
        if c.chance(0.5):
            other.free_states()
    other.free()  # teardown: with or without its states freed first


def _host_object(c) -> None:
    n = int(c.pick((8, 16, 24, 256, 4096)))
    raw = bytes(c.rng.integers(0, 256, n).astype("uint8"))
    obj = (c_char * n).from_buffer_copy(raw)
    _use(c, c_void_p(addressof(obj)), f"a host object of {n} bytes")
    if bytes(obj) != raw:
        c.host.recorder.fail("foreign_state_written", detail=f"the FMU wrote into a host object of {n} bytes")


def _freed(c) -> None:
    r, st = c.inst.get_state()
    if r not in (OK, WARNING) or c.stopped:
        return
    stale = c_void_p(st.value)
    if not c.check(c.inst.free_state(st)):
        return
    for _ in range(int(c.rng.integers(1, 3))):
        _use(c, stale, "a freed state")


def _teardown(c) -> None:
    other = _other_instance(c, c.pick((FMI2_CS, FMI2_ME)), 0.5)
    if other is None:
        return
    for _ in range(int(c.rng.integers(1, 5))):
        other.get_state()
    order = c.pick(("reverse", "reset_first", "none"))
    if order == "reset_first":
        other.reset()
    if order != "none":
        for st in reversed(list(other.states)):
            other.free_state(st)
    other.free()


def _me(c) -> None:
    """An ME instance through random ME calls; fmi2OK derivatives must be finite, fmi2DoStep refused."""
    _declare_me(c.host)
    me = _other_instance(c, FMI2_ME)
    if me is None:
        return
    me.setup(float(c.pick((0.0, 0.0, 1e7, 1e15, -1.0))))
    me.enter()
    for _ in range(int(c.rng.integers(0, 4))):
        v = c.pick(c.info.of(type="Real"))
        me.set_values("Real", [v.vr], [c.random_value("Real", v)])
    for _ in range(int(c.rng.integers(3, 15))):
        op = c.pick(("exit", "cont", "event", "time", "states", "deriv", "deriv", "step", "completed", "nominals",
                     "new_discrete", "set_real", "state_to_cs"))
        if op == "exit":
            me.exit()
        elif op == "cont":
            me.call("fmi2EnterContinuousTimeMode")
        elif op == "event":
            me.call("fmi2EnterEventMode")
        elif op == "new_discrete":
            me.call("fmi2NewDiscreteStates", (c_char * 64)())
        elif op == "time":
            me.call("fmi2SetTime", float(c.pick((0.1, 1.0, 1e7, 1e13, float("nan")))))
        elif op == "states":
            x = [c.random_value("Real") if c.chance(0.3) else float(c.rng.normal(0, 3)) for _ in range(N_STATES)]
            me.call("fmi2SetContinuousStates", (c_double * N_STATES)(*x), int(c.pick((4, 4, 4, 3, 0))),
                    text=f"x={x}")
        elif op == "deriv":
            dx = (c_double * N_STATES)()
            if me.call("fmi2GetDerivatives", dx, N_STATES) in (OK, WARNING) and not all(map(math.isfinite, dx)):
                c.host.recorder.fail("nonfinite_derivative", detail=f"fmi2GetDerivatives fmi2OK with {list(dx)}")
        elif op == "step":
            st = me.do_step(0.0, 0.01)
            if st in (OK, WARNING):
                c.host.recorder.fail("me_do_step_accepted", detail="an ME instance accepted fmi2DoStep")
        elif op == "completed":
            me.call("fmi2CompletedIntegratorStep", 1, byref(c_int()), byref(c_int()))
        elif op == "nominals":
            me.call("fmi2GetNominalsOfContinuousStates", (c_double * N_STATES)(), N_STATES)
        elif op == "set_real":
            v = c.pick(c.info.of(causality="input"))
            me.set_values("Real", [v.vr], [c.random_value("Real", v)])
        else:
            r, st = me.get_state()
            if r in (OK, WARNING):
                _use(c, st, "an ME instance's state")
    me.free()


def op_plant(c) -> None:
    c.pick((_foreign_instance, _host_object, _freed, _teardown, _me, _me))(c)
