"""The controller instance's exchange buffer and its hand-over to the FMU's native loader.

The slave keeps its inputs and outputs in one float64 ``array.array`` made by :func:`new_block`:
the values first (layout :data:`dobcore.signals.EXCHANGE_INPUTS` then
:data:`dobcore.signals.EXCHANGE_OUTPUTS`, the one layout the controllers' ``run`` and the C kernel use), then a header that describes them, so that the loader
never has to trust a description it cannot check. While the slave's ``__init__`` runs inside
fmi2Instantiate (or fmi2Reset, which makes a new slave), it :func:`publish`-es the block; right
after the call returns, the loader, in the same thread, calls :func:`take`, which gives two
integers, the block's address and its length in float64. The loader reads the header in that
memory, checks it against its own variable table (``fmu_src/loader/attractor_dob_loader.c``,
``adob_check_exchange``) and from then on answers fmi2SetReal of inputs and fmi2GetReal /
fmi2GetBoolean of the described variables from the values without entering Python. A block it
refuses leaves every call to pythonfmu. The block belongs to the slave and lives as long as it
does (never resized, so its address is fixed); the loader forgets it at fmi2FreeInstance and
fmi2Reset.

Block layout (native byte order; all offsets in bytes, multiples of 8)::

    0                 values: n_values float64 (EXCHANGE_SIZE)
    8 n_values        header: u32 version (EXCHANGE_VERSION), u32 n_values, u32 n_entries,
                      u32 entry size (16); then n_entries entries of
                      u32 value reference, u32 slot (< n_values), u32 kind (1 Real, 2 Boolean),
                      u32 writable (1: an input, whose fmi2SetReal the loader may serve)
    end - 16          trailer: u64 offset of the header, 8 bytes magic EXCHANGE_MAGIC
"""
from __future__ import annotations

import struct
import threading
from array import array

from dobcore.signals import EXCHANGE_SIZE

__all__ = ["publish", "take", "new_block", "block_entries", "EXCHANGE_MAGIC", "EXCHANGE_VERSION",
           "KIND_REAL", "KIND_BOOLEAN"]

EXCHANGE_MAGIC = b"ADOBXCH1"
EXCHANGE_VERSION = 1
KIND_REAL, KIND_BOOLEAN = 1, 2
_HEAD = struct.Struct("=4I")
_ENTRY = struct.Struct("=4I")
_TRAILER = struct.Struct("=Q8s")

_pending: dict[int, tuple[int, int]] = {}


def new_block(entries) -> array:
    """A zeroed exchange block: :data:`EXCHANGE_SIZE` values, then the header describing
    ``entries``, an iterable of (value reference, slot, kind, writable) with kind
    :data:`KIND_REAL` or :data:`KIND_BOOLEAN`."""
    entries = [tuple(int(x) for x in e) for e in entries]
    header = _HEAD.pack(EXCHANGE_VERSION, EXCHANGE_SIZE, len(entries), _ENTRY.size)
    header += b"".join(_ENTRY.pack(*e) for e in entries)
    offset = 8 * EXCHANGE_SIZE
    tail = header + _TRAILER.pack(offset, EXCHANGE_MAGIC)
    assert len(tail) % 8 == 0
    block = array("d", bytes(8 * EXCHANGE_SIZE))
    block.frombytes(tail)
    return block


def block_entries(block: array) -> list[tuple[int, int, int, int]]:
    """The entries a block's header describes (the reading the loader does, in Python, for
    tests): checks the trailer's magic and the header's version and sizes."""
    raw = block.tobytes()
    offset, magic = _TRAILER.unpack_from(raw, len(raw) - _TRAILER.size)
    if magic != EXCHANGE_MAGIC:
        raise ValueError(f"exchange block magic {magic!r} is not {EXCHANGE_MAGIC!r}")
    version, n_values, n_entries, entry_size = _HEAD.unpack_from(raw, offset)
    if (version, entry_size) != (EXCHANGE_VERSION, _ENTRY.size) or offset != 8 * n_values:
        raise ValueError(f"exchange header version {version}, entry size {entry_size}, values "
                         f"{n_values} at offset {offset} is not this layout")
    start = offset + _HEAD.size
    return [_ENTRY.unpack_from(raw, start + i * _ENTRY.size) for i in range(n_entries)]


def publish(block: array) -> None:
    """Offer ``block`` (made by :func:`new_block`) to the loader of the current thread."""
    address, length = block.buffer_info()
    _pending[threading.get_ident()] = (address, length)


def take() -> tuple[int, int]:
    """(address, length in float64) of the block published in this thread since the last
    call, or (0, 0)."""
    return _pending.pop(threading.get_ident(), (0, 0))
