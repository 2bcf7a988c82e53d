"""Cases of tests/controller_fmu/test_exchange_block.py, one process: ``python exchange_block_cases.py FMU TMPDIR``.

Runs the controller FMU in fmpy's process, then replaces the FMU's private ``dobcore.fmu.exchange.new_block``
(the one the slave calls when fmi2Instantiate or fmi2Reset makes it) by one that damages the block's header
in one way per case, and records for each: what the loader logged at fmi2Instantiate (logging on), and
whether the instance still computes what an undamaged one does (every call then goes through Python).
Prints one JSON line.
"""
from __future__ import annotations

import json
import os
import struct
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hardening_cases import OK, Host  # noqa: E402

N_VALUES = 15  # dobcore.signals.EXCHANGE_SIZE, checked below
HEAD = 8 * N_VALUES


def _u32(view, offset, value):
    struct.pack_into("=I", view, offset, value)


def _entry(i: int) -> int:
    return HEAD + 16 + 16 * i


def damage(kind: str, view, vr: dict) -> None:
    """Damage the header of a block (a writable byte view) as case ``kind`` says."""
    if kind == "magic":
        view[-1] ^= 0xFF
    elif kind == "version":
        _u32(view, HEAD, 99)
    elif kind == "header_offset":
        struct.pack_into("=Q", view, len(view) - 16, 8 * 10**9)
    elif kind == "slot_outside":
        _u32(view, _entry(0) + 4, 1000)
    elif kind == "writable_output":  # tau1's entry (slot 6) marked writable
        _u32(view, _entry(6) + 12, 1)
    elif kind == "parameter_vr":  # theta1's entry names the parameter Ts
        _u32(view, _entry(0), vr["Ts"])
    elif kind == "wrong_kind":  # tau1 described as a Boolean
        _u32(view, _entry(6) + 8, 2)
    elif kind == "duplicate":
        _u32(view, _entry(1), struct.unpack_from("=I", view, _entry(0))[0])
    elif kind == "unknown_vr":
        _u32(view, _entry(0), 4000)
    elif kind != "none":
        raise ValueError(kind)


def main(argv: list[str]) -> int:
    fmu, tmp = Path(argv[1]), Path(argv[2])
    h = Host(fmu, tmp)
    reference = h.fresh_reference()  # imports the FMU's private modules into this process
    (name,) = [n for n in sys.modules if n.endswith(".dobcore.fmu.exchange") and n.startswith("adob_")]
    exchange = sys.modules[name]
    assert exchange.EXCHANGE_SIZE == N_VALUES
    original = exchange.new_block
    results = {}
    alive = [h.instantiate(b"keeps_the_pool_empty")]  # the reference run's component, taken from the pool
    for kind in ("none", "magic", "version", "header_offset", "slot_outside", "writable_output", "parameter_vr",
                 "wrong_kind", "duplicate", "unknown_vr"):
        def damaged(entries, kind=kind):
            block = original(entries)
            damage(kind, memoryview(block).cast("B"), h.vr)
            return block
        exchange.new_block = damaged
        # a fresh component (none pooled: the previous case's is still alive), so the slave fmi2Instantiate
        # makes is the damaged one; fmi2Reset in clean_run makes another
        h.messages.clear()
        c = h.instantiate(f"case_{kind}".encode(), logging=1)
        logged = [m for st, m in h.messages if "exchange block" in m]
        h.messages.clear()
        rows = h.clean_run(c) if c else None
        again = [m for st, m in h.messages if "exchange block" in m]
        exchange.new_block = original
        results[kind] = {"instantiated": bool(c), "logged": logged, "logged_after_reset": len(again),
                         "same_as_reference": rows == reference}
        alive.append(c)
    print(json.dumps({"ok": OK == 0, "cases": results}))
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
