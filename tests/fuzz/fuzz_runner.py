"""Runs the fuzz driver in subprocesses and collects what it found.

Each (FMU, kind) range of cases is a group, run in chunks; a chunk runs in one ``driver.py`` subprocess. When
the subprocess dies before the chunk is finished -- a signal (crash), SIGALRM (a call exceeded the per-call
limit: a hang), a kill by this parent (no output for ``stall_limit`` s), or any other exit -- the case in
progress (the one after the last finished case) is recorded as failed with the signal, the last calls from the
trace file and the end of stderr, and a new subprocess continues from the next case. After ``max_restarts``
such restarts in one chunk its remaining cases are recorded as not run (which fails the group too).

Also usable without pytest::

    python tests/fuzz/fuzz_runner.py --fmu-dir dist [--cases 3000] [--seed 1] [--jobs 2] [--report out.json]
"""
from __future__ import annotations

import argparse
import collections
import json
import math
import os
import selectors
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
DRIVER = HERE / "driver.py"
KINDS = ("sequence", "state", "extreme")
FMU_FILES = {"plant": "DoublePendulum.fmu", "controller": "AttractorDOB.fmu", "native": "AttractorDOB-native.fmu"}

#: Default cases per FMU, split evenly over the three kinds (3000 in all; a few seconds per FMU when nothing
#: crashes -- each crash or hang costs the per-call limit and a new driver process).
DEFAULT_CASES = {"plant": 1500, "controller": 1500, "native": 1500}
DEFAULT_SEED = 20240607


@dataclass
class Settings:
    fmu_files: dict                    # key -> Path
    cases_per_fmu: dict = field(default_factory=lambda: dict(DEFAULT_CASES))
    seed: int = DEFAULT_SEED
    jobs: int = max(os.cpu_count() or 1, 1)
    call_limit: float = 2.0            # s a single fmi2 call may take (in the driver)
    stall_limit: float = 90.0          # s without any output before the parent kills the driver
    max_restarts: int = 10             # per chunk
    chunk: int = 1000                  # cases per chunk
    workdir: Path = Path("/tmp")
    fmus: tuple = ("plant", "controller", "native")
    kinds: tuple = KINDS

    @classmethod
    def from_env(cls, fmu_files: dict, workdir: Path) -> "Settings":
        e = os.environ.get
        return cls(fmu_files=fmu_files,
                   cases_per_fmu=_cases(e("ATTRACTOR_DOB_FUZZ_CASES")),
                   seed=int(e("ATTRACTOR_DOB_FUZZ_SEED", DEFAULT_SEED)),
                   jobs=int(e("ATTRACTOR_DOB_FUZZ_JOBS", max(os.cpu_count() or 1, 1))),
                   call_limit=float(e("ATTRACTOR_DOB_FUZZ_CALL_LIMIT", 2.0)),
                   max_restarts=int(e("ATTRACTOR_DOB_FUZZ_MAX_RESTARTS", 10)),
                   workdir=workdir)


def _cases(value) -> dict:
    """ATTRACTOR_DOB_FUZZ_CASES / --cases: one number (cases per FMU) or the defaults."""
    if value in (None, ""):
        return dict(DEFAULT_CASES)
    return {k: int(value) for k in DEFAULT_CASES}


@dataclass
class Chunk:
    fmu: str
    kind: str
    start: int
    stop: int
    records: list = field(default_factory=list)
    references: set = field(default_factory=set)
    group_failures: list = field(default_factory=list)
    restarts: int = 0
    not_run: int = 0
    seconds: float = 0.0


def _env() -> dict:
    env = dict(os.environ)
    env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONFAULTHANDLER="1",
               PYTHONHASHSEED="0")
    return env


def _tail(path: Path, n: int, offset: int = 0) -> list[str]:
    """The last n lines of ``path`` written after byte ``offset``."""
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            return f.read().decode("utf-8", "replace").splitlines()[-n:]
    except OSError:
        return []


def _signame(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def repro(s: Settings, fmu: str, kind: str, n: int) -> str:
    return (f"python {DRIVER.relative_to(REPO)} --fmu-file {s.fmu_files[fmu]} --kind {kind} --seed {s.seed} "
            f"--start {n} --stop {n + 1} --trace")


def run_chunk(s: Settings, ch: Chunk, foreign_blob: Path | None) -> Chunk:
    t_start = time.monotonic()
    tag = f"{ch.fmu}-{ch.kind}-{ch.start}"
    trace = s.workdir / f"trace-{tag}.txt"
    marker = s.workdir / f"marker-{tag}"
    err_path = s.workdir / f"stderr-{tag}.txt"
    nxt = ch.start
    setup_crashes = 0
    while nxt < ch.stop:
        cmd = [sys.executable, str(DRIVER), "--fmu-file", str(s.fmu_files[ch.fmu]), "--kind", ch.kind,
               "--start", str(nxt), "--stop", str(ch.stop), "--seed", str(s.seed), "--call-limit", str(s.call_limit),
               "--trace-file", str(trace), "--marker", str(marker)]
        if foreign_blob is not None:
            cmd += ["--foreign-blob", str(foreign_blob)]
        with open(err_path, "ab") as err:
            err_offset = err.tell()
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, env=_env(), start_new_session=True,
                                    cwd=str(REPO))
        ready = done = stalled = False
        setup_failed = None
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        buf = b""
        last = time.monotonic()
        while True:
            events = sel.select(timeout=1.0)
            if events:
                data = os.read(proc.stdout.fileno(), 65536)
                if not data:
                    break
                last = time.monotonic()
                buf += data
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    if not line.strip():
                        continue
                    try:
                        ev = json.loads(line)
                    except ValueError:
                        continue  # something the FMU printed to stdout
                    kind = ev.get("event")
                    if kind == "case":
                        ch.records.append(ev)
                        nxt = ev["case"] + 1
                    elif kind == "ready":
                        ready = True
                        setup_crashes = 0
                        ch.references.add(ev["reference"])
                    elif kind == "setup_failed":
                        setup_failed = ev
                    elif kind == "done":
                        done = True
            elif time.monotonic() - last > s.stall_limit:
                stalled = True
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                break
        sel.close()
        proc.stdout.close()
        rc = proc.wait()
        if done and nxt >= ch.stop:
            break
        if nxt >= ch.stop:  # every case finished, then the process died (at exit)
            ch.group_failures.append({"type": "crash", "detail": f"the driver ended with status {rc} after the "
                                      "last case", "stderr": _tail(err_path, 12, err_offset)})
            break
        if setup_failed is not None:
            ch.group_failures.append({"type": "setup_failed", "detail": setup_failed.get("detail"),
                                      "failures": setup_failed.get("failures")})
            ch.not_run += ch.stop - nxt
            break
        if stalled:
            what = {"type": "hang", "detail": f"no output for {s.stall_limit:g} s; killed"}
        elif rc == -signal.SIGALRM:
            what = {"type": "hang", "detail": f"a call took longer than the per-call limit of {s.call_limit:g} s "
                                              "(SIGALRM)"}
        elif rc < 0:
            what = {"type": "crash", "detail": f"killed by {_signame(-rc)}"}
        else:
            what = {"type": "crash", "detail": f"the driver exited with status {rc} before finishing"}
        what["trace"] = _tail(trace, 12)
        what["stderr"] = _tail(err_path, 12, err_offset)
        if not ready:
            setup_crashes += 1
            ch.group_failures.append({**what, "during": "setup (fresh instance and reference run)"})
            if setup_crashes >= 2:
                ch.not_run += ch.stop - nxt
                break
        else:
            what["repro"] = repro(s, ch.fmu, ch.kind, nxt)
            ch.records.append({"event": "case", "case": nxt, "kind": ch.kind, "variant": "(died)", "calls": 0,
                               "accepted": 0, "refused": 0, "fatal": 0, "failures": [what], "died": True})
            nxt += 1
        ch.restarts += 1
        if ch.restarts > s.max_restarts and nxt < ch.stop:
            ch.not_run += ch.stop - nxt
            ch.group_failures.append({"type": "not_run", "detail": f"{ch.stop - nxt} cases not run: more than "
                                      f"{s.max_restarts} crashes/hangs in cases {ch.start}..{ch.stop - 1}"})
            break
    if marker.exists():
        ch.group_failures.append({"type": "marker_file", "detail": f"{marker} exists after the run"})
    ch.seconds = time.monotonic() - t_start
    return ch


def _last_call(f: dict) -> str:
    """The call in progress of a crash/hang record (the last line of its trace), else '-'."""
    trace = f.get("trace") or []
    if trace and "(" in trace[-1]:
        return trace[-1].split("(", 1)[0]
    if f.get("type") == "not_usable" or f.get("during"):
        return "usability check"
    return "-"


def export_blob(s: Settings, fmu: str) -> Path | None:
    """A real serialized state of ``fmu`` (for the other FMU's 'foreign' state cases), or None."""
    out = s.workdir / f"blob-{fmu}.bin"
    try:
        r = subprocess.run([sys.executable, str(DRIVER), "--fmu-file", str(s.fmu_files[fmu]), "--export-blob",
                            str(out)], env=_env(), capture_output=True, timeout=120, cwd=str(REPO))
    except subprocess.TimeoutExpired:
        return None
    return out if (r.returncode == 0 and out.is_file()) else None


@dataclass
class Result:
    settings: Settings
    chunks: list
    seconds: float
    foreign: dict

    def group(self, fmu: str, kind: str) -> dict:
        chs = [c for c in self.chunks if c.fmu == fmu and c.kind == kind]
        recs = sorted((r for c in chs for r in c.records), key=lambda r: r["case"])
        fail_types = collections.Counter()
        fail_calls = collections.Counter()
        examples = {}
        for r in recs:
            for key in sorted({f"{f['type']} in {f.get('call') or _last_call(f)}" for f in r["failures"]}):
                fail_calls[key] += 1
            for t in sorted({f["type"] for f in r["failures"]}):
                fail_types[t] += 1
                if t not in examples:
                    f = next(f for f in r["failures"] if f["type"] == t)
                    examples[t] = {"case": r["case"], "variant": r.get("variant"), **f,
                                   "repro": f.get("repro") or repro(self.settings, fmu, kind, r["case"])}
        group_failures = [g for c in chs for g in c.group_failures]
        refs = set().union(*(c.references for c in self.chunks if c.fmu == fmu)) if chs else set()
        if len(refs) > 1:
            group_failures.append({"type": "reference_differs", "detail": f"fresh-instance clean runs differ "
                                   f"between processes: {sorted(refs)}"})
        variants = collections.Counter(r.get("variant") for r in recs)
        failing_variants = collections.Counter(r.get("variant") for r in recs if r["failures"])
        return {"fmu": fmu, "kind": kind, "cases": len(recs), "calls": sum(r["calls"] for r in recs),
                "accepted": sum(r["accepted"] for r in recs), "refused": sum(r["refused"] for r in recs),
                "fatal_calls": sum(r["fatal"] for r in recs),
                "failing_cases": sum(1 for r in recs if r["failures"]), "failure_types": dict(fail_types),
                "failures_by_call": dict(fail_calls.most_common()),
                "examples": examples, "group_failures": group_failures, "not_run": sum(c.not_run for c in chs),
                "restarts": sum(c.restarts for c in chs), "seconds": round(sum(c.seconds for c in chs), 2),
                "variants": dict(variants), "failing_variants": dict(failing_variants)}

    def summary(self) -> dict:
        s = self.settings
        return {"seed": s.seed, "cases_per_fmu": s.cases_per_fmu, "call_limit_s": s.call_limit,
                "wall_seconds": round(self.seconds, 2), "fmu_files": {k: str(v) for k, v in s.fmu_files.items()},
                "foreign_blobs": {k: (str(v) if v else None) for k, v in self.foreign.items()},
                "groups": [self.group(f, k) for f in s.fmus for k in s.kinds]}

    def table(self) -> str:
        rows = [("FMU", "kind", "cases", "calls", "accepted", "refused", "failing", "not run", "restarts", "s",
                 "failures by type (cases)")]
        for g in self.summary()["groups"]:
            types = ", ".join(f"{t} {n}" for t, n in sorted(g["failure_types"].items(), key=lambda x: -x[1]))
            if g["group_failures"]:
                types += ("; " if types else "") + ", ".join(sorted({x["type"] for x in g["group_failures"]}))
            rows.append((g["fmu"], g["kind"], str(g["cases"]), str(g["calls"]), str(g["accepted"]),
                         str(g["refused"]), str(g["failing_cases"]), str(g["not_run"]), str(g["restarts"]),
                         f"{g['seconds']:.1f}", types or "-"))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r[:-1], widths)) + "  " + r[-1] for r in rows]
        s = self.settings
        per = ", ".join(f"{k} {n}" for k, n in s.cases_per_fmu.items() if k in s.fmus)
        head = (f"fuzz: seed {s.seed}, cases per FMU: {per}, per-call limit {s.call_limit:g} s, "
                f"{self.seconds:.1f} s wall")
        return "\n".join([head, *lines])


def run_all(s: Settings) -> Result:
    t0 = time.monotonic()
    s.workdir.mkdir(parents=True, exist_ok=True)
    # the other FMU's real state, for the 'foreign' blobs of the state cases
    foreign_of = {"plant": "controller", "controller": "plant", "native": "plant"}
    blobs = {}
    with ThreadPoolExecutor(max_workers=2) as ex:
        futs = {f: ex.submit(export_blob, s, f) for f in s.fmu_files}
        for f, fut in futs.items():
            blobs[f] = fut.result()
    chunks = []
    for fmu in sorted(s.fmus, key=lambda f: f != "controller"):  # the slow FMU first
        per_kind = math.ceil(s.cases_per_fmu[fmu] / len(s.kinds))
        for kind in s.kinds:
            for a in range(0, per_kind, s.chunk):
                chunks.append(Chunk(fmu, kind, a, min(a + s.chunk, per_kind)))
    with ThreadPoolExecutor(max_workers=max(1, s.jobs)) as ex:
        done = list(ex.map(lambda ch: run_chunk(s, ch, blobs.get(foreign_of.get(ch.fmu))), chunks))
    return Result(s, done, time.monotonic() - t0, blobs)


def write_reports(res: Result, summary_path: Path) -> Path:
    """The JSON summary at ``summary_path`` and every case record beside it (``<stem>_cases.jsonl``)."""
    summary_path.write_text(json.dumps(res.summary(), indent=1, default=repr))
    cases = summary_path.with_name(summary_path.stem + "_cases.jsonl")
    with open(cases, "w") as f:
        for c in res.chunks:
            for r in c.records:
                f.write(json.dumps({"fmu": c.fmu, **r}, default=repr) + "\n")
    return cases


def group_failure_message(g: dict, limit: int = 8) -> str:
    lines = [f"{g['fmu']} / {g['kind']}: {g['failing_cases']} of {g['cases']} cases failed"
             + (f", {g['not_run']} not run" if g["not_run"] else "")]
    for t, n in sorted(g["failure_types"].items(), key=lambda x: -x[1]):
        lines.append(f"  {t}: {n} cases")
    for key, n in list(g["failures_by_call"].items())[:15]:
        lines.append(f"    {key}: {n} cases")
    for t, ex in list(g["examples"].items())[:limit]:
        e = {k: v for k, v in ex.items() if k not in ("repro",)}
        lines.append(f"  e.g. {t}: {json.dumps(e)[:700]}")
        lines.append(f"       reproduce: {ex['repro']}")
    for gf in g["group_failures"][:limit]:
        lines.append(f"  {gf['type']}: {json.dumps(gf)[:700]}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu-dir", type=Path, default=REPO / "dist")
    ap.add_argument("--cases", type=int, default=None,
                    help=f"cases per FMU (default: ATTRACTOR_DOB_FUZZ_CASES or {DEFAULT_CASES})")
    ap.add_argument("--seed", type=int, default=int(os.environ.get("ATTRACTOR_DOB_FUZZ_SEED", DEFAULT_SEED)))
    ap.add_argument("--jobs", type=int, default=max(os.cpu_count() or 1, 1))
    ap.add_argument("--call-limit", type=float, default=2.0)
    ap.add_argument("--max-restarts", type=int, default=10)
    ap.add_argument("--fmu", choices=tuple(FMU_FILES), action="append")
    ap.add_argument("--kind", choices=KINDS, action="append")
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--report", type=Path, help="write the JSON summary here")
    a = ap.parse_args(argv)
    import tempfile
    work = a.workdir or Path(tempfile.mkdtemp(prefix="adob_fuzz_run_"))
    files = {k: (a.fmu_dir / v).resolve() for k, v in FMU_FILES.items()}
    cases = _cases(a.cases if a.cases is not None else os.environ.get("ATTRACTOR_DOB_FUZZ_CASES"))
    s = Settings(files, cases, a.seed, a.jobs, a.call_limit, max_restarts=a.max_restarts, workdir=work,
                 fmus=tuple(a.fmu or FMU_FILES), kinds=tuple(a.kind or KINDS))
    res = run_all(s)
    summary = res.summary()
    print(res.table())
    for g in summary["groups"]:
        if g["failing_cases"] or g["group_failures"]:
            print(group_failure_message(g))
    report = a.report or work / "fuzz_summary.json"
    cases_file = write_reports(res, report)
    print(f"summary: {report}; every case: {cases_file}")
    bad = any(g["failing_cases"] or g["group_failures"] or g["not_run"] for g in summary["groups"])
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
