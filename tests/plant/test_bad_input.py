"""Every bad input to the plant FMU: an error status, a logged message naming the variable, the value and
what is allowed, and an instance that still resets, runs and frees."""
from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException

from support.plant_instance import PlantInstance
from plant_model.variables import VARIABLES

pytestmark = pytest.mark.fmu

NAN, INF = float("nan"), float("inf")
FMI2_ERROR = 3


def before_init(**values):
    def action(fmu):
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        fmu.set(**values)
    return action


def at_exit_init(**values):
    def action(fmu):
        fmu.initialize(**values)
    return action


def after_init(do):
    def action(fmu):
        fmu.initialize()
        do(fmu)
    return action


def me_after_init(do):
    def action(fmu):
        fmu.initialize()
        fmu.enter_continuous_time_mode()
        do(fmu)
    return action


def blow_up(fmu):
    fmu.set(tau1=1e9)
    fmu.do_step(0.0, 0.01)


def step_after_blow_up(fmu):
    with pytest.raises(FMICallException):
        blow_up(fmu)
    fmu.do_step(0.01, 0.01)


#: payload offsets [bytes] of the DPENDv2 blob: 16-byte header, then mode, type (int32), time, ModelData (doubles)
_MODEL_DATA = ("m1 m2 l1 l2 lc1 lc2 I1 I2 Jm1 Jm2 b1 b2 fc1 fc2 g coulomb_width theta1_0 theta2_0 omega1_0 omega2_0 "
               "solver_step omega_max tau1 tau2 d_ext1 d_ext2 theta1 theta2 omega1 omega2").split()


def _fnv1a(data: bytes) -> int:
    h = 0xcbf29ce484222325
    for b in data:
        h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return h


def crafted(fmu, name: str, value: float) -> bytes:
    """The instance's own serialized state with ``name`` set to ``value``, resealed (this file's FNV-1a)."""
    import struct

    st = fmu.fmu.getFMUstate()
    blob = bytearray(fmu.fmu.serializeFMUstate(st))
    fmu.fmu.freeFMUstate(st)
    assert blob[:8] == b"DPENDv2\0" and len(blob) == 16 + 16 + 8 * len(_MODEL_DATA) + 8
    struct.pack_into("<d", blob, 32 + 8 * _MODEL_DATA.index(name), value)
    struct.pack_into("<Q", blob, len(blob) - 8, _fnv1a(bytes(blob[:-8])))
    return bytes(blob)


def fast_and_viscous(fmu):
    """b1 omega1 = 1e306 x 999 overflows although b1 and omega1 are allowed."""
    fmu.initialize(b1=1e306)
    fmu.enter_continuous_time_mode()
    fmu.set_states([0, 0, 999.0, 0])
    fmu.derivatives()


def restore(fmu, blob: bytes) -> None:
    fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(blob))


def deserialize_garbage(fmu):
    fmu.fmu.deSerializeFMUstate(b"\x00" * 17)


CASES = [
    # (id, interface, action, fragments the message must contain)
    ("mass zero", "CS", before_init(m1=0.0), ["m1 = 0 is not allowed", "> 0", "kg"]),
    ("mass negative", "CS", before_init(m2=-1.0), ["m2 = -1 is not allowed", "> 0"]),
    ("length zero", "CS", before_init(l1=0.0), ["l1 = 0 is not allowed", "> 0", "[m]"]),
    ("length negative", "ME", before_init(l2=-0.5), ["l2 = -0.5 is not allowed", "> 0"]),
    ("inertia negative", "CS", before_init(I1=-0.01), ["I1 = -0.01 is not allowed", ">= 0"]),
    ("motor inertia negative", "CS", before_init(Jm2=-1.0), ["Jm2 = -1 is not allowed", ">= 0"]),
    ("viscous negative", "CS", before_init(b1=-0.1), ["b1 = -0.1 is not allowed", ">= 0"]),
    ("coulomb negative", "CS", before_init(fc2=-1.0), ["fc2 = -1 is not allowed", ">= 0"]),
    ("gravity negative", "CS", before_init(g=-9.81), ["g = -9.81 is not allowed", ">= 0"]),
    ("coulomb width zero", "CS", before_init(coulomb_width=0.0), ["coulomb_width = 0 is not allowed", "> 0"]),
    ("solver_step zero", "CS", before_init(solver_step=0.0), ["solver_step = 0 is not allowed", "> 0", "[s]"]),
    ("solver_step negative", "CS", before_init(solver_step=-1e-3), ["solver_step = -0.001 is not allowed"]),
    ("omega_max zero", "CS", before_init(omega_max=0.0), ["omega_max = 0 is not allowed", "> 0"]),
    ("parameter nan", "CS", before_init(m1=NAN), ["m1 = nan is not allowed", "finite"]),
    ("parameter inf", "ME", before_init(lc2=INF), ["lc2 = inf is not allowed", "finite"]),
    ("start value inf", "CS", before_init(theta1_0=-INF), ["theta1_0 = -inf is not allowed", "finite"]),
    ("input nan", "CS", after_init(lambda f: f.set(tau1=NAN)), ["tau1 = nan is not allowed", "finite"]),
    ("input inf", "ME", me_after_init(lambda f: f.set(tau2=-INF)), ["tau2 = -inf is not allowed", "finite"]),
    ("parameter after init", "CS", after_init(lambda f: f.set(m1=2.0)),
     ["m1 = 2 rejected", "only be set before fmi2ExitInitializationMode"]),
    ("solver_step after init", "CS", after_init(lambda f: f.set(solver_step=1e-3)),
     ["solver_step = 0.001 rejected", "fixed parameter"]),
    ("parameter after init ME", "ME", me_after_init(lambda f: f.set(g=1.0)),
     ["g = 1 rejected", "continuous-time mode"]),
    ("set an output", "CS", before_init(theta1=0.3), ["theta1", "is an output and cannot be set", "theta1_0"]),
    ("unknown value reference", "CS", after_init(lambda f: f.fmu.setReal([999], [1.0])),
     ["unknown value reference 999", f"0..{len(VARIABLES) - 1}"]),
    ("no integers", "CS", after_init(lambda f: f.fmu.getInteger([0])), ["no Integer variables"]),
    ("lc beyond the link", "CS", at_exit_init(lc1=0.7), ["lc1 = 0.7", "0 <= lc1 <= l1 = 0.5"]),
    ("singular mass matrix", "CS", at_exit_init(lc2=0.0), ["J22", "must be > 0"]),
    ("singular at theta2 = 0", "ME", at_exit_init(lc1=0.0, Jm1=0.0), ["singular", "lc1 = 0"]),
    ("start rate above bound", "CS", at_exit_init(omega1_0=2000.0),
     ["omega1_0 = 2000 is not allowed", "omega_max = 1000"]),
    ("negative communication step", "CS", after_init(lambda f: f.do_step(0.0, -0.01)),
     ["communicationStepSize = -0.01 is not allowed", "> 0"]),
    ("zero communication step", "CS", after_init(lambda f: f.do_step(0.0, 0.0)), ["communicationStepSize = 0"]),
    ("nan communication step", "CS", after_init(lambda f: f.do_step(0.0, NAN)), ["communicationStepSize = nan"]),
    ("step not at current time", "CS", after_init(lambda f: f.do_step(0.5, 0.01)),
     ["currentCommunicationPoint = 0.5 s is not allowed", "current time 0 s"]),
    ("step in the past", "CS", after_init(lambda f: (f.do_step(0.0, 0.01), f.do_step(0.0, 0.01))),
     ["currentCommunicationPoint = 0 s", "current time 0.01"]),
    ("too many sub-steps", "CS", after_init(lambda f: f.do_step(0.0, 1e9)), ["sub-steps", "at most"]),
    ("blow-up in co-simulation", "CS", after_init(blow_up), ["blew up", "|omega1|", "omega_max = 1000"]),
    ("step after a blow-up", "CS", after_init(step_after_blow_up), ["fmi2DoStep is not allowed in the error state"]),
    ("nan state", "ME", me_after_init(lambda f: f.set_states([0, NAN, 0, 0])),
     ["theta2 = nan is not allowed", "finite"]),
    ("state above bound: derivatives", "ME",
     me_after_init(lambda f: (f.set_states([0, 0, 0, -5000.0]), f.derivatives())),
     ["blew up", "|omega2| = 5000", "omega_max = 1000"]),
    ("state above bound: outputs", "ME",
     me_after_init(lambda f: (f.set_states([0, 0, 5000.0, 0]), f.get("alpha1"))), ["fmi2GetReal(alpha1)", "blew up"]),
    ("wrong number of states", "ME", me_after_init(lambda f: f.fmu.setContinuousStates(None, 3)),
     ["nx = 3", "4 continuous states"]),
    ("garbage serialized state", "CS", after_init(deserialize_garbage),
     ["17 bytes are not a serialized DoublePendulum state"]),
    ("unknown log category", "CS", lambda f: f.fmu.setDebugLogging(True, ["logEverything"]),
     ["unknown log category \"logEverything\""]),
    ("derivatives overflow", "ME",
     me_after_init(lambda f: (f.set(tau1=1e308, d_ext1=1e308), f.derivatives())), ["der(omega1) = inf", "finite"]),
    ("derivatives overflow at a fast state", "ME", fast_and_viscous, ["der(omega1) = -inf", "not both finite"]),
    ("start time beyond 1e12 s", "CS", lambda f: f.fmu.setupExperiment(startTime=1e15),
     ["startTime = 1000000000000000 s is not allowed", "|t| <= 1e+12 s"]),
    ("a step skipped at 1e7 s", "CS", lambda f: (f.initialize(start_time=1e7), f.do_step(1e7 + 0.002, 0.001)),
     ["currentCommunicationPoint = 10000000.002", "tolerance 6.25e-05 s"]),
    ("a NaN in a resealed state", "CS", after_init(lambda f: restore(f, crafted(f, "theta1", NAN))),
     ["refused: theta1 = nan is not allowed"]),
    ("solver_step -1 in a resealed state", "CS", after_init(lambda f: restore(f, crafted(f, "solver_step", -1.0))),
     ["refused: solver_step = -1 is not allowed", "> 0"]),
    ("directional derivative", "ME", me_after_init(lambda f: f.fmu.getDirectionalDerivative([0], [4], [1.0])),
     ["not provided"]),
]


@pytest.mark.parametrize("interface, action, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_gives_an_error_status_a_message_and_a_usable_instance(interface, action, fragments):
    kind = "CoSimulation" if interface == "CS" else "ModelExchange"
    with PlantInstance(kind) as fmu:
        with pytest.raises(FMICallException) as info:
            action(fmu)
        assert info.value.status == FMI2_ERROR
        message = fmu.last_error()
        for fragment in fragments:
            assert fragment in message, f"{fragment!r} not in {message!r}"
        # still usable: reset, initialise with defaults, compute
        fmu.fmu.reset()
        fmu.initialize(theta1_0=0.2)
        if kind == "CoSimulation":
            fmu.do_step(0.0, 0.01)
            theta1 = fmu.get("theta1")[0]
            assert math.isfinite(theta1) and 0.19 < theta1 < 0.2
        else:
            fmu.enter_continuous_time_mode()
            assert fmu.derivatives()[2] < 0  # gravity pulls theta1 back


def test_a_wrong_guid_is_refused_at_instantiation_with_a_message():
    from fmpy import fmi2

    probe = PlantInstance("CoSimulation")  # for the logger and the unzipped FMU
    probe.close()
    fmu = fmi2.FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=probe.unzipdir,
                         modelIdentifier="DoublePendulum", instanceName="bad")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=probe._callbacks)
    fmu.freeLibrary()
    assert "GUID {00000000-0000-0000-0000-000000000000} does not match" in probe.last_error()


def test_a_rejected_set_changes_nothing():
    with PlantInstance("CoSimulation") as fmu:
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            fmu.fmu.setReal(fmu.vr("m1", "m2"), [2.0, -1.0])  # second value bad: the first is not applied
        assert fmu.get("m1", "m2") == [1.0, 1.0]


@pytest.mark.parametrize("source, target", [("CoSimulation", "ModelExchange"), ("ModelExchange", "CoSimulation")])
def test_a_state_does_not_move_between_the_two_interfaces(source, target):
    """A serialized state records its interface; the other interface refuses it (else an ME instance would
    accept fmi2DoStep, a CS instance fmi2SetContinuousStates)."""
    with PlantInstance(source, instance_name="from") as src:  # closed before the target: fmpy's logger proxy is global
        src.initialize()
        blob = bytes(src.fmu.serializeFMUstate(src.fmu.getFMUstate()))
    with PlantInstance(target) as fmu:
        fmu.initialize()
        with pytest.raises(FMICallException):
            restore(fmu, blob)
        names = {"CoSimulation": "Co-Simulation", "ModelExchange": "Model Exchange"}
        assert fmu.last_error().endswith(f"the state is of a {names[source]} instance; this instance is "
                                         f"{names[target]}")
        if target == "CoSimulation":
            fmu.do_step(0.0, 0.01)  # still a Co-Simulation instance at t = 0
        else:
            assert fmu.derivatives()[0] == 0.0
