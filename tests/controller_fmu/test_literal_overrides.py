"""predictor = attractor_literal fixes five settings (dobcore.params.LITERAL_FIELDS); one that was
given away from its default is then said, never silently replaced: literal_overrides names it, the
controller FMU logs a warning at fmi2ExitInitializationMode, `attractor-dob run` prints a note."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from dobcore.params import LITERAL_FIELDS, AttractorParams, literal_attractor_params, literal_overrides

REPO = Path(__file__).resolve().parents[2]
FMU = REPO / "dist" / "AttractorDOB.fmu"
NATIVE = REPO / "dist" / "AttractorDOB-native.fmu"


def test_defaults_are_not_reported():
    assert literal_overrides(AttractorParams()) == []


def test_a_value_the_literal_form_uses_anyway_is_not_reported():
    assert literal_overrides(replace(AttractorParams(), gate=0.0, expansion="nearest")) == []


def test_each_given_setting_is_reported_with_the_value_used():
    given = replace(AttractorParams(), gate=0.3, blend_time=2.0, shrink_to="persistence", min_library=500, N=16)
    used = literal_attractor_params(given)
    got = {name: (g, u) for name, g, u in literal_overrides(given)}
    assert got == {"gate": (0.3, 0.0), "blend_time": (2.0, 0.0), "min_library": (500, used.min_library)}
    assert set(got) <= set(LITERAL_FIELDS)


def test_the_run_command_says_it(tmp_path):
    r = subprocess.run([sys.executable, "-m", "harness.cli", "run", "paper", "--out", str(tmp_path / "o"),
                        "--engine", "reference", "--modes", "attractor", "attractor_literal",
                        "--set", "scenario.t_end=2.0", "--set", "scenario.metrics_from=1.0",
                        "--set", "controller.gate=0.3"], capture_output=True, text=True, cwd=str(REPO),
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "run attractor_literal: predictor attractor_literal uses gate = 0.0, not the given 0.3" in r.stderr
    assert "run attractor:" not in r.stderr


def _warnings(fmu: Path, tmp_path: Path) -> dict[str, list[str]]:
    """The warnings each FMU logs at fmi2ExitInitializationMode, with gate = 0.3, min_library = 500 and
    expansion = 'nearest' (the literal form's own value: not reported) given, per predictor."""
    sys.path.insert(0, str(REPO / "tests" / "support"))
    from ctypes import c_char_p, c_int, c_uint
    from hardening_cases import OK, Host

    h = Host(fmu, tmp_path)
    warnings = {}
    for predictor in ("attractor_literal", "attractor"):
        c = h.instantiate(predictor.encode(), logging=1)
        assert h.f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == OK
        assert h.f["fmi2EnterInitializationMode"](c) == OK
        assert h.set_real(c, gate=0.3) == OK
        assert h.f["fmi2SetInteger"](c, (c_uint * 1)(h.vr["min_library"]), 1, (c_int * 1)(500)) == OK
        for name, text in (("predictor", predictor), ("expansion", "nearest")):
            vr = (c_uint * 1)(h.vr[name])
            assert h.f["fmi2SetString"](c, vr, 1, (c_char_p * 1)(text.encode())) == OK
        h.messages.clear()
        assert h.f["fmi2ExitInitializationMode"](c) == OK
        warnings[predictor] = [m for st, m in h.messages if st == 1]
        h.f["fmi2FreeInstance"](c)
    return warnings


@pytest.mark.fmu
@pytest.mark.parametrize("fmu", [FMU, NATIVE], ids=["pythonfmu", "native"])
def test_the_fmus_log_the_same_warnings(fmu, tmp_path):
    if not fmu.is_file():
        pytest.skip(f"dist/{fmu.name} not built (attractor-dob build)")
    warnings = _warnings(fmu, tmp_path)
    assert warnings["attractor_literal"] == [
        "predictor = attractor_literal sets min_library = 50: the given min_library = 500 is not used "
        "(predictor = attractor uses it)",
        "predictor = attractor_literal sets gate = 0.0: the given gate = 0.3 is not used "
        "(predictor = attractor uses it)"], warnings
    assert warnings["attractor"] == [], warnings
