"""Write the reference folders (``attractor-dob reference``), one per model of
:mod:`harness.crosscheck.models`, in the layout of the FMI cross-check rules:

    <Model>/<Model>_ref.csv    the reference result (time, then the model's signals)
    <Model>/<Model>_in.csv     the input, when the model has inputs (a step is two rows at one time)
    <Model>/<Model>_ref.opt    StartTime, StopTime, StepSize, RelTol
    <Model>/<Model>_ref.json   how ``attractor-dob check`` compares (signals, tolerances)
    <Model>/ReadMe.md          what was run, and how to check a result

The closed loop runs first (its record is the single models' recorded input); the FMU files
themselves are build output, copied in only by :func:`export_tree`.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from harness.crosscheck import REFERENCE_DIR
from harness.crosscheck.models import MODELS, Model, SAMPLE_TIME, model_named
from harness.crosscheck.table import write_table
from harness.crosscheck.tube import Tolerance

__all__ = ["DEFAULT_TOLERANCE", "closed_loop_record", "write_references", "export_tree", "tolerances"]

#: the band ``check`` uses unless told otherwise: 0.1 % of each signal's range
DEFAULT_TOLERANCE = Tolerance(rel_tol=1e-3, abs_tol=1e-9)


def closed_loop_record(dist: Path) -> dict:
    """The per-sample record of ``ClosedLoop.ssp`` as built: the paper scenario's SSP run
    (its mode, Jacobi, communication step Ts / SSP_COMM_DIVISOR) on the harness's master."""
    from harness.engine import make_engine
    from harness.scenario.scenarios import load_scenario
    from harness.engine.ssp import SSP_COMM_DIVISOR, SSP_MODE

    spec = next(s for s in load_scenario("paper").runs() if s.mode == SSP_MODE)
    spec = spec.replace(master="jacobi", comm_divisor=SSP_COMM_DIVISOR)
    res = make_engine("harness", dist).run(spec)
    if res.error:
        raise RuntimeError(f"the closed loop failed: {res.error}")
    return {k: np.asarray(v, dtype=float) for k, v in res.data.items()}


def _held(t: np.ndarray, columns: dict) -> tuple[np.ndarray, dict]:
    """Zero-order-hold input rows: each sample's value from its instant to the next, a change
    written as two rows at one time (the value before, then the value after)."""
    tt = np.repeat(t, 2)[1:]
    return tt, {n: np.repeat(v, 2)[:-1] for n, v in columns.items()}


def _simulate(fmu: Path, model: Model, inputs: np.ndarray) -> dict:
    """fmpy's result of ``model``. fmpy records a row after each step, so a sampled output
    appears at t_k+1 with the value the FMU output at t_k; the reference moves it back to t_k
    (the value that acts from t_k, as the closed loop's record has it) and ends one sample
    early where it has sampled signals."""
    from fmpy import simulate_fmu
    out = simulate_fmu(str(fmu), start_time=0.0, stop_time=model.stop_time, step_size=model.step,
                       output_interval=model.output_interval, input=inputs, output=list(model.signals),
                       fmi_type="CoSimulation")
    res = {"time": out["time"].astype(float), **{n: out[n].astype(float) for n in model.signals}}
    if not model.sampled:
        return res
    res = {n: v[:-1] for n, v in res.items()}
    res.update({n: out[n][1:].astype(float) for n in model.sampled})
    return res


def _structured(t, columns: dict) -> np.ndarray:
    dtype = [("time", float)] + [(n, float) for n in columns]
    return np.array(list(zip(t, *columns.values())), dtype=dtype)


def _inputs_of(model: Model, loop: dict) -> tuple[np.ndarray, dict]:
    """The input file's rows for a single-FMU model, from the closed loop's record."""
    keep = loop["time"] <= model.stop_time + 1e-9 * model.stop_time
    t = loop["time"][keep]
    if model.name == "DoublePendulum":
        cols = {"tau1": loop["tau1"][keep], "tau2": loop["tau2"][keep],
                "d_ext1": np.zeros(t.size), "d_ext2": np.zeros(t.size)}
        return _held(t, cols)
    cols = {n: loop[n][keep] for n in model.inputs}
    cols.update({"theta1_ref": np.zeros(t.size), "theta2_ref": np.zeros(t.size)})
    return t, cols


def tolerances(model: Model, base: Tolerance = DEFAULT_TOLERANCE) -> dict[str, Tolerance]:
    """Each signal's band: ``base`` in value, plus one sample in time for a sampled signal."""
    out = {n: base for n in model.continuous}
    out.update({n: Tolerance(base.rel_tol, base.abs_tol, SAMPLE_TIME) for n in model.sampled})
    return out


def _readme(model: Model) -> str:
    inputs = (f"`{model.name}_in.csv` ({', '.join(model.inputs)}; a step is two rows at one time)"
              if model.inputs else "none (a closed loop)")
    sampled = (f" A sampled signal's value at t_k is the one output at sample k (it acts from t_k to "
               f"t_k+1); a tool that records it at t_k+1, after the step, passes too." if model.sampled else "")
    return f"""# {model.name}: reference result

What ran: `{model.artefact}` from `dist/` ({model.description}), from 0 to {model.stop_time:g} s,
communication step {model.step:g} s, results every {model.output_interval:g} s.
Input: {inputs}. Reference: `{model.name}_ref.csv`; options: `{model.name}_ref.opt`.

Check a result of your tool (a CSV with a time column and these signals; a column named
`<instance>.<signal>` is found too):

    attractor-dob check RESULT.csv --model {model.name}

Continuous signals ({', '.join(model.continuous) or 'none'}) are compared in value at every
reference time; sampled ones ({', '.join(model.sampled) or 'none'}) with one sample
({SAMPLE_TIME:g} s) of time tolerance. The band is {DEFAULT_TOLERANCE.rel_tol:g} of each signal's
range unless `--rel-tol` says otherwise.{sampled} Regenerate with `attractor-dob reference`.
"""


def _write_model(model: Model, folder: Path, dist: Path, loop: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if model.name == "ClosedLoop":
        result = {"time": loop["time"], **{n: loop[n] for n in model.signals}}
    else:
        t_in, cols = _inputs_of(model, loop)
        write_table(folder / f"{model.name}_in.csv", t_in, cols)
        result = _simulate(dist / model.artefact, model, _structured(t_in, cols))
    write_table(folder / f"{model.name}_ref.csv", result["time"], {n: result[n] for n in model.signals})
    (folder / f"{model.name}_ref.opt").write_text(
        f"StartTime, 0.0\nStopTime, {model.stop_time!r}\nStepSize, {model.step!r}\n"
        f"RelTol, {DEFAULT_TOLERANCE.rel_tol!r}\n")
    spec = {"model": model.name, "artefact": model.artefact, "continuous": list(model.continuous),
            "sampled": list(model.sampled), "sample_time": SAMPLE_TIME,
            "rel_tol": DEFAULT_TOLERANCE.rel_tol, "abs_tol": DEFAULT_TOLERANCE.abs_tol}
    (folder / f"{model.name}_ref.json").write_text(json.dumps(spec, indent=1) + "\n")
    (folder / "ReadMe.md").write_text(_readme(model))
    return folder


def write_references(dist: Path, dest: Path = REFERENCE_DIR, names=None) -> list[Path]:
    """Write the folders of the models ``names`` (default: all) under ``dest``."""
    models = [model_named(n) for n in names] if names else list(MODELS)
    loop = closed_loop_record(dist)
    return [_write_model(m, dest / m.name, dist, loop) for m in models]


def export_tree(out: Path, dist: Path, version: str, src: Path = REFERENCE_DIR) -> list[Path]:
    """Copy the reference folders with their FMUs into the cross-check tree
    ``out/fmus/2.0/cs/linux64/attractor-dob/<version>/<Model>/``."""
    made = []
    for m in MODELS:
        target = out / "fmus" / "2.0" / "cs" / "linux64" / "attractor-dob" / version / m.name
        shutil.copytree(src / m.name, target, dirs_exist_ok=True)
        shutil.copy2(dist / m.artefact, target / m.artefact)
        made.append(target)
    return made
