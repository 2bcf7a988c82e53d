"""``pip install .`` (not editable) gives an ``attractor-dob`` that builds, validates and runs ``paper``.

The slow test builds a wheel from a copy of the checkout's package sources (``pip wheel --no-deps``:
setup.py's packages, package data and the two C extensions), installs it with pip into a fresh venv,
resolving its declared dependencies against a wheelhouse repacked from the running environment
(``tests/support/wheelhouse.py``: no network, the versions the suite runs with), and runs
``attractor-dob build``, ``validate`` and ``run paper`` from an empty folder outside the repo. It checks
that the installed CLI imports the venv's packages (not the checkout), writes nothing into
site-packages, builds a controller FMU with the same files as the checkout's build (its core exactly
``CORE_RUNTIME``), and that the attractor's theta1 RMS error equals the checkout's own run within 1e-9.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from harness import resources
from harness.resources import find_checkout

ROOT = Path(__file__).resolve().parents[2]
#: what a wheel is built from: the packaging files and the three source trees
SOURCES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "fmu_src", "harness", "plant_model")
_TAG = re.compile(r"_[0-9a-f]{10}(?=[./])")  # the build-unique tag of the FMU's private names


def test_checkout_has_every_resource():
    """In the checkout, every file a build needs is where harness.resources says."""
    assert resources.IS_CHECKOUT and resources.CHECKOUT == ROOT
    assert resources.missing() == []
    assert resources.CONTROLLER_SCRIPT == ROOT / "fmu_src" / "attractor_dob_fmu.py"


def test_installed_layout_is_not_a_checkout(tmp_path):
    """A harness folder in site-packages (no pyproject.toml beside it) is an installed package."""
    (tmp_path / "harness").mkdir()
    assert find_checkout(tmp_path / "harness") is None
    (tmp_path / "pyproject.toml").write_text("")
    assert find_checkout(tmp_path / "harness") is None  # a pyproject alone does not make a checkout
    (tmp_path / "fmu_src" / "dobcore").mkdir(parents=True)
    (tmp_path / "fmu_src" / "dobcore" / "__init__.py").write_text("")
    assert find_checkout(tmp_path / "harness") == tmp_path


def _run(cmd, *, what: str, **kw) -> subprocess.CompletedProcess:
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, check=False, **kw)
    assert res.returncode == 0, f"{what} failed ({res.returncode}):\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}"
    return res


def _copy_sources(dest: Path) -> Path:
    dest.mkdir(parents=True)
    skip = shutil.ignore_patterns("__pycache__", "*.so", "*.o", "*.pyc", "*.egg-info")
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=skip)
        else:
            shutil.copy2(src, dest / name)
    return dest


def _offline_pip_env() -> dict:
    """The environment for an offline pip: no PIP_* settings and no pip configuration files."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
    return {**env, "PIP_CONFIG_FILE": os.devnull}


def _isolation() -> list[str]:
    """pip's build isolation fetches pyproject's build requirements from the index; when the running
    environment already satisfies them, build without it (offline and faster)."""
    import importlib.metadata as md
    import tomllib

    from packaging.requirements import Requirement

    reqs = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    for req in map(Requirement, reqs):
        try:
            if not req.specifier.contains(md.version(req.name), prereleases=True):
                return []
        except md.PackageNotFoundError:
            return []
    return ["--no-build-isolation"]


def _site_files(venv: Path) -> dict[str, int]:
    site = next((venv / "lib").glob("python3*/site-packages"))
    return {str(p.relative_to(site)): p.stat().st_mtime_ns for p in site.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(venv, wheel)``: the wheel built from the checkout's sources, installed into a fresh venv."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is missing: the wheel's build compiles the kernel and the master loop")
    from support.wheelhouse import make_wheelhouse

    tmp = tmp_path_factory.mktemp("install")
    src = _copy_sources(tmp / "src")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", *_isolation(), "-w", tmp / "wheels", src],
         what="pip wheel")
    wheel = next((tmp / "wheels").glob("attractor_dob-*.whl"))
    make_wheelhouse(wheel, tmp / "house")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], what="venv")
    _run([sys.executable, "-m", "pip", "--python", venv / "bin" / "python", "install", "-q", "--no-index",
          "--find-links", tmp / "house", "--no-compile", wheel], what="pip install", env=_offline_pip_env())
    return venv, wheel


@pytest.mark.slow
@pytest.mark.fmu
def test_wheel_holds_the_package_data(installed):
    """The wheel carries the files a build needs and the compiled extensions; no tests, no stray builds."""
    _, wheel = installed
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    for need in ("harness/fmu_src/attractor_dob_fmu.py", "harness/fmu_src/loader/attractor_dob_loader.c",
                 "harness/engine/_cosim.c", "harness/scenario_files/paper.toml", "harness/sweeps/stability_band.toml",
                 "dobcore/_ckernel.c", "dobcore/_ckernel.abi3.so", "plant_model/c/model.c",
                 "harness/crosscheck/references/ClosedLoop/ClosedLoop_ref.csv",
                 "harness/crosscheck/references/AttractorDOB/AttractorDOB_ref.json"):
        assert need in names, need
    assert any(re.fullmatch(r"harness/engine/_cosim\.cpython-.*\.so", n) for n in names)
    assert not [n for n in names if n.startswith("tests/") or "__pycache__" in n or n.endswith((".pyc", ".o"))]


@pytest.mark.slow
@pytest.mark.fmu
def test_installed_cli_builds_validates_and_runs_paper(installed, dist, tmp_path):
    """From an empty folder: build (./dist), validate, run paper; the same result as the checkout."""
    venv, _ = installed
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", PYTHONDONTWRITEBYTECODE="1")
    work = tmp_path / "work"
    work.mkdir()
    probe = ("import json, harness, dobcore, plant_model; from harness import resources as r; "
             "print(json.dumps([harness.__file__, dobcore.__file__, plant_model.__file__, r.IS_CHECKOUT, "
             "[str(p) for p in r.missing()]]))")
    *files, is_checkout, missing = json.loads(_run([venv / "bin" / "python", "-c", probe], what="import",
                                                   cwd=work, env=env).stdout)
    assert all(Path(f).is_relative_to(venv) for f in files), files
    assert not is_checkout and missing == []

    before = _site_files(venv)
    cli = venv / "bin" / "attractor-dob"
    _run([cli, "build"], what="attractor-dob build", cwd=work, env=env)
    _run([cli, "validate"], what="attractor-dob validate", cwd=work, env=env)
    _run([cli, "run", "paper", "--out", "out"], what="attractor-dob run paper", cwd=work, env=env)
    assert _site_files(venv) == before, "the installed package wrote into site-packages"

    from harness.cli import main
    from harness.build.core_files import CORE_RUNTIME

    assert main(["run", "paper", "--dist", str(dist), "--out", str(tmp_path / "checkout"),
                 "--modes", "attractor"]) == 0
    mine = json.loads((work / "out" / "metrics.json").read_text())["modes"]["attractor"]["theta1_rms_error"]
    ref = json.loads((tmp_path / "checkout" / "metrics.json").read_text())["modes"]["attractor"]["theta1_rms_error"]
    assert abs(mine - ref) <= 1e-9, (mine, ref)

    def resource_names(fmu: Path) -> set[str]:
        with zipfile.ZipFile(fmu) as z:
            return {_TAG.sub("_TAG", n) for n in z.namelist() if n.startswith("resources/")}

    names = resource_names(work / "dist" / "AttractorDOB.fmu")
    assert names == resource_names(Path(dist) / "AttractorDOB.fmu")
    assert {n.split("/dobcore/", 1)[1] for n in names if "/dobcore/" in n} == set(CORE_RUNTIME)
