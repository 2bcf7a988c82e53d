"""The one fast path around pythonfmu: the slave's exchange block (dobcore.fmu.exchange) and the loader's check
of its header (fmu_src/loader/attractor_dob_loader.c, adob_check_exchange).

The block's header is checked against the loader's own variable table before the loader serves any call from
it; a damaged or foreign header is refused with a warning naming what is wrong, and the instance then works
through Python, computing exactly what an undamaged one does."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dobcore.fmu import exchange
from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, EXCHANGE_SIZE
from dobcore.fmu.exchange import KIND_BOOLEAN, KIND_REAL
from dobcore.fmu.variables import VARIABLES, value_reference

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "tests" / "support" / "exchange_block_cases.py"
FMU = REPO / "dist" / "AttractorDOB.fmu"


def _slave_entries():
    import importlib.util
    spec = importlib.util.spec_from_file_location("adob_slave_for_block_test", REPO / "fmu_src" / "attractor_dob_fmu.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod._EXCHANGE_ENTRIES


def test_block_round_trip_and_layout():
    entries = [(3, 0, KIND_REAL, 1), (40, 14, KIND_BOOLEAN, 0)]
    block = exchange.new_block(entries)
    assert len(block) * 8 == 8 * EXCHANGE_SIZE + 16 + 16 * len(entries) + 16
    assert list(block[:EXCHANGE_SIZE]) == [0.0] * EXCHANGE_SIZE
    assert exchange.block_entries(block) == entries


def test_damaged_magic_is_refused_in_python_too():
    block = exchange.new_block([(3, 0, KIND_REAL, 1)])
    raw = memoryview(block).cast("B")
    raw[-1] ^= 0xFF
    with pytest.raises(ValueError, match="magic"):
        exchange.block_entries(block)


def test_the_slaves_block_describes_every_exchange_variable_from_the_table():
    """Independently of the slave's code: each exchange slot's variable by name from the table, its type
    (predictor_ready the one Boolean) and writability (exactly the inputs)."""
    by_vr = {v.value_reference if hasattr(v, "value_reference") else value_reference(v.name): v for v in VARIABLES}
    entries = _slave_entries()
    assert len(entries) == EXCHANGE_SIZE
    for vr, slot, kind, writable in entries:
        name = (EXCHANGE_INPUTS + EXCHANGE_OUTPUTS)[slot]
        assert vr == value_reference(name)
        v = by_vr[vr]
        assert kind == (KIND_BOOLEAN if v.type == "Boolean" else KIND_REAL)
        assert writable == (v.causality == "input")


@pytest.mark.fmu
def test_the_loader_refuses_a_damaged_header_and_the_instance_still_works(tmp_path):
    if not FMU.is_file():
        pytest.skip("dist/AttractorDOB.fmu not built (attractor-dob build)")
    res = subprocess.run([sys.executable, str(CASES), str(FMU), str(tmp_path)], capture_output=True, text=True,
                         timeout=120, cwd=str(tmp_path))
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    cases = json.loads([ln for ln in res.stdout.splitlines() if ln.startswith("{")][-1])["cases"]
    assert cases["none"] == {"instantiated": True, "logged": [], "logged_after_reset": 0,
                             "same_as_reference": True}
    reasons = {"magic": "trailer", "version": "version 99", "header_offset": "outside the block",
               "slot_outside": "slot 1000", "writable_output": "does not match", "parameter_vr": "does not match",
               "wrong_kind": "does not match", "duplicate": "described twice", "unknown_vr": "not in the variable table"}
    for kind, reason in reasons.items():
        r = cases[kind]
        assert r["instantiated"] and r["same_as_reference"], (kind, r)
        assert len(r["logged"]) == 1 and "exchange block refused" in r["logged"][0], (kind, r)
        assert reason in r["logged"][0], (kind, r["logged"][0])
        assert r["logged_after_reset"] == 1, (kind, r)  # fmi2Reset makes a new slave: checked again
