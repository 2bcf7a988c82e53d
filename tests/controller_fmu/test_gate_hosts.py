"""The FMI gate of both controller FMUs (fmu_src/fmi2/) against hosts that call back from their logger, free an
instance from it, run a second thread on a busy instance, and read fmi2LastSuccessfulTime (issue 23, findings 3, 5,
11, 12, 13). Each case runs in its own process (tests/support/gate_cases.py): a crash or a hang fails the test.

One call at a time per instance: a call that comes while another runs on the same instance (from another thread,
or from the logger during that call) gets fmi2Error "called concurrently" and changes nothing, and the running call
returns what it would have returned; fmi2FreeInstance from the logger frees the instance when its call returns."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "tests" / "support" / "gate_cases.py"
FMUS = {"pythonfmu": REPO / "dist" / "AttractorDOB.fmu", "native": REPO / "dist" / "AttractorDOB-native.fmu"}
OK, ERROR = 0, 3


def _run(case: str, fmu: str, tmp_path: Path) -> dict:
    if not FMUS[fmu].is_file():
        pytest.skip(f"{FMUS[fmu]} not built (attractor-dob build)")
    r = subprocess.run([sys.executable, str(SCRIPT), case, str(FMUS[fmu]), str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, f"{case} on {fmu}: exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_a_call_from_the_logger_is_refused_and_the_running_call_succeeds(fmu, tmp_path):
    out = _run("nested", fmu, tmp_path)
    assert out["nested"] == ERROR
    assert out["exit"] == OK  # the refusal is told, not counted as the running call's error
    assert any("fmi2GetReal: called concurrently" in m for m in out["messages"]), out["messages"]
    assert any("attractor_literal sets gate" in m for m in out["messages"])
    assert out["usable"]


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_a_second_thread_on_a_busy_instance_is_refused(fmu, tmp_path):
    out = _run("thread", fmu, tmp_path)
    assert out["thread"] == ERROR and out["exit"] == OK
    assert any("fmi2GetReal: called concurrently" in m for m in out["messages"]), out["messages"]
    assert out["usable"]


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_the_logger_frees_the_instance_that_is_logging(fmu, tmp_path):
    out = _run("self_free", fmu, tmp_path)
    assert out["exit"] == OK and out["usable_after"]


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_the_logger_instantiates_during_instantiate_and_reset(fmu, tmp_path):
    """No lock is held while the host's logger runs (the loader used to log under its lock: a deadlock)."""
    out = _run("logger_instantiates", fmu, tmp_path)
    assert out["outer"] and out["reset"] == OK and out["usable"]
    assert out["made"] and all(out["made"])


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_last_successful_time(fmu, tmp_path):
    out = _run("last_time", fmu, tmp_path)
    t = out["t"]  # 2.0 + 3 steps of 0.01, summed as the host did
    assert [st for st, _ in out["got"]] == [OK] * 6
    assert [v for _, v in out["got"]] == [0.0, 2.0, t, 0.0, t, 0.0]


def _host(fmu: str, tmp_path: Path):
    if not FMUS[fmu].is_file():
        pytest.skip(f"{FMUS[fmu]} not built (attractor-dob build)")
    sys.path.insert(0, str(REPO / "tests" / "support"))
    from hardening_cases import Host

    return Host(FMUS[fmu], tmp_path)


#: near misses of allowed words (issue 23, finding 10): case, spaces, a Cyrillic o, a zero-width space, empty
NEAR_MISSES = {"predictor": ["ATTRACTOR", "attractor ", " attractor", "attr\u043ector", "attractor\u200b", ""],
               "backend": ["Compiled", "compiled\n"], "ref_source": ["internal\t", "Input"],
               "expansion": ["nearest "], "solver": ["LSTSQ"]}


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_near_miss_words_are_refused_at_the_set(fmu, tmp_path):
    """fmi2SetString refuses what fmi2ExitInitializationMode would refuse, naming the words the specification
    allows (dobcore.params' own check, not a copy); the value before stays."""
    from ctypes import c_char_p, c_uint

    from harness.build.native import allowed_words

    h = _host(fmu, tmp_path)
    words = allowed_words()
    c = h.instantiate(b"c")
    for name, values in NEAR_MISSES.items():
        vr = (c_uint * 1)(h.vr[name])
        for value in values:
            st = h.f["fmi2SetString"](c, vr, 1, (c_char_p * 1)(value.encode()))
            (msg,) = h.take()
            assert st == ERROR and msg == (f"fmi2SetString: {name} = '{value}' is not allowed: one of "
                                           f"{', '.join(words[name])}"), (value, msg)
        for word in reversed(words[name]):  # every allowed word is taken (the first, the default, last)
            assert h.f["fmi2SetString"](c, vr, 1, (c_char_p * 1)(word.encode())) == OK, h.take()
    assert h.init(c) == OK, h.take()


@pytest.mark.parametrize("which, offset", [("start time", 72), ("time", 80)])
@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_a_sealed_state_time_beyond_the_clock_is_refused(fmu, which, offset, tmp_path):
    """A blob whose checksum is right but whose time is 2e12 s (beyond the 1e12 s every setup time and
    communication point is held to) is refused at fmi2DeSerializeFMUstate (issue 23, finding 14)."""
    import hashlib
    import struct

    h = _host(fmu, tmp_path)
    c = h.instantiate(b"c")
    assert h.init(c) == OK
    blob = bytearray(h.state_blob(c))
    for t in (2e12, float("nan"), -1.5e12):
        bad = bytearray(blob)
        bad[offset:offset + 8] = struct.pack("<d", t)
        bad[40:72] = hashlib.sha256(bytes(bad[72:])).digest()  # re-sealed
        assert h.deserialize(c, bytes(bad)) == ERROR
        (msg,) = h.take()
        assert msg.startswith(f"fmi2DeSerializeFMUstate: the state's {which} ") and "|t| <= 1e+12 s" in msg, msg
    assert h.deserialize(c, bytes(blob)) == OK, h.take()  # the untouched blob is taken
