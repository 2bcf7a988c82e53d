"""Drive every path of the compiled kernel once: each predictor kind, the attractor variants
(searches, solvers, expansions, q from 1 to the kernel's limit 32, a library small enough to be
compacted many times, no ridge), both entry points (sample, run), pickling mid-run, a
non-finite input and reset. Run by tests/test_kernel_sanitizers.py with the kernel built with
AddressSanitizer and UBSan: argv[1] is the folder holding that build's ``dobcore`` package.
Prints one "ok" line per configuration."""
import dataclasses
import math
import pickle
import sys

sys.path.insert(0, sys.argv[1])
import numpy as np  # noqa: E402

import dobcore.compiled as C  # noqa: E402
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
            {"ridge": 0.0, "solver": "lstsq"}]
for kind in ("none", "estimate", "linear", "attractor", "attractor_literal"):
    for v in (variants if kind == "attractor" else [{}]):
        p = ControllerParams(predictor=kind, actuated2=True,
                             attractor=dataclasses.replace(AttractorParams(), **v))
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
        c.reset()
        assert c.k == 0
        print("ok", kind, v)
