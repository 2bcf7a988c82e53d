"""Helpers of the interop tests: FMU description, clean-environment runs, host output parsing, fmpy reference."""
from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
FIXTURES = HERE / "fixtures"
C_HOST_DIR = HERE / "c_host"
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from harness.build.controller import build_controller_fmu, fmi2_include_dir  # noqa: E402,F401

CONTROLLER_SCRIPT = REPO / "fmu_src" / "attractor_dob_fmu.py"
CONTROLLER_CORE = REPO / "fmu_src" / "dobcore"


def need_gcc():

    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")


@dataclass
class Fmu:
    path: Path
    ident: str
    guid: str
    vr: dict[str, int]
    unzipped: Path

    def vrs(self, *names: str) -> list[int]:
        return [self.vr[n] for n in names]


def describe(path: Path, unzip_to: Path) -> Fmu:
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        z.extractall(unzip_to)
    # zipfile drops the executable bits; FMI hosts don't need them for dlopen, but keep them sane
    for so in (unzip_to / "binaries").rglob("*.so"):
        so.chmod(0o755)
    ident = root.find("CoSimulation").get("modelIdentifier")
    vr = {sv.get("name"): int(sv.get("valueReference")) for sv in root.iter("ScalarVariable")}
    return Fmu(path, ident, root.get("guid"), vr, unzip_to)


def compile_c(src: Path, out: Path, *extra: str) -> Path:
    need_gcc()
    cmd = ["gcc", "-O1", "-Wall", "-Wextra", f"-I{fmi2_include_dir()}", str(src), "-o", str(out), *extra]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


def run_clean(argv: list, env: dict[str, str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``argv`` under ``env -i`` with only the given variables."""
    cmd = ["/usr/bin/env", "-i", *[f"{k}={v}" for k, v in (env or {}).items()], *map(str, argv)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def parse_host_output(stdout: str) -> dict:
    """{'final': {inst: [values]}, 'trace': {inst: [[t, values...], ...]}, 'log': [lines], ...}"""
    out = {"final": {}, "trace": {}, "log": [], "state_check": None, "done": False}
    for line in stdout.splitlines():
        parts = line.split()
        if line.startswith("LOG "):
            out["log"].append(line)
        elif parts[:1] == ["final"]:
            out["final"][parts[1]] = [float(x) for x in parts[2:]]
        elif parts[:1] == ["step"]:
            out["trace"].setdefault(parts[2], []).append([float(x) for x in parts[3:]])
        elif parts[:1] == ["state_check"]:
            out["state_check"] = int(parts[1])
        elif line == "done":
            out["done"] = True
    return out


def fmpy_trace(fmu: Fmu, n_steps: int, h: float, start: dict[str, float], outputs: list[str],
               instance_name: str = "fmpy0") -> list[list[float]]:
    """The same experiment through fmpy (in this Python process): [[t, outputs...] per step]."""
    from fmpy.fmi2 import FMU2Slave

    slave = FMU2Slave(guid=fmu.guid, unzipDirectory=str(fmu.unzipped), modelIdentifier=fmu.ident,
                      instanceName=instance_name)
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        if start:
            slave.setReal([fmu.vr[k] for k in start], list(start.values()))
        slave.exitInitializationMode()
        vrs = fmu.vrs(*outputs)
        rows = []
        for i in range(n_steps):
            slave.doStep(currentCommunicationPoint=i * h, communicationStepSize=h)
            rows.append([(i + 1) * h, *slave.getReal(vrs)])
        slave.terminate()
    finally:
        slave.freeInstance()
    return rows
