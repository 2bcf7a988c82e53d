"""Drive every path of the compiled kernel once: each predictor kind, the attractor variants
(searches, solvers, expansions, q from 1 to the kernel's limit 32, a library small enough to be
compacted many times, no ridge, the evidence blend on and off, output_delay 0, 1 and auto), both entry points (sample, run), pickling mid-run, a
non-finite input, a non-finite output (an overflow from finite inputs) and reset. Then the state
reader (Kernel.set_state) on mutated images of real states (see fuzz_state_reader). Run by
tests/kernel/test_kernel_sanitizers.py with the kernel built with AddressSanitizer and UBSan: argv[1] is
the folder holding that build's ``dobcore`` package. Prints one "ok" line per configuration and
a "fuzz total" line with the counts of mutated images tried, refused and accepted."""
import dataclasses
import math
import pickle
import random
import struct
import sys
import time

sys.path.insert(0, sys.argv[1])
import numpy as np  # noqa: E402

import dobcore.kernel.compiled as C  # noqa: E402
from dobcore.errors import NumericalError  # noqa: E402
from dobcore.params import AttractorParams, ControllerParams  # noqa: E402

if not C._ckernel.__file__.startswith(sys.argv[1]):
    raise SystemExit(f"imported the wrong kernel: {C._ckernel.__file__}")
t = np.arange(6000) * 0.01
w1, w2 = 2 * np.pi * 0.7, 2 * np.pi * 0.45
rows = np.column_stack([0.3 * np.sin(w1 * t), np.sin(w2 * t), 0.3 * w1 * np.cos(w1 * t),
                        w2 * np.cos(w2 * t)]).tolist()
variants = [{}, {"search": "exact"}, {"solver": "lstsq"}, {"q": 1, "N": 4}, {"q": 5, "N": 12},
            {"q": 32, "N": 40, "library_size": 500, "min_library": 40, "tau": 0.01},
            {"expansion": "nearest"}, {"library_size": 300, "min_library": 50},
            {"ridge": 0.0, "solver": "lstsq"}, {"blend_time": 0.0}, {"blend_time": 0.02},
            {"output_delay": 1}, {"output_delay": 1, "q": 5, "N": 12, "solver": "lstsq"},
            {"rate_source": "angle"}, {"rate_source": "angle", "output_delay": 1},
            {"output_delay": -1}, {"output_delay": -1, "search": "exact"}]  # -1: auto, the detector
for kind in ("none", "estimate", "linear", "attractor", "attractor_literal"):
    for v in (variants if kind == "attractor" else [{}]):
        att = {k: x for k, x in v.items() if k not in ("output_delay", "rate_source")}  # every delay
        p = ControllerParams(predictor=kind, actuated2=True, output_delay=v.get("output_delay", 0),
                             rate_source=v.get("rate_source", "input"),
                             attractor=dataclasses.replace(AttractorParams(), **att))
        c = C.CompiledController(p)
        buf = np.zeros(C.EXCHANGE_SIZE)
        for k, r in enumerate(rows):
            if k % 2:
                c.sample(*r)
            else:
                buf[:4] = r
                c.run(buf, 1)
            if k == 3000:
                c2 = pickle.loads(pickle.dumps(c))
        for r in rows[:100]:
            c2.sample(*r)
        try:
            c.sample(math.nan, 0, 0, 0)
        except C.InputError:
            pass
        else:
            raise SystemExit("a NaN input was accepted")
        try:  # kp (theta_ref - theta) = +inf and kd (dtheta_ref - omega) = -inf: tau1 is NaN
            c.sample(-1.7e308, 0, 1.7e308, 0)
        except NumericalError:
            pass
        else:
            raise SystemExit("a non-finite output was returned")
        c.reset()
        assert c.k == 0
        print("ok", kind, v)


# -- the state reader on mutated images ------------------------------------------------------
# For each configuration a real state() (the library wrapped and compacted), then mutations of
# it: every 8-byte word overwritten in turn with each extreme value, seeded random truncations,
# extensions and bit flips. Each goes to set_state; a refused one must say "state image:" and
# leave the state as it was; an accepted one runs RUN_AFTER samples (a NumericalError there is
# allowed: the mutated numbers may overflow; a sanitizer report is not).

FUZZ_CONFIGS = [  # (name, predictor, attractor overrides, actuated2)
    ("tracking q=3", "attractor", {"library_size": 48, "min_library": 24}, True),
    ("exact q=2", "attractor", {"search": "exact", "q": 2, "N": 6, "library_size": 40,
                                "min_library": 20}, False),
    ("tracking q=1", "attractor", {"q": 1, "N": 4, "library_size": 20, "min_library": 10}, False),
    ("tracking q=5", "attractor", {"q": 5, "N": 12, "tau": 0.02, "library_size": 60,
                                   "min_library": 30, "solver": "lstsq"}, False),
    ("linear", "linear", {}, True),
    ("estimate by angle", "estimate", {"rate_source": "angle"}, True),
]
WARMUP = 400      # samples before the state is taken: count > 2 x library_size, so compacted
RUN_AFTER = 200   # samples run on an accepted image
EXTREMES = ([struct.pack("<q", v) for v in (0, -1, 2 ** 31, 2 ** 63 - 1, -2 ** 63, 2 ** 40)] +
            [struct.pack("<d", v) for v in (math.nan, math.inf, -math.inf, 1e308)])


def word_overwrites(image: bytes):
    """Every 8-byte word of the image replaced by each extreme value (unchanged ones skipped)."""
    for at in range(0, len(image) - 7, 8):
        for w in EXTREMES:
            if image[at:at + 8] != w:
                yield image[:at] + w + image[at + 8:]


def random_mutations(image: bytes, rng: random.Random, n: int):
    """n seeded mutations: truncations, extensions and flips of 1 to 3 bits."""
    for m in range(n):
        kind = m % 4
        if kind == 0:
            yield image[:rng.randrange(len(image))]
        elif kind == 1:
            yield image + bytes(rng.randrange(1, 16))
        else:
            b = bytearray(image)
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            yield bytes(b)


def run_after(c, buf) -> int:
    """RUN_AFTER samples on an accepted image; returns the number of NumericalErrors."""
    errors = 0
    for r in rows[:RUN_AFTER]:
        buf[:4] = r
        try:
            c.run(buf, 1)
        except NumericalError:
            errors += 1
    return errors


def fuzz_one(c, original: bytes, mutated: bytes, buf, counts) -> None:
    kernel = c._kernel
    counts["cases"] += 1
    try:
        kernel.set_state(mutated)
    except ValueError as exc:
        counts["refused"] += 1
        if not str(exc).startswith("state image:"):
            raise SystemExit(f"a refusal without the reader's message: {exc}")
        if kernel.state() != original:
            raise SystemExit(f"a refused image changed the state ({exc})")
        return
    counts["accepted"] += 1
    counts["numerical"] += run_after(c, buf)
    kernel.set_state(original)


def fuzz_config(name, predictor, overrides, actuated2, rng, totals):
    att = {k: v for k, v in overrides.items() if k != "rate_source"}
    p = ControllerParams(predictor=predictor, actuated2=actuated2, rate_source=overrides.get("rate_source", "input"),
                         attractor=dataclasses.replace(AttractorParams(), **att))
    c = C.CompiledController(p)
    for r in rows[:WARMUP]:
        c.sample(*r)
    if predictor == "attractor" and c.library_count(0)[0] <= 2 * p.attractor.library_size:
        raise SystemExit(f"{name}: the library has not compacted yet")
    original = c._kernel.state()
    c._kernel.set_state(original)  # a real state is accepted
    counts = dict(cases=0, refused=0, accepted=0, numerical=0)
    buf = np.zeros(C.EXCHANGE_SIZE)
    t0 = time.perf_counter()
    for mutated in word_overwrites(original):
        fuzz_one(c, original, mutated, buf, counts)
    for mutated in random_mutations(original, rng, 400):
        fuzz_one(c, original, mutated, buf, counts)
    for key in totals:
        totals[key] += counts[key]
    print(f"ok fuzz {name}: {counts['cases']} images ({len(original)} bytes), "
          f"{counts['refused']} refused, {counts['accepted']} accepted, "
          f"{counts['numerical']} numerical errors in the samples after, "
          f"{time.perf_counter() - t0:.1f} s")


def fuzz_state_reader():
    rng = random.Random(20240607)
    totals = dict(cases=0, refused=0, accepted=0, numerical=0)
    for cfg in FUZZ_CONFIGS:
        fuzz_config(*cfg, rng, totals)
    print("fuzz total: " + " ".join(f"{k}={v}" for k, v in totals.items()))


fuzz_state_reader()
