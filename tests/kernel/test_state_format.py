"""The controller FMU's state format (dobcore.fmu.state_format): data only, every field checked."""
from __future__ import annotations

import hashlib
import pickle
import struct

import numpy as np
import pytest

from dobcore.fmu import state_format as sf
from dobcore.fmu.runtime import make_controller
from dobcore.signals import EXCHANGE_SIZE
from dobcore.fmu.variables import PARAMETERS, params_from_values
from dobcore.params import ControllerParams

pytest.importorskip("dobcore._ckernel")


def _params() -> dict:
    return {v.name: v.start for v in PARAMETERS}


@pytest.fixture(scope="module")
def state() -> sf.FmuState:
    ctrl = make_controller(ControllerParams())
    for i in range(400):
        ctrl.sample(0.01 * np.sin(0.1 * i), 0.0, 0.1 * np.cos(0.1 * i), 0.0)
    x = tuple(float(v) for v in np.linspace(-1, 1, EXCHANGE_SIZE))
    return sf.FmuState(3, 0.0, 4.0, x, _params(), ctrl.kernel_state())


def _reseal(blob: bytes) -> bytes:
    """The blob with its checksum recomputed over a (changed) payload."""
    payload = blob[sf.HEADER_SIZE:]
    head = bytearray(blob[:sf.HEADER_SIZE])
    head[16:24] = struct.pack("<Q", len(payload))
    head[40:72] = hashlib.sha256(payload).digest()
    return bytes(head) + payload


def test_round_trip_is_exact(state):
    blob = sf.encode(state)
    assert blob[:8] == b"ADOBSTAT" and sf.decode(blob) == state
    assert sf.encode(sf.decode(blob)) == blob
    assert sf.check(blob) == ""


def test_the_kernel_image_restores_a_controller_that_continues_bit_for_bit(state):
    a = make_controller(params_from_values(state.parameters))
    a.set_kernel_state(state.kernel)
    b = make_controller(params_from_values(sf.decode(sf.encode(state)).parameters))
    b.set_kernel_state(sf.decode(sf.encode(state)).kernel)
    for i in range(300):
        assert a.sample(0.02, 0.0, -0.1, 0.0) == b.sample(0.02, 0.0, -0.1, 0.0)


def test_every_truncation_and_extension_is_refused(state):
    blob = sf.encode(state)
    for n in list(range(0, 200)) + list(range(len(blob) - 200, len(blob))):
        with pytest.raises(sf.StateFormatError):
            sf.decode(blob[:n])
    with pytest.raises(sf.StateFormatError):
        sf.decode(blob + b"\0")


def test_bit_flips_are_refused(state):
    blob = bytearray(sf.encode(state))
    rng = np.random.default_rng(7)
    for pos in rng.integers(0, len(blob), 300):
        bad = bytearray(blob)
        bad[pos] ^= 1 << int(rng.integers(0, 8))
        assert sf.check(bytes(bad)) != "", pos


def test_a_pickle_and_foreign_blobs_are_refused_without_running_code(tmp_path):
    marker = tmp_path / "marker"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    for blob in (pickle.dumps(Evil()), b"DPENDv1\0" + bytes(400), b"", bytes(72)):
        assert "not an AttractorDOB state" in sf.check(blob) or "shorter" in sf.check(blob)
    assert not marker.exists()


@pytest.mark.parametrize("name,value,needle", [
    ("Jn1", 1e308, "Jn1"), ("q", 0, "q"), ("ref_amp1", float("nan"), "ref_amp1"), ("N", 10**9, "N"),
])
def test_a_parameter_out_of_bounds_is_refused_by_name(state, name, value, needle):
    params = dict(state.parameters, **{name: value})
    blob = sf.encode(sf.FmuState(state.phase, state.start, state.time, state.exchange, params, state.kernel))
    why = sf.check(blob)
    assert needle in why and "not allowed" in why, why


def test_non_finite_numbers_and_bad_strings_are_refused(state):
    x = list(state.exchange)
    x[2] = float("inf")
    assert "omega1" in sf.check(sf.encode(sf.FmuState(3, 0.0, 4.0, tuple(x), state.parameters, state.kernel)))
    assert "time" in sf.check(sf.encode(sf.FmuState(3, 0.0, float("nan"), state.exchange, state.parameters,
                                                    state.kernel)))
    blob = bytearray(sf.encode(state))
    raw = b"attractor"
    at = blob.index(struct.pack("<H", len(raw)) + raw)
    blob[at + 2] = 0xFF  # not UTF-8
    assert "UTF-8" in sf.check(_reseal(bytes(blob)))


@pytest.mark.parametrize("old", [1, 2, 3])
def test_a_blob_of_an_older_format_version_is_refused_naming_both_versions(state, old):
    """Version 1 had no evidence blend in its kernel image, version 2 held the image in the native layout of
    the build that wrote it (C structs, ``long``), version 3 had no output_delay = auto (no detector in the
    image, no output_delay_detected): refused, not misread."""
    bad = bytearray(sf.encode(state))
    bad[8:10] = struct.pack("<H", old)
    assert sf.check(bytes(bad)) == (f"state format version {old} is not supported: this FMU reads "
                                    f"version {sf.FORMAT_VERSION}") and sf.FORMAT_VERSION == 4


def test_the_kernel_image_is_little_endian_8_byte_fields(state):
    """The image inside a blob: the kernel's magic ("ADOBK2", image version 4) as a little-endian u64, then
    int64 header fields; its length is a whole number of 8-byte fields. The default output_delay = auto: the
    controller block (120 bytes) with the delay line (32) and the detector (two observers, 80; two axes'
    evidence, 192; decision, switched, switch sample, ratio, fall-back flag and saturation share, 48)."""
    magic, ctrl_size, pred_size = struct.unpack_from("<Q2q", state.kernel)
    assert magic == 0x41444F424B320004 and (ctrl_size, pred_size) == (120 + 32 + 80 + 192 + 48, 176)
    assert len(state.kernel) % 8 == 0


def test_header_fields_are_checked(state):
    blob = sf.encode(state)
    cases = {"version": (8, b"\x09\x00"), "phase": (10, b"\x09"), "flags": (11, b"\x02"),
             "layout": (24, b"\x00" * 16)}
    for what, (off, raw) in cases.items():
        bad = bytearray(blob)
        bad[off:off + len(raw)] = raw
        assert sf.check(bytes(bad)) != "", what
    # phase and kernel image must agree
    assert "kernel image" in sf.check(sf.encode(sf.FmuState(1, 0.0, 0.0, state.exchange, state.parameters,
                                                            state.kernel)))
    assert "kernel image" in sf.check(sf.encode(sf.FmuState(3, 0.0, 0.0, state.exchange, state.parameters, b"")))


def test_a_damaged_kernel_image_is_refused_by_the_kernel(state):
    """NaN written over each word in turn: the words the kernel uses are refused by its own reader."""
    refused = []
    for off in range(0, min(len(state.kernel), 4096), 8):
        img = bytearray(state.kernel)
        img[off:off + 8] = struct.pack("<d", float("nan"))
        why = sf.check(sf.encode(sf.FmuState(3, 0.0, 4.0, state.exchange, state.parameters, bytes(img))))
        if why:
            assert why.startswith("state blob: kernel image refused"), why
            refused.append(off)
    assert len(refused) > 100, refused


def test_the_native_loader_reads_the_format_version_this_module_writes():
    """The loader checks a blob's envelope in C before Python sees it: its version is ours."""
    import re
    from pathlib import Path
    src = (Path(__file__).resolve().parents[2] / "fmu_src" / "loader" / "attractor_dob_loader.c").read_text()
    assert re.search(r"#define ADOB_BLOB_VERSION (\d+)", src).group(1) == str(sf.FORMAT_VERSION)
