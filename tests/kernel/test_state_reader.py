"""The compiled kernel's state reader (``Kernel.set_state``) and its output safety net.

A state image may come from disk, so the reader checks every field before the kernel uses it:
crafted images (an index out of range, a count over the capacity, NaN in the history, ...) are
refused with a message naming the field and the bound, and a refusal changes nothing (the
kernel continues bit for bit like an untouched twin). Real images are accepted at every sample
of a run and continue bit for bit. A sample whose output would be non-finite although its
inputs are finite (an overflow) is refused as a :class:`~dobcore.errors.NumericalError` naming
the output and undone, so no NaN is ever returned or written with success.

The crafted images address fields by their offsets in the image's layout (adob_image.c, format
version 3: every field 8 bytes little-endian, int64 or float64, the same on every platform, so these
offsets hold on any build); ``test_the_image_layout_is_the_one_these_tests_address`` checks them
against a real image first.
"""
from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from dobcore.kernel.compiled import EXCHANGE_SIZE, CompiledController, kernel_available
from dobcore.controller import Controller
from dobcore.errors import NumericalError
from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS
from dobcore.params import AttractorParams, ControllerParams

pytestmark = pytest.mark.skipif(not kernel_available(), reason="kernel not built (attractor-dob build)")

TS = 0.01
SMALL = AttractorParams(library_size=48, min_library=24)  # compacts every 48 rows
WARMUP = 400  # 373 rows appended: the small library has compacted six times
BIG = 1.7e308
#: finite inputs whose torque is NaN: kp (theta_ref - theta) = +inf, kd (omega_ref - omega) = -inf
OVERFLOW_TAU1 = [-BIG, 0.0, BIG, 0.0]
#: finite inputs whose estimate of axis 2 overflows: Jn2 (omega2 - omega2_prev) / Ts = inf
OVERFLOW_DEST2 = [0.0, 0.0, 0.0, BIG]


def params0(**kw) -> ControllerParams:
    """Parameters with output_delay = 0: the images these tests address have neither the delay line
    nor the detector of output_delay = auto (tests/test_delay_detection.py crafts those)."""
    return ControllerParams(output_delay=0, **kw)


def measurements(n: int) -> list[list[float]]:
    t = np.arange(n) * TS
    w1, w2 = 2 * np.pi * 0.7, 2 * np.pi * 0.45
    th1 = 0.3 * np.sin(w1 * t) + 0.01 * np.sin(2 * np.pi * 3.1 * t)
    th2 = np.sin(w2 * t)
    return np.column_stack([th1, th2, 0.3 * w1 * np.cos(w1 * t), w2 * np.cos(w2 * t)]).tolist()


ROWS = measurements(WARMUP + 300)


def bits(out) -> bytes:
    """The outputs of a sample as raw bytes: equal means bit for bit."""
    return struct.pack("8d?", *dataclasses.astuple(out))


def twins(params: ControllerParams, n: int = WARMUP):
    """Two controllers that have seen the same n samples."""
    a, b = CompiledController(params), CompiledController(params)
    for row in ROWS[:n]:
        a.sample(*row)
        b.sample(*row)
    return a, b


def assert_continue_alike(a, b, rows=ROWS[WARMUP:WARMUP + 200]):
    for row in rows:
        assert bits(a.sample(*row)) == bits(b.sample(*row))


class Image:
    """A state image with named access to the fields the tests craft. Offsets as in adob_image.c's
    layout (every field 8 bytes, little-endian: "<q" int64, "<d" float64): the header (magic, then
    7 int64), the controller block (k; 2 observers of d_hat, omega_prev, u_prev, Jn_prev, started;
    ref_prev[2]; ref_prev_set[2]), then per actuated axis the predictor block and the attractor's
    arrays rows (2 cap x (q + 1)), sq (2 cap), hist (2 H) as float64 and tracked (N) as int64."""

    HEADER = struct.Struct("<Q7q")
    CTRL = {"k": (0, "q"), "d_hat": (8, "d"), "omega_prev": (16, "d"), "u_prev": (24, "d"),
            "Jn_prev": (32, "d"), "started": (40, "q")}  # + 40 per axis for the observer fields
    PRED = {"last": (0, "d"), "has_last": (8, "q"), "count": (16, "q"), "start": (24, "q"),
            "end": (32, "q"), "head": (40, "q"), "seen": (48, "q"), "has_tracked": (56, "q"),
            "countdown": (64, "q"), "radius2": (72, "d"), "mean": (80, "d"), "m2": (88, "d"),
            "ready": (96, "q"), "gated": (104, "q"),
            # the evidence blend: C, V, w, d_prev, s_prev, r_prev, r2_prev, started
            "blend_C": (112, "d"), "blend_V": (120, "d"), "blend_w": (128, "d"),
            "blend_d_prev": (136, "d"), "blend_s_prev": (144, "d"), "blend_r_prev": (152, "d"),
            "blend_r2_prev": (160, "d"), "blend_started": (168, "q")}

    def __init__(self, data: bytes):
        self.data = bytearray(data)
        (self.magic, self.ctrl_size, self.pred_size, self.kind, self.q, self.N, self.cap,
         self.H) = self.HEADER.unpack_from(data)
        self.W = self.q + 1
        self.pred_at = self.HEADER.size + self.ctrl_size  # PredRun of the first actuated axis
        self.rows_at = self.pred_at + self.pred_size
        self.sq_at = self.rows_at + 8 * 2 * self.cap * self.W
        self.hist_at = self.sq_at + 8 * 2 * self.cap
        self.tracked_at = self.hist_at + 8 * 2 * self.H

    def _at(self, off: int, fmt: str, value=None):
        if value is None:
            return struct.unpack_from("<" + fmt, self.data, off)[0]
        struct.pack_into("<" + fmt, self.data, off, value)
        return None

    def ctrl(self, name: str, value=None, axis: int = 0):
        off, fmt = self.CTRL[name]
        return self._at(self.HEADER.size + off + (40 * axis if name != "k" else 0), fmt, value)

    def pred(self, name: str, value=None):
        off, fmt = self.PRED[name]
        return self._at(self.pred_at + off, fmt, value)

    def row(self, pos: int, col: int, value=None):
        return self._at(self.rows_at + 8 * (pos * self.W + col), "d", value)

    def sq(self, pos: int, value=None):
        return self._at(self.sq_at + 8 * pos, "d", value)

    def hist(self, j: int, value=None):
        return self._at(self.hist_at + 8 * j, "d", value)

    def tracked(self, j: int, value=None):
        return self._at(self.tracked_at + 8 * j, "q", value)

    def header(self, field: int, value: int) -> None:
        struct.pack_into("<q", self.data, 8 * field, value)

    def bytes(self) -> bytes:
        return bytes(self.data)


def test_the_image_layout_is_the_one_these_tests_address():
    c, _ = twins(params0(attractor=SMALL))
    im = Image(c._kernel.state())
    assert (im.ctrl_size, im.pred_size, im.q, im.N, im.cap) == (120, 176, 3, 16, 48)
    assert im.magic == 0x41444F424B320004  # "ADOBK2", image format version 4
    assert im.ctrl("k") == im.pred("seen") == c.k == WARMUP
    count, kept = c.library_count(0)
    assert (im.pred("count"), im.pred("end") - im.pred("start")) == (count, kept)
    assert count > 2 * im.cap  # compacted
    assert im.pred("has_tracked") == im.pred("ready") == 1 and im.ctrl("started") == 1
    assert im.tracked_at + 8 * im.N == len(im.data)
    assert all(im.pred("start") <= im.tracked(j) < im.pred("end") for j in range(im.N))
    pos = im.pred("end") - 1
    assert im.sq(pos) == sum(im.row(pos, c) * im.row(pos, c) for c in range(im.q))
    assert im.hist(3) == im.hist(3 + im.H)
    # the evidence blend's fields are the Python controller's after the same samples
    ref = Controller(params0(attractor=SMALL, backend="python"))
    for row in ROWS[:WARMUP]:
        last = ref.sample(*row)
    b = ref.blends[0]
    assert im.pred("blend_started") == 1 and im.pred("blend_d_prev") == last.d_est1
    for name in ("C", "V", "w", "s_prev", "r_prev"):
        want = getattr(b, name) if name in "CVw" else getattr(b, "_" + name)
        assert im.pred("blend_" + name) == pytest.approx(want, rel=1e-9, abs=1e-12), name
    assert 0.0 <= im.pred("blend_w") <= 1.0 and im.pred("blend_r2_prev") == 0.0


CONFIGS = {
    "tracking": dict(attractor=SMALL, actuated2=True),
    "exact": dict(attractor=dataclasses.replace(SMALL, search="exact", q=2, N=6)),
    "q1": dict(attractor=AttractorParams(q=1, N=4, library_size=20, min_library=10)),
    "reseed every sample": dict(attractor=dataclasses.replace(SMALL, reseed_every=1)),
    "literal": dict(predictor="attractor_literal",
                    attractor=dataclasses.replace(SMALL, N=8, library_size=60)),
    "axis 2 only, input reference": dict(actuated1=False, actuated2=True, ref_source="input",
                                         attractor=SMALL),
    "linear": dict(predictor="linear", actuated2=True),
    "estimate": dict(predictor="estimate"),
    "none": dict(predictor="none"),
}


@pytest.mark.parametrize("config", list(CONFIGS))
def test_every_state_of_a_run_is_accepted_and_continues_bit_for_bit(config):
    """From the state after reset through filling, switching on and many compactions: each
    image, restored into another kernel, continues exactly as the original."""
    p = params0(**CONFIGS[config])
    a, b = CompiledController(p), CompiledController(p)
    for k, row in enumerate(ROWS[:WARMUP + 100]):
        b._kernel.set_state(a._kernel.state())
        ref = [0.1 * row[0], 0.2 * row[1]]
        assert bits(a.sample(*row, *ref)) == bits(b.sample(*row, *ref)), k
    assert a._kernel.state() == b._kernel.state()


def _craft(name: str, im: Image):
    """Apply crafted mutation ``name`` to ``im``; returns the message the reader must give."""
    cap, H = im.cap, im.H
    start, end, seen = im.pred("start"), im.pred("end"), im.pred("seen")
    if name == "library end out of range":
        im.pred("end", 70000)
        return f"axis 1 library end 70000 is outside 0..{2 * cap}"
    if name == "history head out of range":
        im.pred("head", -1)
        return f"axis 1 history head -1 is outside 0..{H - 1}"
    if name == "tracked neighbour out of range":
        im.tracked(3, 10 ** 6)
        return f"axis 1 tracked neighbour 3 position 1000000 is outside {start}..{end - 1}"
    if name == "tracked neighbour outside the valid rows":
        im.tracked(0, start - 1)  # inside the storage, but a stale row
        return f"axis 1 tracked neighbour 0 position {start - 1} is outside {start}..{end - 1}"
    if name == "rows kept over capacity":
        im.pred("start", end - cap - 1)
        return f"axis 1 library rows kept {cap + 1} \\(end - start\\) exceed the capacity {cap}"
    if name == "rows appended over samples seen":
        im.pred("count", 2 ** 40)
        return f"axis 1 library rows appended {2 ** 40} is outside 0..{seen}"
    if name == "library counters inconsistent":
        im.pred("start", start - 1)
        im.pred("end", end - 1)
        return "axis 1 history head, library rows appended, start, end = .* do not follow from"
    if name == "samples seen not k":
        im.pred("seen", seen - 1)
        return f"axis 1 samples seen {seen - 1} is not {seen}"
    if name == "NaN in the history":
        im.hist(5, math.nan)
        return "axis 1 history value 5 nan is not finite"
    if name == "history mirror differs":
        im.hist(5 + H, im.hist(5) + 1.0)
        return "axis 1 history value 5 differs from its mirror"
    if name == "inf in a library row":
        im.row(start + 7, 1, math.inf)
        return f"axis 1 library row {start + 7} column 1 inf is not finite"
    if name == "squared norm inconsistent":
        im.sq(start, im.sq(start) * 2 + 1)
        return f"axis 1 library squared norm .* of row {start} is not the"
    if name == "NaN in the observer":
        im.ctrl("d_hat", math.nan)
        return "axis 1 observer d_hat nan is not finite"
    if name == "torque over the limit":
        im.ctrl("u_prev", 31.0)
        return "axis 1 observer u_prev 31 is outside -30..30"
    if name == "re-seed countdown out of range":
        im.pred("countdown", -2 ** 63)
        return f"axis 1 re-seed countdown {-2 ** 63} is outside 1..50"
    if name == "ready flag inconsistent":
        im.pred("ready", 0)
        return "axis 1 predictor ready 0 is not 1"
    if name == "negative sample counter":
        im.ctrl("k", -1)
        return "sample counter k -1 is outside 0..9007199254740992"
    if name == "header q":
        im.header(4, 4)
        return "header q 4 is not this kernel's 3 \\(the state was saved by a kernel of other parameters"
    if name == "blend weight out of range":
        im.pred("blend_w", 1.5)
        return "axis 1 evidence blend weight 1.5 is not within 0..1"
    if name == "NaN in the blend's last estimate":
        im.pred("blend_d_prev", math.nan)
        return "axis 1 evidence blend last estimate nan is not finite"
    if name == "blend not started":
        im.pred("blend_started", 0)
        return "axis 1 evidence blend started 0 is not 1"
    if name == "two-step increment without a two-step fit":
        im.pred("blend_r2_prev", 0.5)
        return "axis 1 evidence blend two-step increment 0.5 is not 0"
    if name == "older image version":
        struct.pack_into("<Q", im.data, 0, 0x41444F424B320003)  # version 3: before output_delay = auto
        return "format version 3 is not supported: this kernel reads version 4"
    if name == "truncated":
        del im.data[-8:]
        return f"{len(im.data)} bytes is not the {len(im.data) + 8} bytes"
    raise AssertionError(name)


CRAFTED = ["library end out of range", "history head out of range",
           "tracked neighbour out of range", "tracked neighbour outside the valid rows",
           "rows kept over capacity", "rows appended over samples seen",
           "library counters inconsistent", "samples seen not k", "NaN in the history",
           "history mirror differs", "inf in a library row", "squared norm inconsistent",
           "NaN in the observer", "torque over the limit", "re-seed countdown out of range",
           "ready flag inconsistent", "negative sample counter", "header q", "truncated",
           "blend weight out of range", "NaN in the blend's last estimate", "blend not started",
           "two-step increment without a two-step fit", "older image version"]


@pytest.mark.parametrize("name", CRAFTED)
def test_a_crafted_image_is_refused_naming_the_field_and_changes_nothing(name):
    a, twin = twins(params0(attractor=SMALL))
    before = a._kernel.state()
    im = Image(before)
    message = _craft(name, im)
    with pytest.raises(ValueError, match="^state image: " + message):
        a._kernel.set_state(im.bytes())
    assert a._kernel.state() == before
    assert_continue_alike(a, twin)


def test_a_linear_predictor_image_is_checked_too():
    a, twin = twins(params0(predictor="linear"))
    im = Image(a._kernel.state())
    im.pred("has_last", 0)
    with pytest.raises(ValueError, match="axis 1 linear predictor has_last 0 is not 1"):
        a._kernel.set_state(im.bytes())
    im = Image(a._kernel.state())
    im.pred("last", math.inf)
    with pytest.raises(ValueError, match="axis 1 linear predictor last inf is not finite"):
        a._kernel.set_state(im.bytes())
    im = Image(a._kernel.state())
    im.pred("count", 1)  # an attractor field, unused by this kind
    with pytest.raises(ValueError, match="attractor predictor fields are not 0"):
        a._kernel.set_state(im.bytes())
    assert_continue_alike(a, twin)


def test_statistics_may_hold_non_finite_values_once_running():
    """mean, m2 and radius2 can overflow legitimately (huge but finite estimates), so the reader
    accepts any value there once the predictor runs; the kernel stays memory-safe and never
    returns a non-finite output with success."""
    a, _ = twins(params0(attractor=SMALL))
    im = Image(a._kernel.state())
    for name in ("mean", "m2", "radius2"):
        im.pred(name, math.nan)
    a._kernel.set_state(im.bytes())
    for row in ROWS[WARMUP:WARMUP + 100]:
        out = a.sample(*row)
        assert all(math.isfinite(v) for v in dataclasses.astuple(out)[:8])


OVERFLOWS = [(OVERFLOW_TAU1, "tau1"), (OVERFLOW_DEST2, "d_est2")]


@pytest.mark.parametrize("inputs,output", OVERFLOWS, ids=[o for _, o in OVERFLOWS])
def test_a_non_finite_output_is_a_numerical_error_and_the_sample_is_undone(inputs, output):
    a, twin = twins(params0(attractor=SMALL))
    before = a._kernel.state()
    with pytest.raises(NumericalError, match=f"^output {output} became non-finite at sample "
                                             f"{WARMUP} \\(t = 4 s\\) although every input"):
        a.sample(*inputs)
    code = -(len(EXCHANGE_INPUTS) + EXCHANGE_OUTPUTS.index(output) + 1)
    with pytest.raises(ValueError, match=f"output {output} came out non-finite") as e:
        a._kernel.sample(*inputs, 0.0, 0.0)
    assert e.value.args[1] == code
    buf = np.zeros(EXCHANGE_SIZE)
    buf[:4] = inputs
    buf[6:] = 7.0  # what the buffer held before: a failed sample writes nothing
    assert a._kernel.run(buf, 3) == code
    assert list(buf[6:]) == [7.0] * 9
    with pytest.raises(NumericalError, match=output):
        a.run(buf, 3)
    assert a.k == WARMUP and a._kernel.state() == before
    assert_continue_alike(a, twin)


def test_run_stops_at_the_failing_sample_keeping_the_ones_before():
    """The same inputs for each sample of a run: in the first, a_ref = kp e + kd (ref' - omega)
    = -inf + -inf (ref' = (ref - ref_prev) / Ts = -inf) saturates the torque, every output finite;
    in the second ref' = 0 and kd (0 - omega) = +inf, so a_ref = -inf + inf is NaN."""
    a, twin = twins(params0(predictor="estimate", ref_source="input", kd1=1000.0))
    buf = np.zeros(EXCHANGE_SIZE)
    buf[:6] = [BIG, 0.0, -1e306, 0.0, -BIG, 0.0]
    twin_buf = buf.copy()
    assert twin.run(twin_buf, 1) == 1 and twin_buf[6] == -30.0  # tau1 at its limit
    with pytest.raises(NumericalError, match=f"output tau1 became non-finite at sample {WARMUP + 1} "):
        a.run(buf, 3)
    assert a.k == twin.k == WARMUP + 1
    assert buf.tobytes() == twin_buf.tobytes()  # the outputs of the sample that succeeded
    assert a._kernel.state() == twin._kernel.state()


def test_a_huge_but_finite_filter_state_overflows_into_a_numerical_error():
    """A state with d_hat and the linear predictor's last value near the largest float is
    accepted (finite); its next prediction 2 d - last overflows and is refused as d_fb1."""
    a, _ = twins(params0(predictor="linear"))
    im = Image(a._kernel.state())
    im.ctrl("d_hat", BIG)
    im.pred("last", -BIG)
    a._kernel.set_state(im.bytes())
    buf = np.zeros(EXCHANGE_SIZE)
    buf[:4] = ROWS[WARMUP]
    with pytest.raises(NumericalError, match=f"^output d_fb1 became non-finite at sample {WARMUP} "):
        a.run(buf, 1)
    assert not buf[6:].any()  # nothing written
    assert a._kernel.state() == im.bytes()


def test_undoing_a_sample_that_compacted_the_library():
    """A failed sample that compacts the storage is undone too: it continues like the twin and
    its image is valid; only the stale half of the storage below start kept the moved copy."""
    cap, H = SMALL.library_size, 28
    n = 2 * cap + H - 1  # rows appended = 2 cap: the storage is full, the next append compacts
    a, twin = twins(params0(attractor=SMALL), n)
    im_before = Image(a._kernel.state())
    assert im_before.pred("end") == 2 * cap
    with pytest.raises(NumericalError, match="tau1"):
        a.sample(*OVERFLOW_TAU1)
    after = a._kernel.state()
    CompiledController(params0(attractor=SMALL))._kernel.set_state(after)
    differ = np.flatnonzero(np.frombuffer(after, np.uint8) != np.frombuffer(im_before.bytes(), np.uint8))
    lower_rows = range(im_before.rows_at, im_before.rows_at + 8 * cap * im_before.W)
    lower_sq = range(im_before.sq_at, im_before.sq_at + 8 * cap)
    assert differ.size and all(i in lower_rows or i in lower_sq for i in differ)
    assert_continue_alike(a, twin, ROWS[n:n + 300])


def test_the_kernel_names_its_outputs_as_the_exchange_layout():
    from dobcore.kernel.compiled import _ckernel

    assert _ckernel.OUTPUT_NAMES == EXCHANGE_OUTPUTS
    assert issubclass(_ckernel.SampleError, ValueError)


def test_a_nominal_inertia_that_can_overflow_is_refused_by_the_kernel():
    """Jn + |Jn_cos| beyond the largest float passes the parameter validation (|Jn_cos| < Jn)
    but would carry an infinite Jn_prev; the kernel refuses it."""
    with pytest.raises(ValueError, match="nominal inertia of axis 1"):
        CompiledController(params0(Jn1=1.5e308, Jn1_cos=1.4e308))
