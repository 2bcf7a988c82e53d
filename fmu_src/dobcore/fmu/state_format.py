"""The controller FMU's serialized state: a versioned binary layout of plain numbers.

A state blob is data: it is written and read with :mod:`struct`, never with pickle or any
reader that can construct objects, and every length, count and number in it is checked before
it is used. A blob that fails a check raises :class:`StateFormatError`, whose message says what
was wrong; nothing is changed by a refused blob.

Layout (little-endian; offsets in bytes)::

    header (72 bytes)
      0   8   magic              b"ADOBSTAT"
      8   2   format version     FORMAT_VERSION (4; 3 before output_delay = auto, 2 before the portable
                                 kernel image, 1 before the evidence blend: all refused)
     10   1   phase              1 instantiated, 2 initialisation mode, 3 step complete, 4 terminated
     11   1   flags              bit 0: a controller (kernel image) is present
     12   4   reserved           0
     16   8   payload length     bytes after the header
     24  16   layout             first 16 bytes of SHA-256 of the variable table and exchange layout:
                                 a blob from a build with another interface is refused
     40  32   checksum           SHA-256 of the payload
    payload
      start time  f64, current time  f64 (s)
      exchange buffer            EXCHANGE_SIZE x f64 (inputs, then outputs; dobcore.fmu.exchange)
      parameters, in the order of dobcore.fmu.variables.PARAMETERS:
        Real f64 | Integer i64 | Boolean u8 (0/1) | String u16 length + UTF-8 bytes (<= 64)
      kernel image               u64 length + bytes (0 when no controller): the C kernel's own
                                 state() image, checked field by field by Kernel.set_state; since
                                 version 3 it too is little-endian, every field 8 bytes (int64 or
                                 float64; fmu_src/dobcore/adob_kernel.c), so a blob saved on one
                                 platform (linux64, win64) restores on the other

The native loader reads the header's phase after a successful fmi2SetFMUstate to put the
instance into the matching FMI state, and checks magic, version and length before it asks
:func:`check` for the rest.
"""
from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass

from dobcore.errors import DobError
from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS, EXCHANGE_SIZE
from dobcore.fmu.variables import PARAMETERS, VARIABLES, check_value

__all__ = ["MAGIC", "FORMAT_VERSION", "HEADER_SIZE", "PHASES", "StateFormatError", "FmuState",
           "encode", "decode", "check", "LAYOUT"]

MAGIC = b"ADOBSTAT"
#: 4 since ``output_delay = auto`` (the default; the kernel image carries its detector, kernel
#: format 4, and the variable table its ``output_delay_detected``), 3 since the kernel image is
#: portable (little-endian fixed-width fields, no C struct or ``long``; version 2 held it in the
#: native layout of the build that wrote it), 2 since the attractor's evidence blend; an older blob
#: is refused with a message naming both versions
FORMAT_VERSION = 4
_HEADER = struct.Struct("<8sHBBIQ16s32s")
HEADER_SIZE = _HEADER.size  # 72
#: phase codes of the header (the slave's life-cycle phase when the state was taken)
PHASES = {1: "instantiated", 2: "initialisation mode", 3: "step complete", 4: "terminated"}
MAX_STRING = 64
#: largest payload accepted (a 10^6-point library of q = 32 on two axes is ~520 MB): 1 GiB
MAX_PAYLOAD = 1 << 30


def _layout() -> bytes:
    sig = ";".join(f"{i}:{v.name}:{v.type}:{v.causality}" for i, v in enumerate(VARIABLES))
    sig += "|" + ",".join(EXCHANGE_INPUTS + EXCHANGE_OUTPUTS)
    return hashlib.sha256(sig.encode("utf-8")).digest()[:16]


#: fingerprint of the interface a blob belongs to (variable table + exchange layout)
LAYOUT = _layout()


class StateFormatError(DobError, ValueError):
    """A serialized state that is not a valid state of this FMU (the message says why)."""


@dataclass(frozen=True)
class FmuState:
    """The decoded contents of a blob (plain values only)."""

    phase: int
    start: float
    time: float
    exchange: tuple[float, ...]
    parameters: dict
    kernel: bytes  # b"" when no controller was initialised


def encode(s: FmuState) -> bytes:
    """The blob of ``s`` (see the module docstring)."""
    parts = [struct.pack("<dd", s.start, s.time), struct.pack(f"<{EXCHANGE_SIZE}d", *s.exchange)]
    for v in PARAMETERS:
        value = s.parameters[v.name]
        if v.type == "Real":
            parts.append(struct.pack("<d", float(value)))
        elif v.type == "Integer":
            parts.append(struct.pack("<q", int(value)))
        elif v.type == "Boolean":
            parts.append(struct.pack("<B", 1 if value else 0))
        else:
            raw = str(value).encode("utf-8")
            parts.append(struct.pack("<H", len(raw)) + raw)
    parts.append(struct.pack("<Q", len(s.kernel)) + s.kernel)
    payload = b"".join(parts)
    header = _HEADER.pack(MAGIC, FORMAT_VERSION, s.phase, 1 if s.kernel else 0, 0, len(payload), LAYOUT,
                          hashlib.sha256(payload).digest())
    return header + payload


class _Reader:
    """Bounds-checked sequential reads from ``data``."""

    def __init__(self, data: bytes, offset: int):
        self.data, self.pos = data, offset

    def take(self, n: int, what: str) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise StateFormatError(f"state blob ends inside {what}: {n} bytes needed at offset {self.pos}, "
                                   f"{len(self.data) - self.pos} left")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str, what: str):
        st = struct.Struct("<" + fmt)
        return st.unpack(self.take(st.size, what))


def _header(data: bytes) -> tuple[int, int]:
    """Check the header; returns (phase, flags)."""
    if len(data) < HEADER_SIZE:
        raise StateFormatError(f"state blob of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, phase, flags, reserved, length, layout, digest = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise StateFormatError(f"not an AttractorDOB state: magic {magic!r}, expected {MAGIC!r}")
    if version != FORMAT_VERSION:
        raise StateFormatError(f"state format version {version} is not supported: this FMU reads "
                               f"version {FORMAT_VERSION}")
    if phase not in PHASES:
        raise StateFormatError(f"phase {phase} is not one of {sorted(PHASES)}")
    if flags & ~1 or reserved:
        raise StateFormatError(f"unknown flags {flags:#x} / reserved {reserved:#x} (expected 0)")
    if length != len(data) - HEADER_SIZE or length > MAX_PAYLOAD:
        raise StateFormatError(f"payload length {length} does not match the blob's {len(data) - HEADER_SIZE} "
                               f"bytes after the header (at most {MAX_PAYLOAD})")
    if layout != LAYOUT:
        raise StateFormatError("the state was saved by a controller FMU with another variable table or "
                               "exchange layout (another version of the FMU)")
    if hashlib.sha256(data[HEADER_SIZE:]).digest() != digest:
        raise StateFormatError("state blob checksum mismatch: the blob is damaged")
    return phase, flags


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise StateFormatError(f"{name} = {value!r} in the state blob is not a finite number")
    return value


def _parameter(r: _Reader, v) -> object:
    what = f"parameter {v.name}"
    if v.type == "Real":
        value = r.unpack("d", what)[0]
    elif v.type == "Integer":
        value = r.unpack("q", what)[0]
    elif v.type == "Boolean":
        raw = r.unpack("B", what)[0]
        if raw > 1:
            raise StateFormatError(f"{what}: Boolean byte {raw} is neither 0 nor 1")
        value = bool(raw)
    else:
        n = r.unpack("H", what)[0]
        if n > MAX_STRING:
            raise StateFormatError(f"{what}: string of {n} bytes is longer than {MAX_STRING}")
        try:
            value = r.take(n, what).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise StateFormatError(f"{what}: not UTF-8 ({exc.reason})") from None
    try:
        return check_value(v, value)
    except DobError as exc:
        raise StateFormatError(f"state blob: {exc}") from None


def decode(data: bytes) -> FmuState:
    """Parse and check ``data`` (structure, checksum, every number against its bounds); raises
    :class:`StateFormatError`. The kernel image is checked only by :func:`check` or when the
    slave restores it (Kernel.set_state)."""
    data = bytes(data)
    phase, flags = _header(data)
    r = _Reader(data, HEADER_SIZE)
    start, time = (_finite(n, x) for n, x in zip(("start time", "time"), r.unpack("dd", "the times")))
    exchange = r.unpack(f"{EXCHANGE_SIZE}d", "the exchange buffer")
    for name, value in zip(EXCHANGE_INPUTS + EXCHANGE_OUTPUTS, exchange):
        _finite(name, value)
    for name, value in zip(EXCHANGE_INPUTS, exchange):
        try:
            check_value(VARIABLES_BY_NAME[name], value)
        except DobError as exc:
            raise StateFormatError(f"state blob: {exc}") from None
    params = {v.name: _parameter(r, v) for v in PARAMETERS}
    n = r.unpack("Q", "the kernel image length")[0]
    kernel = r.take(n, "the kernel image")
    if r.pos != len(data):
        raise StateFormatError(f"{len(data) - r.pos} unexpected bytes after the kernel image")
    if bool(flags & 1) != bool(kernel):
        raise StateFormatError("flags and kernel image disagree (a controller flagged but no image, or the reverse)")
    if bool(kernel) != (phase in (3, 4)):
        raise StateFormatError(f"phase {PHASES[phase]} with{'' if kernel else 'out'} a kernel image "
                               "(there is one exactly after initialisation)")
    return FmuState(phase, start, time, tuple(exchange), params, kernel)


VARIABLES_BY_NAME = {v.name: v for v in VARIABLES}


def check(data: bytes) -> str:
    """"" when ``data`` is a state this FMU can restore, else the reason. Restores the kernel
    image into a throw-away controller, so that the kernel's own checks run too."""
    from dobcore.fmu.variables import params_from_values
    from dobcore.fmu.runtime import make_controller  # standard library only (dobcore.controller imports numpy)

    try:
        s = decode(data)
        if s.kernel:
            ctrl = make_controller(params_from_values(s.parameters))
            if not hasattr(ctrl, "set_kernel_state"):
                raise StateFormatError("a kernel image for a controller without one (backend = python)")
            ctrl.set_kernel_state(s.kernel)
    except DobError as exc:
        return str(exc)
    except ValueError as exc:  # the kernel's own refusal
        return f"state blob: kernel image refused: {exc}"
    return ""
