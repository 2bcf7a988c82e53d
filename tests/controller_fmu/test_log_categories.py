"""Log categories of both controller FMUs (the gate in fmu_src/fmi2/): declared in each modelDescription; warnings
and errors always reach the host's logger; with logging on and no category list, one-time information (logEvents)
but no per-step line; logSteps, named in fmi2SetDebugLogging, one line per fmi2DoStep; a list enables exactly the
categories it names; an unknown name is refused with its name and the allowed ones."""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
import zipfile
from ctypes import c_char_p, c_uint
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "support"))
from hardening_cases import ERROR, OK, Host  # noqa: E402

FMUS = {"pythonfmu": REPO / "dist" / "AttractorDOB.fmu", "native": REPO / "dist" / "AttractorDOB-native.fmu"}
#: the names every FMU of the project declares (the shared list of the three FMUs)
CATEGORIES = {"logEvents", "logSteps", "logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
              "logStatusFatal"}
STEPS, TS = 20, 0.01


class CategoryHost(Host):
    """Host whose logger keeps (status, category, message)."""

    def _log(self, env, name, status, category, message):
        self.messages.append((status, category.decode() if category else "", message.decode() if message else ""))


@pytest.fixture(params=sorted(FMUS))
def host(request, tmp_path):
    if not FMUS[request.param].is_file():
        pytest.skip(f"{FMUS[request.param]} not built (attractor-dob build)")
    return CategoryHost(FMUS[request.param], tmp_path)


def _debug(h: Host, c, on: int, *names: str) -> int:
    arr = (c_char_p * max(len(names), 1))(*[n.encode() for n in names])
    return h.f["fmi2SetDebugLogging"](c, on, len(names), arr)


def _run(h: Host, c, steps: int = STEPS) -> None:
    assert h.init(c) == OK, h.messages
    for i in range(steps):
        assert h.set_real(c, theta1=0.01 * i) == OK
        assert h.f["fmi2DoStep"](c, i * TS, TS, 1) == OK, h.messages


def _by_category(h: Host) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for _, cat, msg in h.messages:
        out.setdefault(cat, []).append(msg)
    return out


@pytest.mark.parametrize("fmu", sorted(FMUS))
def test_model_description_declares_the_categories(fmu):
    with zipfile.ZipFile(FMUS[fmu]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert {c.get("name") for c in root.iter("Category")} == CATEGORIES


def test_logging_on_without_a_list_writes_events_and_no_step_line(host):
    c = host.instantiate(b"c", logging=1)
    _run(host, c)
    cats = _by_category(host)
    assert "logSteps" not in cats
    assert any("initialised" in m for m in cats["logEvents"])


def test_log_steps_named_writes_one_line_per_step_and_nothing_else(host):
    c = host.instantiate(b"c", logging=1)
    assert _debug(host, c, 1, "logSteps") == OK
    host.messages.clear()
    _run(host, c)
    cats = _by_category(host)
    assert set(cats) == {"logSteps"}  # exactly the category named: no logEvents line (initialised)
    assert len(cats["logSteps"]) == STEPS
    for i, line in enumerate(cats["logSteps"]):  # the step's own t and h, to the last bit
        t, h = (float(part.split(" = ")[1].split()[0]) for part in line.split(": ", 1)[1].split(", "))
        assert (t, h) == (i * TS, TS), line


def test_log_all_and_log_events_leave_steps_out(host):
    for names in (("logAll",), ("logEvents",), ()):
        c = host.instantiate(b"c", logging=1)
        assert _debug(host, c, 1, *names) == OK
        host.messages.clear()
        _run(host, c, 3)
        assert "logSteps" not in _by_category(host), names
        assert "logEvents" in _by_category(host), names
        host.f["fmi2FreeInstance"](c)


def test_warnings_and_errors_reach_the_host_with_logging_off(host):
    c = host.instantiate(b"c", logging=0)
    assert host.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert host.f["fmi2EnterInitializationMode"](c) == OK
    assert host.set_real(c, gate=0.3) == OK
    pred = (c_uint * 1)(host.vr["predictor"])
    assert host.f["fmi2SetString"](c, pred, 1, (c_char_p * 1)(b"attractor_literal")) == OK
    assert host.f["fmi2ExitInitializationMode"](c) == OK
    assert host.f["fmi2DoStep"](c, 5.0, TS, 1) == ERROR  # not the instance's time
    cats = _by_category(host)
    assert any("gate" in m for m in cats["logStatusWarning"])
    assert len(cats["logStatusError"]) == 1
    assert set(cats) == {"logStatusWarning", "logStatusError"}


def test_an_unknown_category_is_refused_by_name(host):
    c = host.instantiate(b"c", logging=1)
    assert _debug(host, c, 1, "logEvents", "logInfoo") == ERROR
    (msg,) = [m for st, _, m in host.messages if st == ERROR]
    assert '"logInfoo"' in msg and "logSteps" in msg and "logEvents" in msg
