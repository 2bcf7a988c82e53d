"""Other vendors' hosts for the closed loop: finding the tools, running ``ClosedLoop.ssp`` in each,
and turning what each recorded into the harness's per-sample record.

Every runner returns the record of :func:`harness.engine._record_from_grid` (the one the
harness's SSP engines return): ``time`` = k Ts, the plant's state at t_k, the controller's
outputs of sample k, and ``d_true`` from the torque the plant received. Metrics are then
:func:`harness.report.metrics.compute_metrics` on that record, as ``attractor-dob run`` computes them.

Tools (pyproject extra ``interop``; ``libtbb12`` from apt through harness/scripts/env.sh):

ecos (PyPI ``ecospy``)
    The wheel ships the ``ecos`` CLI as ``ecospy/binaries/ecos`` without its executable bit
    (pip also drops a copy in ``<venv>/Scripts``); :func:`ecos_cli` runs a copy made
    executable. Both the CLI and ``libecosc.so`` (the Python API) need ``libtbb.so.12``.
    ecos applies an SSD's inline ParameterSet only when it is named
    (``--parameterSet NAME``, ``EcosSimulation.init(parameter_set=NAME)``). Its CSV writer
    prints reals with ``std::to_string`` (6 decimals). It unpacks SSPs under ``$TMPDIR`` and
    leaves the folder behind, so the runners point ``TMPDIR`` at a test folder.
fmutool / fmucontainer (PyPI ``fmu-manipulation-toolbox``)
    ``fmutool -input X.fmu -check`` exits 7 when a checker logs an error. ``fmucontainer``
    reads an SSP's connections but not its ParameterBindings, so :func:`write_container_json`
    writes a JSON description with the bindings as start values.
"""
from __future__ import annotations

import csv
import importlib.util
import io
import json
import os
import shutil
import stat
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from harness.engine.connections import CONNECTIONS, CONTROLLER, PLANT, RECORDED
from harness.engine.ssp_runners import _record_from_grid, ssp_parameters, ssp_step

SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
STATE = ("theta1", "theta2", "omega1", "omega2")
#: the plant's inputs: what the plant received over each communication step
PLANT_INPUTS = tuple(c.end_connector for c in CONNECTIONS if c.end_element == PLANT.name)
CONTROLLER_OUTPUTS = tuple(n for n, _ in RECORDED[CONTROLLER.name])


# --- tools ------------------------------------------------------------------------------------

def venv_tool(name: str) -> Path:
    """A console script of this Python's environment (or on PATH); skip when not installed."""
    here = Path(sys.executable).parent / name
    found = here if here.is_file() else (Path(p) if (p := shutil.which(name)) else None)
    if found is None:
        pytest.skip(f"{name} is not installed (pip install -e '.[interop]')")
    return found


def ecospy_dir() -> Path:
    """The installed ``ecospy`` package folder, found without importing it (the import loads
    ``libecosc.so``, which fails without libtbb)."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("ecospy is not installed (pip install -e '.[interop]')")
    return Path(list(spec.submodule_search_locations)[0])


TBB_HINT = ("libtbb.so.12 is missing: install Debian's libtbb12 (harness/scripts/env.sh does "
            "it when run as root: apt-get install -y libtbb12)")


def ecos_cli(workdir: Path) -> Path:
    """An executable ``ecos`` CLI (a copy of the wheel's binary with its executable bit);
    skip when it cannot run here (no libtbb)."""
    src = ecospy_dir() / "binaries" / "ecos"
    if not src.is_file():
        pytest.skip(f"{src} is not in the ecospy wheel")
    exe = src
    if not os.access(src, os.X_OK):
        exe = workdir / "ecos"
        if not exe.is_file():
            shutil.copy2(src, exe)
            exe.chmod(exe.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    if r.returncode != 0:
        if "libtbb" in r.stderr:
            pytest.skip(TBB_HINT)
        raise AssertionError(f"{exe} --version failed ({r.returncode}): {r.stderr}")
    return exe


def import_ecospy():
    """``ecospy`` imported, or skip with the reason (no libtbb)."""
    ecospy_dir()
    try:
        import ecospy
    except OSError as exc:
        if "libtbb" in str(exc):
            pytest.skip(TBB_HINT)
        raise
    return ecospy


@contextmanager
def tmpdir_env(path: Path):
    """``TMPDIR`` pointed at ``path`` in this process (ecos's in-process unpack folders)."""
    old = os.environ.get("TMPDIR")
    os.environ["TMPDIR"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = old


# --- the SSP and the record ---------------------------------------------------------------------

def parameter_set_name(ssp: Path) -> str:
    """The name of the inline ssv:ParameterSet of the SSD (one set, shared by both components)."""
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    names = {ps.get("name") for ps in root.iter(f"{SSV}ParameterSet")}
    assert len(names) == 1, names
    return names.pop()


def controller_values(ssp: Path) -> dict:
    """The controller's parameters as the SSP binds them, FMU defaults for the rest (Python values)."""
    from dobcore.fmu.variables import BY_NAME
    out = {n: v.start for n, v in BY_NAME.items() if v.field is not None}  # the parameters
    for name, (typ, text) in ssp_parameters(ssp).get(CONTROLLER.name, {}).items():
        out[name] = (float(text) if typ == "Real" else int(text) if typ == "Integer"
                     else text in ("true", "1") if typ == "Boolean" else text)
    return out


def grid_record(ssp: Path, rows: dict[str, np.ndarray], *, applied_from: str = "plant") -> dict:
    """The per-sample record from values at every communication point.

    ``rows["plant.x"][i]`` / ``rows["controller.y"][i]``: the value at t_i, i = 0..N (N = n M),
    as read after the step that ends at t_i (row 0: after initialisation). The controller's
    outputs of its step from t_i are in row i + 1. ``applied_from = "plant"``: the torque the
    plant received over [t_i, t_i+1) is its input recorded at row i; ``"controller"``: the
    controller's output of row i (a Jacobi host's transfer, for hosts that do not show the
    plant's inputs).
    """
    vals = controller_values(ssp)
    Ts = float(vals["Ts"])
    step = ssp_step(ssp)
    M = round(Ts / step)
    N = len(rows[f"{PLANT.name}.theta1"]) - 1
    n = N // M
    state = {k: rows[f"{PLANT.name}.{k}"] for k in STATE}
    ctrl = {k: rows[f"{CONTROLLER.name}.{k}"][1:] for k in CONTROLLER_OUTPUTS}
    if applied_from == "plant":
        applied = {k: rows[f"{PLANT.name}.{k}"][:-1] for k in PLANT_INPUTS}
    else:
        src = {c.end_connector: c.start_connector for c in CONNECTIONS if c.end_element == PLANT.name}
        applied = {k: rows[f"{CONTROLLER.name}.{src[k]}"][:-1] for k in PLANT_INPUTS}
    Jn = [(float(vals[f"Jn{i}"]), float(vals[f"Jn{i}_cos"])) for i in (1, 2)]
    assert n * M == N, (N, M)
    return _record_from_grid(state, ctrl, applied, Ts=Ts, M=M, Jn=Jn)


def metrics_of(record: dict, ssp: Path, metrics_from: float, t_end: float, error: str | None = None) -> dict:
    """:func:`harness.report.metrics.compute_metrics` with the controller's reference frequency and
    torque limit, as ``attractor-dob run`` calls it."""
    from dobcore.fmu.variables import params_from_values
    from harness.report.metrics import compute_metrics
    p = params_from_values(controller_values(ssp))
    return compute_metrics(record, metrics_from=metrics_from, t_end=t_end, ref_freq=p.ref_freq1,
                           tau_max=p.tau_max1, error=error)


# --- ecos -----------------------------------------------------------------------------------------

def _ecos_csv_config(path: Path) -> Path:
    """An ecos CsvConfig logging what :func:`grid_record` needs (every step)."""
    comps = {PLANT.name: STATE + PLANT_INPUTS, CONTROLLER.name: CONTROLLER_OUTPUTS + ("predictor",)}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<ecos:CsvConfig xmlns:ecos="urn:ecos" decimationFactor="1">', "  <ecos:components>"]
    for comp, names in comps.items():
        lines.append(f'    <ecos:component name="{comp}">')
        lines += [f'      <ecos:variable name="{n}"/>' for n in names]
        lines.append("    </ecos:component>")
    lines += ["  </ecos:components>", "</ecos:CsvConfig>", ""]
    path.write_text("\n".join(lines))
    return path


def read_ecos_csv(path: Path) -> tuple[dict[str, np.ndarray], dict[str, list[str]]]:
    """``({"plant.theta1": values, ...}, {"controller.predictor": [text, ...]})`` from an ecos CSV
    (header ``instance::name[TYPE]``)."""
    with open(path, newline="") as f:
        reader = csv.reader(f, skipinitialspace=True)
        header = next(reader)
        rows = list(reader)
    nums, texts = {}, {}
    cols = list(zip(*rows))
    for j, h in enumerate(header):
        if "::" not in h:
            nums[h.strip()] = np.asarray(cols[j], dtype=float)
            continue
        inst, rest = h.strip().split("::", 1)
        name, typ = rest[:-1].split("[")
        if typ == "STR":
            texts[f"{inst}.{name}"] = list(cols[j])
        else:
            nums[f"{inst}.{name}"] = np.asarray(cols[j], dtype=float)
    return nums, texts


def run_ecos_cli(exe: Path, ssp: Path, t_end: float, workdir: Path) -> dict:
    """``ecos simulate`` of ``ssp`` at its own step with its parameter set (in a process of its
    own, TBB-parallel as by default); returns ``{"record", "predictor", "wall_s", "stdout"}``."""
    workdir.mkdir(parents=True, exist_ok=True)
    tmp = workdir / "tmp"
    tmp.mkdir(exist_ok=True)
    step = ssp_step(ssp)
    cfg = _ecos_csv_config(workdir / "csv.xml")
    # the CLI stops before a step that would pass stopTime by its summed-up time (t += h): at
    # stopTime = 120 s it ends at 119.999 s; ask for half a step more and keep the first N + 1 rows
    cmd = [str(exe), "simulate", "--path", str(ssp), "--stopTime", repr(t_end + step / 2),
           "--stepSize", repr(step),
           "--parameterSet", parameter_set_name(ssp), "--csvConfig", str(cfg), "-l", "warn"]
    env = dict(os.environ, TMPDIR=str(tmp))
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    assert r.returncode == 0, (cmd, r.returncode, r.stdout[-3000:], r.stderr[-3000:])
    (csv_path,) = workdir.glob("*.csv")
    nums, texts = read_ecos_csv(csv_path)
    n_steps = int(round(t_end / step))
    assert len(nums["time"]) >= n_steps + 1, (len(nums["time"]), n_steps)
    nums = {k: v[:n_steps + 1] for k, v in nums.items()}
    texts = {k: v[:n_steps + 1] for k, v in texts.items()}
    assert np.max(np.abs(nums["time"] - np.arange(n_steps + 1) * step)) < 1e-6
    return {"record": grid_record(ssp, nums), "predictor": sorted(set(texts["controller.predictor"])),
            "wall_s": wall, "stdout": r.stdout + r.stderr}


def run_ecos_api(ssp: Path, t_end: float, workdir: Path) -> dict:
    """The same through ecospy's Python API, in this process (the controller then uses this
    Python); every value read with ``get_real``/``get_bool`` after each step (full precision)."""
    ecospy = import_ecospy()
    workdir.mkdir(parents=True, exist_ok=True)
    step = ssp_step(ssp)
    n_steps = int(round(t_end / step))
    reals = [f"{PLANT.name}::{n}" for n in STATE + PLANT_INPUTS] + \
            [f"{CONTROLLER.name}::{n}" for n, t in RECORDED[CONTROLLER.name] if t == "Real"]
    bools = [f"{CONTROLLER.name}::{n}" for n, t in RECORDED[CONTROLLER.name] if t == "Boolean"]
    out = np.zeros((n_steps + 1, len(reals) + len(bools)))
    t0 = time.perf_counter()
    with tmpdir_env(workdir):
        sim = ecospy.EcosSimulation(step, ssp_path=str(ssp))
        try:
            row = [0]

            def sample():
                i = row[0]
                for j, name in enumerate(reals):
                    out[i, j] = sim.get_real(name)
                for j, name in enumerate(bools, start=len(reals)):
                    out[i, j] = float(sim.get_bool(name))
                row[0] += 1

            class Recorder(ecospy.SimulationListener):
                def post(self, info):
                    sample()

            assert sim.init(0, parameter_set_name(ssp)), ecospy.EcosLib.get_last_error()
            predictor = sim.get_string(f"{CONTROLLER.name}::predictor")
            sample()  # row 0: after initialisation
            sim.add_listener("record", Recorder())
            sim.step(n_steps)
            assert row[0] == n_steps + 1, row
            assert abs(sim.get_time() - t_end) < 1e-6, sim.get_time()
            sim.terminate()
        finally:
            sim.free()
    wall = time.perf_counter() - t0
    rows = {name.replace("::", "."): out[:, j] for j, name in enumerate(reals + bools)}
    return {"record": grid_record(ssp, rows), "predictor": [predictor], "wall_s": wall}


# --- fmucontainer ---------------------------------------------------------------------------------

def _unconnected_inputs(ssp: Path) -> list[tuple[str, str]]:
    """``[(component, input)]``: the FMUs' inputs that no connection of the system drives."""
    connected = {(c.end_element, c.end_connector) for c in CONNECTIONS}
    out = []
    with zipfile.ZipFile(ssp) as z:
        for comp in (PLANT, CONTROLLER):
            with zipfile.ZipFile(io.BytesIO(z.read(f"resources/{comp.fmu}"))) as f:
                md = ET.fromstring(f.read("modelDescription.xml"))
            out += [(comp.name, sv.get("name")) for sv in md.iter("ScalarVariable")
                    if sv.get("causality") == "input" and (comp.name, sv.get("name")) not in connected]
    return out


def write_container_json(ssp: Path, path: Path, name: str) -> Path:
    """An fmucontainer description of the SSP's system: its links, its recorded outputs as the
    container's outputs (``plant.theta1``, ...), the FMUs' unconnected inputs as container inputs
    (``controller.theta1_ref``, ...; an unconnected input is an error to fmucontainer), and the
    SSP's ParameterBindings as start values (fmucontainer's SSP reader skips them)."""
    fmu = {PLANT.name: PLANT.fmu, CONTROLLER.name: CONTROLLER.fmu}
    desc = {
        "name": name, "step_size": ssp_step(ssp), "mt": False, "sequential": False,
        "auto_link": False, "auto_input": False, "auto_output": False, "auto_parameter": False,
        "fmu": [PLANT.fmu, CONTROLLER.fmu],
        "link": [[fmu[c.start_element], c.start_connector, fmu[c.end_element], c.end_connector]
                 for c in CONNECTIONS],
        "input": [[f"{comp}.{n}", fmu[comp], n] for comp, n in _unconnected_inputs(ssp)],
        "output": [[fmu[comp], n, f"{comp}.{n}"] for comp, outs in RECORDED.items() for n, _ in outs],
        "start": [[fmu[comp], n, text] for comp, vals in ssp_parameters(ssp).items()
                  for n, (_, text) in vals.items()],
    }
    path.write_text(json.dumps(desc, indent=1))
    return path


def build_container(exe: Path, ssp: Path, workdir: Path, name: str = "ClosedLoopContainer.fmu") -> dict:
    """``fmucontainer -container X.json`` in ``workdir`` with the SSP's two FMUs; returns
    ``{"fmu": path, "log": text}``."""
    workdir.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(ssp) as z:
        for comp in (PLANT, CONTROLLER):
            (workdir / comp.fmu).write_bytes(z.read(f"resources/{comp.fmu}"))
    desc = write_container_json(ssp, workdir / Path(name).with_suffix(".json").name, name)
    r = subprocess.run([str(exe), "-container", desc.name, "-fmu-directory", str(workdir)], cwd=workdir,
                       capture_output=True, text=True, timeout=300)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and (workdir / name).is_file(), (r.returncode, log)
    return {"fmu": workdir / name, "log": log}


def run_container_fmpy(fmu: Path, ssp: Path, t_end: float) -> dict:
    """The container in fmpy's ``simulate_fmu`` at the SSP's communication step (one container
    step per communication step: the container is the master inside)."""
    from fmpy import simulate_fmu
    step = ssp_step(ssp)
    t0 = time.perf_counter()
    res = simulate_fmu(str(fmu), start_time=0.0, stop_time=t_end, output_interval=step,
                       fmi_type="CoSimulation")
    wall = time.perf_counter() - t0
    n_steps = int(round(t_end / step))
    assert len(res) == n_steps + 1, len(res)
    assert np.max(np.abs(res["time"] - np.arange(n_steps + 1) * step)) < 1e-6
    rows = {name: np.asarray(res[name], dtype=float) for name in res.dtype.names if "." in name}
    # the container does not show the plant's inputs: a Jacobi master's transfer (checked
    # against the harness's Jacobi loop by the caller)
    return {"record": grid_record(ssp, rows, applied_from="controller"), "wall_s": wall}
