"""The checks of ``attractor-dob validate``: every FMU (and the SSP) in a dist folder.

For each ``*.fmu``: fmpy's validator (a problem is a failure), then a load-and-step smoke run
with fmpy at the FMU's default parameters (every interface it offers: Co-Simulation, and
Model Exchange with fmpy's CVode), which must finish with every output finite, and
``fmutool -check`` (PyPI ``fmu-manipulation-toolbox``) when it is installed. For each
``*.ssp``: its SystemStructure.ssd parses with fmpy's SSD reader and every component's FMU
is inside the archive. :func:`validate_dist` returns one :class:`Check` per check.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["validate_dist", "validate_fmu_file", "validate_ssp_file", "Check", "SMOKE_TIME"]

#: simulated time of the smoke run [s]; 20 controller samples at the default Ts = 10 ms
SMOKE_TIME = 0.2


@dataclass(frozen=True)
class Check:
    """One check's outcome: what was checked (file and kind) and, on failure, why."""

    path: Path
    kind: str
    ok: bool
    detail: str = ""

    def line(self) -> str:
        return f"{'ok  ' if self.ok else 'FAIL'} {self.path.name:22s} {self.kind:18s} {self.detail}"


def _smoke(path: Path, fmi_type: str) -> Check:
    """Simulate ``path`` for SMOKE_TIME s with fmpy, every parameter set to its start value in
    the modelDescription (as a tool that reads only the XML would); every output must stay
    finite."""
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(path))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    starts = {v.name: _typed(v.type, v.start) for v in md.modelVariables
              if v.causality == "parameter" and v.start is not None}
    step = 0.01 if md.defaultExperiment is None or not md.defaultExperiment.stepSize \
        else float(md.defaultExperiment.stepSize)
    messages: list[str] = []

    def logger(component, instance, status, category, message):
        if status >= 2:  # fmi2Warning and worse
            messages.append(message.decode(errors="replace") if isinstance(message, bytes) else str(message))
    try:
        res = simulate_fmu(str(path), fmi_type=fmi_type, stop_time=SMOKE_TIME, step_size=step,
                           output_interval=step, output=outputs, logger=logger,
                           start_values=starts)
    except Exception as exc:  # an FMU that fails the smoke run is a failed check, not a crash
        why = f"{type(exc).__name__}: {exc}"
        if messages:
            why += " | " + "; ".join(messages[-3:])
        return Check(path, f"smoke {fmi_type}", False, why)
    bad = [n for n in outputs if not all(math.isfinite(float(v)) for v in res[n])]
    if bad:
        return Check(path, f"smoke {fmi_type}", False, "non-finite outputs: " + ", ".join(bad))
    if res["time"][-1] < SMOKE_TIME - 1e-9:
        return Check(path, f"smoke {fmi_type}", False, f"stopped at t = {res['time'][-1]:g} s")
    return Check(path, f"smoke {fmi_type}", True,
                 f"{len(res)} rows to t = {SMOKE_TIME:g} s, {len(outputs)} outputs finite")


def _typed(type_name: str, text: str):
    if type_name == "Real":
        return float(text)
    if type_name in ("Integer", "Enumeration"):
        return int(text)
    if type_name == "Boolean":
        return text in ("true", "1", True)
    return text


def validate_fmu_file(path: Path) -> list[Check]:
    """fmpy's validator, then a smoke run per interface the FMU offers."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    try:
        problems = validate_fmu(str(path))
    except Exception as exc:
        return [Check(path, "fmpy validator", False, f"{type(exc).__name__}: {exc}")]
    checks = [Check(path, "fmpy validator", not problems,
                    "no problems" if not problems else "; ".join(problems))]
    if problems:
        return checks
    md = read_model_description(str(path))
    kinds = [k for k, present in (("CoSimulation", md.coSimulation),
                                  ("ModelExchange", md.modelExchange)) if present is not None]
    return checks + [_smoke(path, k) for k in kinds] + _fmutool(path)


def _fmutool(path: Path) -> list[Check]:
    """``fmutool -input X.fmu -check`` (its conformity and semantic checks) when fmutool is on PATH."""
    exe = shutil.which("fmutool")
    if exe is None:
        return []
    proc = subprocess.run([exe, "-input", str(path), "-check"], capture_output=True, text=True, timeout=300)
    errors = [line.strip() for line in (proc.stdout + proc.stderr).splitlines() if "ERROR" in line]
    ok = proc.returncode == 0 and not errors
    return [Check(path, "fmutool -check", ok,
                  "compliant" if ok else f"exit {proc.returncode}: " + "; ".join(errors[:3]))]


def validate_ssp_file(path: Path) -> list[Check]:
    """The SSD parses and every component's source is in the archive."""
    from fmpy.ssp.ssd import read_ssd

    try:
        ssd = read_ssd(str(path))
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except Exception as exc:
        return [Check(path, "SSD", False, f"{type(exc).__name__}: {exc}")]
    comps = list(ssd.system.elements)
    missing = [c.source for c in comps if c.source not in names]
    if missing:
        return [Check(path, "SSD", False, "components not in the archive: " + ", ".join(missing))]
    return [Check(path, "SSD", True, f"{len(comps)} components, {len(ssd.system.connections)} "
                                     f"connections")]


def validate_dist(dist: Path) -> list[Check]:
    """Every check on every FMU and SSP in ``dist``; a folder with no FMU is one failed check."""
    dist = Path(dist)
    fmus = sorted(dist.glob("*.fmu"))
    if not fmus:
        return [Check(dist, "folder", False, "no .fmu file here: run `attractor-dob build` first")]
    checks: list[Check] = []
    for path in fmus:
        checks += validate_fmu_file(path)
    for path in sorted(dist.glob("*.ssp")):
        checks += validate_ssp_file(path)
    return checks
