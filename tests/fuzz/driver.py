"""Fuzz driver: runs a numbered range of fuzz cases of one kind on one FMU, one JSON line per finished case.

    python tests/fuzz/driver.py --fmu-file dist/AttractorDOB.fmu --kind state --start 0 --stop 500 \
        [--seed 1] [--marker /tmp/x/marker] [--trace-file /tmp/x/trace] [--foreign-blob FILE] [--call-limit 3]
    python tests/fuzz/driver.py --fmu-file dist/DoublePendulum.fmu --export-blob FILE

The FMU is extracted once into a temporary folder and loaded once (fmpy FMU2Slave). Two instances are kept,
one created with loggingOn = True and one with loggingOn = False; case n runs on instance n % 2 (so every kind
is exercised with logging off too). Before the first case the driver computes the reference: a fresh instance,
the clean run (fmi2SetupExperiment(0) / fmi2EnterInitializationMode / fmi2ExitInitializationMode with default
parameters, then 50 x [fmi2SetReal of fixed inputs, fmi2DoStep(k * 0.01, 0.01), fmi2GetReal/Boolean of every
output]); it prints ``{"event": "ready", "reference": <sha256>, ...}``.

After every case: stored FMU states are freed, the marker file must not exist, and the instance must be
usable -- fmi2Reset (or, if the case freed or lost the instance, a new one) and the clean run give exactly
the reference bytes; then fmi2Reset again, ready for the next case. The case's line::

    {"event": "case", "case": n, "kind": ..., "variant": ..., "calls": .., "accepted": .., "refused": ..,
     "fatal": .., "failures": [{"type": ..., ...}], "ms": ..}

Every call is made under a per-call time limit (setitimer; SIGALRM left at its default action, so a hang ends
the process with -SIGALRM) and is written to the trace file before it is made, so the parent can name the
call in progress after a crash or hang. Cases are deterministic: case n uses
numpy.random.default_rng([seed, fmu, kind, n]).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import sys
import tempfile
import time
import traceback
from ctypes import c_double, c_int, c_uint
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

from fuzz_cases import CASE_FUNCTIONS, CLEAN_H, CLEAN_STEPS, KINDS, PROFILES, Case, marker_pickles  # noqa: E402
from fuzz_host import OK, WARNING, Host, Recorder, extract, read_model_description  # noqa: E402

FMU_IDS = {"plant": 1, "controller": 2, "native": 3}
IDENT_TO_KEY = {"DoublePendulum": "plant", "AttractorDOB": "controller", "AttractorDOB_native": "native"}


def emit(obj) -> None:
    sys.stdout.write(json.dumps(obj, separators=(",", ":"), default=repr) + "\n")
    sys.stdout.flush()


class Session:
    def __init__(self, fmu_file: Path, call_limit: float, trace_file: str | None, marker: str,
                 foreign_blob: str | None, workdir: Path):
        self.info = read_model_description(fmu_file)
        self.key = IDENT_TO_KEY.get(self.info.ident, self.info.ident)
        self.profile = PROFILES[self.key]
        unzipped = extract(fmu_file, workdir / "unzipped")
        trace_fd = os.open(trace_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644) if trace_file else None
        self.trace_fd = trace_fd
        self.host = Host(self.info, unzipped, call_limit, trace_fd)
        self.call_limit = call_limit
        self.names = {v.vr: v.name for v in self.info.variables}
        self.real_outputs = [v.vr for v in self.info.of(type="Real", causality="output")]
        self.bool_outputs = [v.vr for v in self.info.of(type="Boolean", causality="output")]
        self.marker = marker
        self.marker_pickles = marker_pickles(marker)
        self.foreign_blob = Path(foreign_blob).read_bytes() if foreign_blob and Path(foreign_blob).is_file() else None
        self.real_blobs = None
        by = self.info.by_name
        ins = self.profile.clean_inputs
        self._in_vr = (c_uint * len(ins))(*[by[k].vr for k in ins])
        self._in_val = (c_double * len(ins))(*ins.values())
        self._n_in = len(ins)
        self._out_vr = (c_uint * len(self.real_outputs))(*self.real_outputs)
        self._out = (c_double * len(self.real_outputs))()
        self._bout_vr = (c_uint * max(len(self.bool_outputs), 1))(*self.bool_outputs)
        self._bout = (c_int * max(len(self.bool_outputs), 1))()
        self.reference: bytes | None = None

    def trace(self, line: str) -> None:
        self.host.trace(line)

    def restart_trace(self, line: str) -> None:
        if self.trace_fd is not None:
            try:  # a regular file holds the current case only; a pipe or terminal gets everything
                os.ftruncate(self.trace_fd, 0)
                os.lseek(self.trace_fd, 0, os.SEEK_SET)
            except OSError:
                pass
            self.host.trace(line)

    # -- the clean run ---------------------------------------------------------------------------------------
    def clean_run(self, inst) -> tuple[bytes | None, str]:
        """(output bytes, "") or (None, what went wrong). Calls are made (and checked) but not traced."""
        host = self.host
        host.tracing = False
        self.trace("clean run: setup/enter/exit, 50 x (setReal inputs, doStep, getReal outputs)")
        out = bytearray()
        try:
            for name, args in (("fmi2SetupExperiment", (0, 0.0, 0.0, 0, 0.0)), ("fmi2EnterInitializationMode", ()),
                               ("fmi2ExitInitializationMode", ())):
                r, msgs = inst.call_m(name, *args)
                if r != OK:
                    return None, f"clean run: {name} returned {r} ({_first(msgs)})"
            nb = len(self.bool_outputs)
            for k in range(CLEAN_STEPS):
                r, msgs = inst.call_m("fmi2SetReal", self._in_vr, self._n_in, self._in_val)
                if r != OK:
                    return None, f"clean run: fmi2SetReal(inputs) at step {k} returned {r} ({_first(msgs)})"
                r, msgs = inst.call_m("fmi2DoStep", k * CLEAN_H, CLEAN_H, 1)
                if r != OK:
                    return None, f"clean run: fmi2DoStep({k * CLEAN_H!r}, {CLEAN_H}) returned {r} ({_first(msgs)})"
                r, msgs = inst.call_m("fmi2GetReal", self._out_vr, len(self.real_outputs), self._out)
                if r != OK:
                    return None, f"clean run: fmi2GetReal(outputs) at step {k} returned {r} ({_first(msgs)})"
                out += bytes(self._out)
                if nb:
                    r, msgs = inst.call_m("fmi2GetBoolean", self._bout_vr, nb, self._bout)
                    if r != OK:
                        return None, f"clean run: fmi2GetBoolean(outputs) at step {k} returned {r} ({_first(msgs)})"
                    out += bytes(self._bout)
            return bytes(out), ""
        finally:
            host.tracing = True

    def compare(self, got: bytes) -> str:
        ref = self.reference
        if got == ref:
            return ""
        nr, nb = len(self.real_outputs), len(self.bool_outputs)
        row = 8 * nr + 4 * nb
        for k in range(CLEAN_STEPS):
            a, b = ref[k * row:(k + 1) * row], got[k * row:(k + 1) * row]
            if a != b:
                ra = np.frombuffer(a[:8 * nr], dtype="<f8")
                rb = np.frombuffer(b[:8 * nr], dtype="<f8")
                diff = [f"{self.names[vr]}: {rb[j]!r} instead of {ra[j]!r}"
                        for j, vr in enumerate(self.real_outputs) if a[8 * j:8 * j + 8] != b[8 * j:8 * j + 8]]
                if not diff:
                    diff = ["a Boolean output differs"]
                return f"clean run differs from a fresh instance's at step {k + 1}: " + "; ".join(diff[:4])
        return "clean run differs from a fresh instance's (length)"

    def new_instance(self, logging_on: bool):
        return self.host.instantiate(name=b"fuzz" + (b"_log" if logging_on else b"_quiet"), logging_on=int(logging_on))


def _first(msgs) -> str:
    return msgs[0][2][:200] if msgs else "no message"


# ---------------------------------------------------------------------------------------------------------------
# one case
# ---------------------------------------------------------------------------------------------------------------

def usability(session: Session, case: Case, logging_on: bool):
    """fmi2Reset (or a new instance) + clean run == reference; then fmi2Reset. Returns the instance for the
    next case (None: none could be made). Failures go to the case's recorder."""
    host = session.host
    rec = host.recorder
    scratch = Recorder()
    host.recorder = scratch
    inst = case.inst
    try:
        how = "fmi2Reset"
        if inst is None or not inst.usable:
            how = "a new instance"
            inst = session.new_instance(logging_on)
            if inst is None:
                rec.fail("not_usable", detail="fmi2Instantiate with correct arguments returned NULL")
                return None
        else:
            r = inst.reset()
            if r != OK:
                rec.fail("not_usable", detail=f"fmi2Reset after the case returned {r}")
                inst.free()
                how = "a new instance (fmi2Reset failed)"
                inst = session.new_instance(logging_on)
                if inst is None:
                    rec.fail("not_usable", detail="fmi2Instantiate with correct arguments returned NULL")
                    return None
        got, err = session.clean_run(inst)
        if err or got != session.reference:
            rec.fail("not_usable", detail=f"after {how}: " + (err or session.compare(got)))
            inst.free()
            inst = session.new_instance(logging_on)
            if inst is None:
                return None
            return inst
        if inst.reset() != OK:
            rec.fail("not_usable", detail="fmi2Reset after the clean run failed")
            inst.free()
            return session.new_instance(logging_on)
        if inst.logging_on != logging_on:  # the case made its own instance: keep instance n % 2's loggingOn
            inst.free()
            return session.new_instance(logging_on)
        return inst
    finally:
        for f in scratch.failures:
            rec.fail(f["type"], **{k: v for k, v in f.items() if k != "type"}, during="usability check")
        host.recorder = rec


def run_case(session: Session, kind: str, seed: int, n: int, pool: list) -> dict:
    host = session.host
    slot = n % 2
    logging_on = slot == 0
    rng = np.random.default_rng([seed, FMU_IDS.get(session.key, 9), KINDS.index(kind), n])
    session.restart_trace(f"case {n} ({kind}, loggingOn={logging_on})")
    rec = host.recorder = Recorder()
    t0 = time.perf_counter()
    inst = pool[slot]
    if inst is None or not inst.usable:
        inst = session.new_instance(logging_on)
        if inst is None:
            rec.fail("not_usable", detail="fmi2Instantiate with correct arguments returned NULL")
    case = Case(session, inst, rng, n)
    if inst is not None:
        try:
            CASE_FUNCTIONS[kind](case)
        except Exception:  # a bug of the suite, reported as such
            rec.fail("driver_error", detail=traceback.format_exc()[-1500:])
        if case.inst is not None and case.inst.usable:
            case.inst.free_states()
    if os.path.exists(session.marker):
        rec.fail("marker_file", detail=f"{session.marker} was created (a pickle in a state blob was executed)")
        try:
            os.unlink(session.marker)
        except OSError:
            pass
    pool[slot] = usability(session, case, logging_on)
    return {"event": "case", "case": n, "kind": kind, "variant": case.variant, "loggingOn": logging_on,
            "calls": rec.calls, "accepted": rec.accepted, "refused": rec.refused, "fatal": rec.fatal,
            "failures": rec.failures, "ms": round(1e3 * (time.perf_counter() - t0), 3)}


# ---------------------------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------------------------

def export_blob(session: Session, path: Path) -> int:
    inst = session.new_instance(True)
    if inst is None:
        return 3
    case = Case(session, inst, np.random.default_rng(0), -1)
    if not case.proper_init():
        return 3
    case.steps(5, session.profile.clean_inputs)
    r, st = inst.get_state()
    if r not in (OK, WARNING):
        return 3
    r, blob = inst.serialize(st)
    if blob is None:
        return 3
    path.write_bytes(blob)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu-file", required=True, type=Path)
    ap.add_argument("--kind", choices=KINDS)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--stop", type=int, default=100)
    ap.add_argument("--seed", type=int, default=int(os.environ.get("ATTRACTOR_DOB_FUZZ_SEED", "20240607")))
    ap.add_argument("--call-limit", type=float, default=3.0, help="seconds a single fmi2 call may take")
    ap.add_argument("--setup-limit", type=float, default=120.0, help="seconds the first instantiation may take")
    ap.add_argument("--trace-file", help="file holding the calls of the case in progress")
    ap.add_argument("--marker", help="marker file the crafted pickles would create")
    ap.add_argument("--foreign-blob", help="a serialized state of the other FMU")
    ap.add_argument("--export-blob", type=Path, help="write a real serialized state (after 5 steps) and exit")
    ap.add_argument("--memory-limit-mb", type=int,
                    default=int(os.environ.get("ATTRACTOR_DOB_FUZZ_MEMORY_LIMIT_MB", "4096")),
                    help="address-space limit (RLIMIT_AS), so that a huge allocation fails instead of swapping")
    ap.add_argument("--trace", action="store_true", help="also copy the call trace to stderr")
    args = ap.parse_args(argv)

    if args.memory_limit_mb > 0:
        lim = args.memory_limit_mb << 20
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
    workdir = Path(tempfile.mkdtemp(prefix="adob_fuzz_"))
    marker = args.marker or str(workdir / "marker")
    trace_file = args.trace_file
    if args.trace and not trace_file:
        trace_file = "/dev/stderr"
    session = Session(args.fmu_file, args.call_limit, trace_file, marker, args.foreign_blob, workdir)
    session.host.call_limit = args.setup_limit
    if args.export_blob:
        return export_blob(session, args.export_blob)
    if args.kind is None:
        ap.error("--kind is required")

    # reference: a fresh instance's clean run
    session.restart_trace("setup: fresh instance and reference clean run")
    t0 = time.perf_counter()
    rec = session.host.recorder = Recorder()
    first = session.new_instance(True)
    if first is None:
        emit({"event": "setup_failed", "detail": "fmi2Instantiate returned NULL", "failures": rec.failures})
        return 3
    session.host.call_limit = args.call_limit
    ref, err = session.clean_run(first)
    if ref is None:
        emit({"event": "setup_failed", "detail": err, "failures": rec.failures})
        return 3
    session.reference = ref
    pool = [first, None]
    if first.reset() != OK:
        pool[0] = None
    emit({"event": "ready", "fmu": session.key, "kind": args.kind, "reference": hashlib.sha256(ref).hexdigest(),
          "setup_ms": round(1e3 * (time.perf_counter() - t0), 1), "pid": os.getpid()})
    for n in range(args.start, args.stop):
        emit(run_case(session, args.kind, args.seed, n, pool))
    session.restart_trace("done")
    emit({"event": "done"})
    sys.stdout.flush()
    # leave without finalising anything (a broken FMU must not turn a finished run into a crash at exit)
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
