"""The fuzz cases: three kinds, each a deterministic function of (seed, FMU, kind, case number).

``sequence``  random fmi2 call sequences: the fmi2 functions in random order with random but type-correct
              arguments (life cycle out of order, doStep with NaN/inf/-1/0/1e308 steps and times that are not
              the current time, get/set of random value references including unknown ones, setters of the
              wrong type, setting outputs, terminate then doStep, reset, FMU states incl. NULL, debug logging
              with unknown categories, status queries, derivatives, extra instantiations with wrong
              arguments, freeing the instance mid-case).
``state``     serialized FMU states: a real one (fmi2GetFMUstate + fmi2SerializeFMUstate after a few steps),
              truncated, extended, bit-flipped, bytes overwritten, length fields changed, random bytes, empty,
              NULL, the other FMU's state, JSON, and crafted Python pickles whose unpickling would create a
              marker file (os.system, open, eval, exec; bare and nested as the controller's own state layout).
``extreme``   extreme values: inputs and parameters +-1e308, NaN, inf, denormals, huge parameters, negative
              sample times, empty / very long / invalid UTF-8 / printf-directive / NULL strings, huge and
              negative integers (q, N, library_size, ...), extreme start times and steps.

A case gets an instance that is reset (or fresh) and must leave the FMU so that the driver's usability check
(fmi2Reset + a clean run equal bit for bit to a fresh instance's) passes. Every call is checked by
:class:`fuzz_host.Recorder`; :func:`after_step` checks that the outputs after an fmi2OK doStep are finite.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import pickle
import struct
from ctypes import byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
import dataclasses
from dataclasses import dataclass, field

import numpy as np

import fuzz_plant
from fuzz_host import DISCARD, ERROR, FATAL, FMI2_CS, FMI2_ME, NOT_CALLED, OK, WARNING, Instance

KINDS = ("sequence", "state", "extreme")
NAN, INF = float("nan"), float("inf")

EXTREME_REALS = (NAN, -NAN, INF, -INF, 1e308, -1e308, 1.7976931348623157e308, -1.7976931348623157e308, 5e-324,
                 -5e-324, 2.2250738585072014e-308, 1e-310, -1e-310, 0.0, -0.0, 1e154, -1e154, 1e-300, -1.0, 1e30)
EXTREME_INTS = (0, -1, 1, 2, 2 ** 31 - 1, -2 ** 31, 10 ** 9, -10 ** 9, 10 ** 6, 10 ** 7, 65536, 3, 4, 17, 1000)
EXTREME_BOOLS = (0, 1, 2, -1, 255, 2 ** 31 - 1, -2 ** 31)
LONG_STRING = b"attractor" * 20000  # 180 kB
EXTREME_STRINGS = (b"", b" ", LONG_STRING, b"x" * 1_000_000, b"\xff\xfe\xfd", b"\xc3\x28", b"\xed\xa0\x80",
                   b"\xf4\x90\x80\x80", b"attractor\xff", b"%s%s%s%s%s%s%s%s", b"%d %x %p %f %99999999d",
                   b"attractor ", b" attractor", b"ATTRACTOR", b"attractor\nlinear", b"\x1b[2J", b"None",
                   b"internal\t", b"0", b"-1", b"nan", b"true", None)
EXTREME_STEPS = (NAN, INF, -INF, -1.0, 0.0, -0.0, 1e308, 1.7976931348623157e308, 5e-324, 1e-300, 1e-12, 1e-9,
                 -1e-9, 10.0, 100.0)
EXTREME_TIMES = (NAN, INF, -INF, 1e308, -1e308, 1e15, -1e15, 5e-324, -0.0, -1.0, 1e9)


# ---------------------------------------------------------------------------------------------------------------
# what the suite knows of each FMU beyond its modelDescription
# ---------------------------------------------------------------------------------------------------------------

@dataclass
class Profile:
    key: str                      # "plant" | "controller" | "native"
    clean_inputs: dict            # fixed inputs of the clean run
    valid_strings: dict = field(default_factory=dict)   # String parameter -> the values it allows
    huge_params: tuple = ()       # parameters where 1e308 is the interesting extreme
    int_params: tuple = ()


PROFILES = {
    "plant": Profile("plant", {"tau1": 0.5, "tau2": -0.2},
                     huge_params=("m1", "m2", "l1", "l2", "I1", "I2", "Jm1", "Jm2", "b1", "b2", "fc1", "fc2", "g",
                                  "coulomb_width", "omega_max", "solver_step", "theta1_0", "omega1_0")),
    "controller": Profile(
        "controller",
        {"theta1": 0.1, "theta2": -0.05, "omega1": 0.2, "omega2": -0.1, "theta1_ref": 0.0, "theta2_ref": 0.0},
        valid_strings={"ref_source": (b"internal", b"input"),
                       "predictor": (b"none", b"estimate", b"linear", b"attractor", b"attractor_literal"),
                       "expansion": (b"centroid", b"nearest"), "shrink_to": (b"persistence", b"zero"),
                       "search": (b"tracking", b"exact"), "solver": (b"normal", b"lstsq"),
                       "backend": (b"compiled", b"python")},
        huge_params=("Jn1", "Jn1_cos", "Jn2", "Jn2_cos", "ref_amp1", "ref_freq1", "ref_amp2", "ref_freq2", "kp1",
                     "kd1", "kp2", "kd2", "tau_max1", "tau_max2", "dob_cutoff", "ref_ramp", "Ts", "tau", "theiler",
                     "ridge", "gate"),
        int_params=("q", "N", "library_size", "min_library", "reseed_every")),
}
# the Python-free controller: the same variables, values and cases
PROFILES["native"] = dataclasses.replace(PROFILES["controller"], key="native")

CLEAN_STEPS, CLEAN_H = 50, 0.01


# ---------------------------------------------------------------------------------------------------------------
# the case context: the instance in use, its modelled time and phase, the helpers every kind uses
# ---------------------------------------------------------------------------------------------------------------

class Case:
    def __init__(self, session, inst: Instance, rng: np.random.Generator, number: int):
        self.s = session
        self.host = session.host
        self.info = session.host.info
        self.profile: Profile = session.profile
        self.inst = inst
        self.rng = rng
        self.number = number
        self.t = 0.0
        self.phase = "instantiated"  # instantiated | init | step | terminated | error
        self.variant = ""
        self.stopped = False  # an fmi2Fatal: the case makes no further call on the instance

    # -- random choices ------------------------------------------------------------------------------------------
    def pick(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def unknown_vr(self) -> int:
        n = self.info.max_vr
        return int(self.pick((n + 1, n + 2, 255, 256, 1000, 2 ** 31 - 1, 2 ** 31, 2 ** 32 - 1,
                              int(self.rng.integers(n + 1, 2 ** 32)))))

    def random_vr(self, type_: str) -> int:
        r = self.rng.random()
        same = self.info.of(type=type_)
        if r < 0.55 and same:
            return self.pick(same).vr
        if r < 0.7:
            return self.pick(self.info.variables).vr  # any type: often the wrong one
        if r < 0.8:
            outs = self.info.of(causality="output")
            return self.pick(outs).vr
        return self.unknown_vr()

    def random_value(self, type_: str, var=None):
        rng = self.rng
        if type_ == "Real":
            r = rng.random()
            start = var.start if (var is not None and isinstance(var.start, float)) else 0.0
            if r < 0.3:
                return float(start)
            if r < 0.5:
                return float(start * rng.uniform(0.5, 2.0) + rng.normal(0, 0.1))
            if r < 0.65:
                return float(rng.normal(0, 10))
            if r < 0.8:
                return float(np.sign(rng.normal()) * 10.0 ** rng.uniform(-320, 308))
            return float(self.pick(EXTREME_REALS))
        if type_ == "Integer":
            if var is not None and isinstance(var.start, int) and self.chance(0.4):
                return int(var.start + rng.integers(-2, 3))
            if self.chance(0.3):
                return int(rng.integers(-2 ** 31, 2 ** 31))
            return int(self.pick(EXTREME_INTS))
        if type_ == "Boolean":
            return int(self.pick((0, 1, 0, 1) + EXTREME_BOOLS))
        # String
        valid = self.profile.valid_strings.get(var.name) if var is not None else None
        if valid and self.chance(0.5):
            return self.pick(valid)
        if self.chance(0.2):
            n = int(rng.integers(0, 40))
            return bytes(rng.integers(32, 127, n).astype(np.uint8))
        return self.pick(EXTREME_STRINGS)

    def value_for(self, vr: int, type_: str):
        var = next((v for v in self.info.variables if v.vr == vr), None)
        return self.random_value(type_, var if (var is not None and var.type == type_) else None)

    # -- bookkeeping of results ----------------------------------------------------------------------------------
    def check(self, status) -> bool:
        """True when the call was accepted; an fmi2Fatal stops the case (no further call on the instance)."""
        if status in (FATAL, NOT_CALLED) or (self.inst is not None and self.inst.abandoned):
            self.stopped = True
        return status in (OK, WARNING)

    def after_step(self, status, t, h) -> None:
        """After doStep: advance the modelled time; after an fmi2OK step, every Real output must be finite."""
        if status in (FATAL, NOT_CALLED):
            self.stopped = True
            return
        if status in (OK, WARNING):
            self.t = t + h
            self.phase = "step"
            outs = self.s.real_outputs
            r, vals = self.inst.get_values("Real", outs)
            if r in (FATAL, NOT_CALLED):
                self.stopped = True
                return
            if r not in (OK, WARNING):
                self.host.recorder.fail("nonfinite_output", call="fmi2GetReal", detail=f"outputs not readable "
                                        f"after an fmi2OK doStep(t={t!r}, h={h!r}): status {r}")
                return
            bad = {self.s.names[vr]: vals[i] for i, vr in enumerate(outs) if not math.isfinite(vals[i])}
            if bad:
                self.host.recorder.fail("nonfinite_output", call="fmi2DoStep", args=f"t={t!r}, h={h!r}",
                                        detail=f"fmi2OK, then {_fmt(bad)}")
        elif status in (DISCARD, ERROR):
            self.phase = "error" if self.phase == "step" else self.phase

    # -- common macros (each made of ordinary, checked calls) ----------------------------------------------------
    def proper_init(self, params: dict | None = None, start: float = 0.0) -> bool:
        i = self.inst
        if not self.check(i.setup(start)) or self.stopped:
            return False
        if not self.check(i.enter()) or self.stopped:
            return False
        self.phase = "init"
        for name, value in (params or {}).items():
            v = self.info.by_name[name]
            self.check(i.set_values(v.type, [v.vr], [value]))
            if self.stopped:
                return False
        ok = self.check(i.exit())
        if ok:
            self.phase, self.t = "step", start
        return ok

    def steps(self, n: int, inputs: dict | None = None, h: float = CLEAN_H) -> int:
        """n doSteps of h at the modelled time with normal inputs; returns how many were accepted."""
        done = 0
        for _ in range(n):
            if self.stopped:
                break
            if inputs:
                self.set_inputs(inputs)
            t = self.t
            st = self.inst.do_step(t, h, 0)
            self.after_step(st, t, h)
            if st not in (OK, WARNING):
                break
            done += 1
        return done

    def set_inputs(self, inputs: dict) -> None:
        vrs = [self.info.by_name[k].vr for k in inputs]
        self.check(self.inst.set_values("Real", vrs, list(inputs.values())))

    def wiggle_inputs(self) -> dict:
        base = self.profile.clean_inputs
        return {k: v + float(self.rng.normal(0, 0.05)) for k, v in base.items()}


def _fmt(d: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in list(d.items())[:6])


# ---------------------------------------------------------------------------------------------------------------
# kind a: random call sequences
# ---------------------------------------------------------------------------------------------------------------

def case_sequence(c: Case) -> None:
    rng = c.rng
    if c.chance(0.5):
        c.variant = "from_initialised"
        c.proper_init(random_valid_params(c, 2))
    else:
        c.variant = "from_instantiated"
    n_ops = int(rng.integers(3, 30))
    for _ in range(n_ops):
        if c.stopped or (c.inst is not None and c.inst.abandoned):
            return
        if c.inst is None or not c.inst.alive:
            # the case freed its instance: continue on a new one
            inst = c.host.instantiate(logging_on=int(c.chance(0.5)))
            if inst is None:
                c.host.recorder.fail("not_usable", detail="fmi2Instantiate with correct arguments returned NULL "
                                     "after the previous instance was freed")
                c.stopped = True
                c.inst = None
                return
            c.inst, c.t, c.phase = inst, 0.0, "instantiated"
        op = choose_op(c)
        op(c)


def choose_op(c: Case):
    ph = c.phase
    weights = dict(SEQ_OPS_BASE)
    if ph == "instantiated":
        weights.update(setup=8, enter=5, set=6, init_macro=4)
    elif ph == "init":
        weights.update(set=10, exit=6, get=4)
    elif ph == "step":
        weights.update(step=14, set=6, get=5, terminate=2, state=4)
    elif ph in ("terminated", "error"):
        weights.update(reset=4, step=4, state=3)
    if c.profile.key == "plant":
        weights["plant"] = 2  # foreign and freed handles, Model Exchange, teardown orders (fuzz_plant.py)
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=float)
    name = names[int(c.rng.choice(len(names), p=p / p.sum()))]
    return SEQ_OPS[name]


def op_setup(c: Case):
    start = c.pick((0.0,) * 6 + (float(c.rng.uniform(-10, 10)),) + EXTREME_TIMES)
    stop_def = int(c.chance(0.4))
    stop = c.pick((start + 10.0, start, start - 1.0, NAN, INF, -INF)) if stop_def else 0.0
    tol_def = int(c.chance(0.3))
    tol = c.pick((1e-6, 0.0, -1.0, NAN, INF)) if tol_def else 0.0
    st = c.inst.setup(start, tol_def, tol, stop_def, stop)
    if c.check(st) and math.isfinite(start):
        c.t = start


def op_enter(c: Case):
    if c.check(c.inst.enter()):
        c.phase = "init"


def op_exit(c: Case):
    if c.check(c.inst.exit()):
        c.phase = "step"


def op_init_macro(c: Case):
    c.proper_init(random_valid_params(c, 3))


def op_step(c: Case):
    r = c.rng.random()
    t = c.t if r < 0.7 else c.pick((c.t + 0.01, c.t - 0.01, c.t + 1e-12, 0.0, -1.0, NAN, INF, -INF, 1e308,
                                    float(c.rng.uniform(-1, 1))))
    h = CLEAN_H if c.chance(0.45) else (float(c.rng.uniform(1e-4, 0.1)) if c.chance(0.4) else c.pick(EXTREME_STEPS))
    if c.chance(0.5):
        c.set_inputs(c.wiggle_inputs())
        if c.stopped:
            return
    st = c.inst.do_step(t, h, int(c.pick((0, 1, 2))))
    c.after_step(st, t, h)


def op_set(c: Case):
    type_ = c.pick(("Real", "Real", "Real", "Integer", "Boolean", "String"))
    n = int(c.pick((1, 1, 1, 2, 3, 0)))
    vrs = [c.random_vr(type_) for _ in range(n)]
    values = [c.value_for(vr, type_) for vr in vrs]
    if n == 0 and c.chance(0.5):
        c.check(c.inst.set_values(type_, [], [], null_vr=True, null_values=True))
    elif n > 0 and c.chance(0.03):  # NULL arrays for n > 0 values: a host mistake to refuse, not to crash on
        c.check(c.inst.set_values(type_, vrs, values, null_vr=c.chance(0.5), null_values=True))
    else:
        c.check(c.inst.set_values(type_, vrs, values))


def op_get(c: Case):
    type_ = c.pick(("Real", "Real", "Integer", "Boolean", "String"))
    n = int(c.pick((1, 1, 2, 4, 0)))
    vrs = [c.random_vr(type_) for _ in range(n)]
    if n == 0 and c.chance(0.5):
        c.check(c.inst.get_values(type_, [], null_vr=True)[0])
    else:
        c.check(c.inst.get_values(type_, vrs)[0])


def op_terminate(c: Case):
    if c.check(c.inst.terminate()):
        c.phase = "terminated"
    if not c.stopped and c.chance(0.6):  # terminate, then doStep
        st = c.inst.do_step(c.t, CLEAN_H, 0)
        c.after_step(st, c.t, CLEAN_H)


def op_reset(c: Case):
    if c.check(c.inst.reset()):
        c.phase, c.t = "instantiated", 0.0


def op_state(c: Case):
    i = c.inst
    r = c.rng.random()
    if r < 0.3:
        reuse = c.pick(i.states) if (i.states and c.chance(0.3)) else None
        c.check(i.get_state(reuse)[0])
    elif r < 0.55:
        st = c.pick(i.states) if (i.states and c.chance(0.75)) else None
        if c.check(i.set_state(st)) and st is not None:
            c.phase = "unknown"  # the state's own phase and time are not modelled; doSteps explore
    elif r < 0.7:
        if i.states and c.chance(0.7):
            c.check(i.free_state(c.pick(i.states)))
        else:
            c.check(i.free_state(c_void_p()))  # *FMUstate == NULL: ignored, per FMI
    elif r < 0.8:
        c.check(i.call("fmi2SerializedFMUstateSize", None, byref(c_size_t()), text="NULL state"))
    else:
        # a real round trip: get, serialize (sometimes into a too-small buffer), deserialize, set
        st_r, st = i.get_state()
        if not c.check(st_r) or c.stopped:
            return
        delta = int(c.pick((0, 0, 0, -1, -8, 16)))
        r2, blob = i.serialize(st, delta)
        if c.stopped or blob is None:
            return
        r3, st2 = i.deserialize(blob)
        if c.check(r3) and not c.stopped and c.chance(0.5):
            c.check(i.set_state(st2))


def op_debug_logging(c: Case):
    cats = list(c.info.log_categories)
    choice = c.rng.random()
    if choice < 0.4:
        chosen = [x.encode() for x in cats if c.chance(0.5)]
    elif choice < 0.7:
        chosen = [c.pick((b"logEverything", b"", b"\xff", b"logAll", b"logStatusError"))]
    else:
        chosen = []
    arr = (c_char_p * max(len(chosen), 1))(*chosen) if chosen else None
    c.check(c.inst.call("fmi2SetDebugLogging", int(c.pick((0, 1, 2))), len(chosen), arr,
                        text=f"categories={chosen}"))


def op_status(c: Case):
    fn, ct = c.pick((("fmi2GetStatus", c_int), ("fmi2GetRealStatus", c_double), ("fmi2GetIntegerStatus", c_int),
                     ("fmi2GetBooleanStatus", c_int), ("fmi2GetStringStatus", c_char_p)))
    kind = int(c.pick((0, 1, 2, 3, 4, -1, 99)))
    out = ct()
    c.check(c.inst.call(fn, kind, byref(out), text=f"kind={kind}"))


def op_cancel(c: Case):
    c.check(c.inst.call("fmi2CancelStep"))


def op_derivatives(c: Case):
    i = c.inst
    vr_out, vr_in = c.random_vr("Real"), c.random_vr("Real")
    r = c.rng.random()
    if r < 0.34:
        c.check(i.call("fmi2GetDirectionalDerivative", (c_uint * 1)(vr_out), 1, (c_uint * 1)(vr_in), 1,
                       (c_double * 1)(1.0), (c_double * 1)(), text=f"unknown={vr_out}, known={vr_in}"))
    elif r < 0.67:
        c.check(i.call("fmi2SetRealInputDerivatives", (c_uint * 1)(vr_in), 1, (c_int * 1)(int(c.pick((1, 0, 2, -1)))),
                       (c_double * 1)(c.random_value("Real")), text=f"vr={vr_in}"))
    else:
        c.check(i.call("fmi2GetRealOutputDerivatives", (c_uint * 1)(vr_out), 1, (c_int * 1)(int(c.pick((1, 0, 2)))),
                       (c_double * 1)(), text=f"vr={vr_out}"))


def op_free_instance(c: Case):
    c.inst.free()  # the case continues on a new instance (case_sequence instantiates one)


def op_extra_instance(c: Case):
    """A second instantiation with wrong (or right) arguments; if it gives an instance, it is freed again."""
    h = c.host
    variant = c.pick(("wrong_guid", "empty_name", "null_name", "me_type", "bad_type", "null_resource",
                      "bad_resource", "empty_guid", "null_guid", "valid"))
    kw = dict(name=b"fuzz2", fmu_type=FMI2_CS, logging_on=int(c.chance(0.5)))
    if variant == "wrong_guid":
        kw["guid"] = b"{00000000-0000-0000-0000-000000000000}"
    elif variant == "empty_guid":
        kw["guid"] = b""
    elif variant == "null_guid":
        kw["null_guid"] = True
    elif variant == "empty_name":
        kw["name"] = b""
    elif variant == "null_name":
        kw["name"] = None
    elif variant == "me_type":
        kw["fmu_type"] = FMI2_ME
    elif variant == "bad_type":
        kw["fmu_type"] = int(c.pick((2, -1, 77)))
    elif variant == "null_resource":
        kw["resource"], kw["default_resource"] = None, False
    elif variant == "bad_resource":
        kw["resource"] = c.pick((b"file:///nonexistent/resources", b"not a uri", b"\xff\xfe", b""))
    other = h.instantiate(**kw)
    if other is not None:
        other.free()


def op_version(c: Case):
    c.host.call(c.pick(("fmi2GetTypesPlatform", "fmi2GetVersion")))


SEQ_OPS = {"setup": op_setup, "enter": op_enter, "exit": op_exit, "init_macro": op_init_macro, "step": op_step,
           "set": op_set, "get": op_get, "terminate": op_terminate, "reset": op_reset, "state": op_state,
           "debug_logging": op_debug_logging, "status": op_status, "cancel": op_cancel,
           "derivatives": op_derivatives, "free_instance": op_free_instance, "extra_instance": op_extra_instance,
           "version": op_version, "plant": fuzz_plant.op_plant}
SEQ_OPS_BASE = {"setup": 2, "enter": 2, "exit": 2, "init_macro": 1, "step": 4, "set": 4, "get": 3, "terminate": 1,
                "reset": 1, "state": 2, "debug_logging": 1, "status": 1, "cancel": 0.5, "derivatives": 0.7,
                "free_instance": 0.3, "extra_instance": 0.5, "version": 0.3}


def random_valid_params(c: Case, k: int) -> dict:
    """Up to k parameters set to valid, non-default values (so that sequences run non-default set-ups)."""
    out = {}
    params = c.info.of(causality="parameter")
    for _ in range(int(c.rng.integers(0, k + 1))):
        v = c.pick(params)
        if v.type == "String":
            valid = c.profile.valid_strings.get(v.name)
            if valid:
                out[v.name] = c.pick(valid)
        elif v.type == "Real" and isinstance(v.start, float) and v.start > 0:
            out[v.name] = float(v.start * c.pick((1.0, 1.0, 0.5, 2.0)))
        elif v.type == "Boolean":
            out[v.name] = int(c.chance(0.5))
    if "Ts" in out:  # the controller's delays must stay whole multiples of Ts
        out["Ts"] = 0.01
    return out


# ---------------------------------------------------------------------------------------------------------------
# kind b: serialized states
# ---------------------------------------------------------------------------------------------------------------

class _Reduce:
    """Unpickling this calls ``func(*args)``."""

    def __init__(self, func, args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


def marker_pickles(marker: str) -> list[tuple[str, bytes]]:
    """Pickles that create ``marker`` when unpickled (each one alone would be enough)."""
    import builtins
    touch = f"touch {marker}"
    payloads = [
        ("os_system", _Reduce(os.system, (touch,))),
        ("open_w", _Reduce(builtins.open, (marker, "w"))),
        ("eval", _Reduce(builtins.eval, (f"open({marker!r}, 'w').close()",))),
        ("exec", _Reduce(builtins.exec, (f"import os; os.system({touch!r})",))),
    ]
    out = []
    for name, obj in payloads:
        for proto in (0, 2, pickle.HIGHEST_PROTOCOL):
            out.append((f"pickle_{name}_p{proto}", pickle.dumps(obj, protocol=proto)))
        # nested like the controller's own state: {variable: value, ..., "__internal__": pickle(...)}
        inner = pickle.dumps((obj, True, 0.0, 0.0, 0, b""))
        out.append((f"pickle_{name}_internal", pickle.dumps({"theta1": 0.0, "Ts": 0.01, "__internal__": inner})))
        out.append((f"pickle_{name}_in_dict", pickle.dumps({"theta1": 0.0, "predictor": obj})))
    return out


@functools.lru_cache(maxsize=16)
def lengthish_offsets(blob: bytes) -> list[tuple[int, int]]:
    """(offset, width) of the little-endian 4- and 8-byte integers in ``blob`` that could be lengths or counts:
    values 1..len(blob) (pickle frame and string lengths, the plant's header size field)."""
    out = []
    n = len(blob)
    for off in range(0, max(n - 3, 0)):
        v4 = struct.unpack_from("<I", blob, off)[0]
        if 1 <= v4 <= n:
            out.append((off, 4))
        if off + 8 <= n:
            v8 = struct.unpack_from("<Q", blob, off)[0]
            if 1 <= v8 <= n:
                out.append((off, 8))
        if len(out) > 400:
            break
    for off in range(0, min(n, 64), 4):
        out.append((off, 4))
    return out


#: The controller's state layout (dobcore/fmu/state_format.py, when the blob starts with its magic): a 72-byte header
#: with the payload length (u64 at 16) and a SHA-256 of the payload (at 40). A mutated payload is refused by the
#: checksum alone; "resealing" recomputes it (and sometimes the length), so the mutation reaches the parser.
_SEALED_MAGIC, _SEALED_HEADER = b"ADOBSTAT", 72


def reseal(c: Case, blob: bytes) -> tuple[str, bytes]:
    if blob.startswith(fuzz_plant.PLANT_MAGIC):
        sealed = fuzz_plant.reseal(blob)
        return ("_resealed", sealed) if sealed is not None and c.chance(0.6) else ("", blob)
    if not (blob.startswith(_SEALED_MAGIC) and len(blob) >= _SEALED_HEADER) or not c.chance(0.6):
        return "", blob
    b = bytearray(blob)
    tag = "_resealed"
    if c.chance(0.5):
        b[16:24] = struct.pack("<Q", len(b) - _SEALED_HEADER)
        tag += "_len"
    b[40:72] = hashlib.sha256(bytes(b[_SEALED_HEADER:])).digest()
    return tag, bytes(b)


def mutate(c: Case, blob: bytes) -> tuple[str, bytes]:
    name, out = _mutate(c, blob)
    tag, out = reseal(c, out)
    return name + tag, out


def _mutate(c: Case, blob: bytes) -> tuple[str, bytes]:
    rng = c.rng
    n = len(blob)
    m = c.pick(("truncate", "truncate", "extend", "bitflip", "bitflip", "bitflip", "bytes", "length", "length",
                "splice"))
    b = bytearray(blob)
    if m == "truncate" and n > 0:
        cut = int(rng.integers(0, n)) if c.chance(0.7) else int(c.pick((0, 1, n // 2, n - 1)))
        return m, bytes(b[:cut])
    if m == "extend":
        return m, bytes(b) + bytes(rng.integers(0, 256, int(rng.integers(1, 64))).astype(np.uint8))
    if m == "bitflip" and n > 0:
        for _ in range(int(rng.integers(1, 9))):
            pos = int(rng.integers(0, n))
            b[pos] ^= 1 << int(rng.integers(0, 8))
        return m, bytes(b)
    if m == "bytes" and n > 0:
        for _ in range(int(rng.integers(1, 5))):
            b[int(rng.integers(0, n))] = int(rng.integers(0, 256))
        return m, bytes(b)
    if m == "length" and n >= 8:
        off, width = c.pick(lengthish_offsets(blob))
        old = int.from_bytes(b[off:off + width], "little")
        lim = (1 << (8 * width)) - 1
        new = c.pick((0, 1, old + 1, max(old - 1, 0), old * 2, old * 1000, lim, lim >> 1, n, n + 1))
        b[off:off + width] = int(min(new, lim)).to_bytes(width, "little")
        return f"length{width}", bytes(b)
    # splice: a chunk of the blob repeated / moved
    if n > 2:
        i, j = sorted(int(x) for x in rng.integers(0, n, 2))
        return "splice", bytes(b[:i]) + bytes(b[i:j]) * 2 + bytes(b[j:])
    return "same", blob


def _take_blob(c: Case) -> bytes | None:
    """fmi2GetFMUstate + fmi2SerializeFMUstate of the case's instance now (None when refused)."""
    r, st = c.inst.get_state()
    if not c.check(r) or c.stopped:
        return None
    r, blob = c.inst.serialize(st)
    return None if c.stopped else blob


def real_blobs(c: Case) -> dict | None:
    """The FMU's own serialized states (after 5 steps; before initialisation), taken once per process on the
    case's instance; None (and the failures recorded in this case) when they cannot be taken."""
    s = c.s
    if s.real_blobs is not None:
        return s.real_blobs
    before = _take_blob(c)
    if before is None or not c.proper_init():
        return None
    c.steps(5, c.profile.clean_inputs)
    after = None if c.stopped else _take_blob(c)
    if after is None or not c.check(c.inst.reset()):
        return None
    s.real_blobs = {"instantiated": (before, 0.0, "instantiated"), "stepped": (after, c.t, "step")}
    c.t, c.phase = 0.0, "instantiated"
    c.inst.free_states()
    return s.real_blobs


def case_state(c: Case) -> None:
    rng = c.rng
    s = c.s
    own = real_blobs(c)
    if c.stopped:
        return
    # where the blob is applied: the reset instance, initialised and stepped, or in initialization mode
    where = c.pick(("instantiated", "stepped", "stepped", "init"))
    if where == "stepped":
        c.proper_init()
        c.steps(int(rng.integers(0, 6)), c.profile.clean_inputs)
    elif where == "init":
        c.check(c.inst.setup(0.0))
        c.check(c.inst.enter())
        c.phase = "init"
    if c.stopped:
        return
    r = rng.random()
    t_blob, blob_phase = None, None
    if own and r < 0.08:
        name = c.pick(sorted(own))
        blob, t_blob, blob_phase = own[name]
        variant = f"real_{name}"
    elif own and r < 0.55:
        base_name = c.pick(sorted(own))
        variant, blob = mutate(c, own[base_name][0])
        t_blob = own[base_name][1]
        variant = f"{variant}"
    elif r < 0.62:
        variant, blob = "random", bytes(rng.integers(0, 256, int(rng.integers(1, 600))).astype(np.uint8))
    elif r < 0.66:
        variant, blob = "empty", b""
    elif r < 0.69:
        variant, blob = "null", None
    elif r < 0.77:
        if s.foreign_blob is not None:
            variant, blob = "foreign", s.foreign_blob
            if c.chance(0.4):
                m, blob = mutate(c, blob)
                variant = f"foreign_{m}"
        else:
            variant, blob = "foreign_missing", pickle.dumps({"theta1": 0.0})
    elif r < 0.82:
        variant = "json"
        doc = {v.name: (v.start if v.type != "Real" else c.random_value("Real", v)) for v in c.info.variables
               if v.start is not None}
        try:
            blob = json.dumps(doc).encode()
        except ValueError:
            blob = b"{}"
        blob = blob if c.chance(0.7) else blob[: int(rng.integers(0, len(blob)))]
    else:
        variant, blob = c.pick(s.marker_pickles)
    c.variant = variant
    i = c.inst
    into = None
    if i.states and c.chance(0.15):
        into = c.pick(i.states)  # deserialize into an existing state (FMI allows reuse)
    size = None
    if blob is not None and variant == "empty" and c.chance(0.5):
        blob = b"\0" * 8  # a valid buffer, size 0
        size = 0
    rd, st = i.deserialize(blob, size, into)
    if not c.check(rd) or c.stopped:
        return
    # the FMU accepted the bytes (accepting a pickle is not itself a finding; the marker file, checked after
    # the case, is): use them
    if c.chance(0.3):
        c.check(i.serialize(st)[0])
        if c.stopped:
            return
    rs = i.set_state(st)
    if not c.check(rs) or c.stopped:
        return
    c.phase = "unknown"
    if blob_phase == "instantiated" and c.chance(0.8):
        c.phase = "instantiated"  # a state from before initialisation: initialise, then step
        if not c.proper_init() or c.stopped:
            return
    else:
        c.t = t_blob if (t_blob is not None and c.chance(0.8)) else c.pick((0.0, c.t, 0.05))
    for _ in range(int(rng.integers(1, 6))):
        if c.stopped:
            return
        c.set_inputs(c.wiggle_inputs())
        t = c.t
        st_r = i.do_step(t, CLEAN_H, 0)
        c.after_step(st_r, t, CLEAN_H)
        if st_r not in (OK, WARNING):
            break
    if not c.stopped and c.chance(0.5):
        c.check(i.free_state(st))


# ---------------------------------------------------------------------------------------------------------------
# kind c: extreme values
# ---------------------------------------------------------------------------------------------------------------

def extreme_value(c: Case, v) -> object:
    if v.type == "Real":
        if v.name in c.profile.huge_params and c.chance(0.4):
            return c.pick((1e308, -1e308, 1.7976931348623157e308, 1e154, 5e-324, -0.01, -1.0))
        return c.pick(EXTREME_REALS)
    if v.type == "Integer":
        return c.pick(EXTREME_INTS)
    if v.type == "Boolean":
        return c.pick(EXTREME_BOOLS)
    return c.pick(EXTREME_STRINGS)


def case_extreme(c: Case) -> None:
    rng = c.rng
    params = c.info.of(causality="parameter")
    inputs = c.info.of(causality="input")
    scen = c.pick(("param_init", "param_init", "param_instantiated", "inputs", "inputs", "strings", "integers",
                   "huge", "time", "mixed"))
    c.variant = scen
    i = c.inst
    if scen in ("param_init", "param_instantiated", "strings", "integers", "huge", "mixed"):
        if scen == "strings":
            pool = c.info.of(type="String") or params
        elif scen == "integers":
            pool = c.info.of(type="Integer", causality="parameter") or params
        elif scen == "huge":
            pool = [v for v in params if v.name in c.profile.huge_params] or params
        else:
            pool = params
        chosen = [c.pick(pool) for _ in range(int(rng.integers(1, 4)))]
        if scen != "param_instantiated":
            c.check(i.setup(0.0))
            c.check(i.enter())
            if c.stopped:
                return
            c.phase = "init"
        for v in chosen:
            value = 1e308 if (scen == "huge" and c.chance(0.6)) else extreme_value(c, v)
            c.check(i.set_values(v.type, [v.vr], [value]))
            if c.stopped:
                return
        if scen == "mixed":  # and an input too
            v = c.pick(inputs)
            c.check(i.set_values("Real", [v.vr], [c.pick(EXTREME_REALS)]))
        if c.stopped:
            return
        if scen == "param_instantiated":
            c.check(i.setup(0.0))
            c.check(i.enter())
            if c.stopped:
                return
        if c.check(i.exit()):
            c.phase, c.t = "step", 0.0
            c.steps(int(rng.integers(1, 20)), c.wiggle_inputs())
        elif not c.stopped:
            c.steps(1)  # refused set-up: a doStep must be refused with a message too (not crash)
        return
    if scen == "inputs":
        if not c.proper_init():
            return
        for _ in range(int(rng.integers(1, 12))):
            if c.stopped:
                return
            vals = c.wiggle_inputs()
            for name in list(vals):
                if c.chance(0.4):
                    vals[name] = c.pick(EXTREME_REALS)
            c.set_inputs(vals)
            if c.stopped:
                return
            t = c.t
            st = i.do_step(t, CLEAN_H, 0)
            c.after_step(st, t, CLEAN_H)
        # normal inputs again: the instance must carry on (or keep refusing, with messages)
        c.steps(3, c.profile.clean_inputs)
        return
    # time: extreme start times and steps
    start = c.pick(EXTREME_TIMES + (0.0,))
    st = i.setup(start)
    if not c.check(st) or c.stopped:
        start = 0.0
        if c.stopped:
            return
    if not c.check(i.enter()) or c.stopped:
        return
    if not c.check(i.exit()) or c.stopped:
        return
    c.t, c.phase = start, "step"
    for _ in range(int(rng.integers(1, 6))):
        if c.stopped:
            return
        h = c.pick(EXTREME_STEPS + (CLEAN_H,))
        t = c.t
        st = i.do_step(t, h, 0)
        c.after_step(st, t, h)


CASE_FUNCTIONS = {"sequence": case_sequence, "state": case_state, "extreme": case_extreme}
