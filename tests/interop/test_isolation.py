"""The controller FMU's Python code runs under names unique to its build (harness.build.controller.private_layout).

pythonfmu's binary imports the slave module by name (PyImport_ImportModule), which returns a module of that name
already imported in the process -- another FMU's, or the host's. So every FMU here is run in one process with
another one whose modules have the same names, in both orders, and each must run its own code:

- two builds of the controller, the second from a copy of the sources whose slave adds 1000 to tau1 after every
  step (same script name, same package name dobcore);
- the controller and a plain pythonfmu FMU of pythonfmu 0.6.9 or 0.7 (pythonfmu's own binary, built here with
  ``pythonfmu build``) whose script is also ``attractor_dob_fmu.py`` and which ships its own package ``dobcore``;
- a host that has imported the repo's own dobcore (as the harness does), with its functions replaced by ones that
  raise: the FMU runs its bundled copy and says which files it imported at fmi2Instantiate (logging on).

Python hosts: fmpy (tests/interop/fixtures/adob_fmpy_runner.py, in a subprocess). The C host runs the two builds
in both orders, and the controller with a plain FMU in the one order a C host allows (a plain pythonfmu binary
loads only once libpython is global, which the loader of the first FMU does).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from harness.build.controller import private_layout, rewrite_imports

from ._pythons import CONTROLLER_OUT, CONTROLLER_START, fmu_spec, host_args, pythonfmu_env, run_fmpy
from ._support import CONTROLLER_CORE, CONTROLLER_SCRIPT, FIXTURES, REPO, build_controller_fmu, describe, \
    fmpy_trace, parse_host_output, run_clean

pytestmark = [pytest.mark.interop, pytest.mark.slow]

N, H = 100, 0.01  # h = Ts: one sample per step, so the patched build's tau1 is the kernel's + 1000 at every step
OFFSET = 1000.0
NEIGHBOUR = FIXTURES / "neighbour"
NEIGHBOUR_MARK = 7.0

PATCH_B = f'''

# --- tests/interop/test_isolation.py: build B differs observably: tau1 + {OFFSET!r} after every step
_adob_b_do_step = AttractorDOB.do_step


def _adob_b(self, current_time, step_size):
    ok = _adob_b_do_step(self, current_time, step_size)
    self.tau1 = self.tau1 + {OFFSET!r}
    return ok


AttractorDOB.do_step = _adob_b
'''


@pytest.fixture(scope="module")
def build_b(controller_fmu, tmp_path_factory):
    """A second build of the controller from a patched copy of the sources (same file and package names)."""
    from harness.build.description import patch_model_description

    src = tmp_path_factory.mktemp("isolation_src_b")
    shutil.copytree(CONTROLLER_CORE, src / "dobcore", ignore=shutil.ignore_patterns("__pycache__", "*.pyc",
                                                                                     "*.cpython-*.so"))
    script = src / CONTROLLER_SCRIPT.name
    script.write_text(CONTROLLER_SCRIPT.read_text() + PATCH_B)
    dest = tmp_path_factory.mktemp("isolation_b")
    path = build_controller_fmu(script, [src / "dobcore"], dest, model_description_patch=patch_model_description,
                                exchange_module="dobcore.fmu.exchange", state_module="dobcore.fmu.state_format", require=())
    return describe(path, dest / "unzipped")


@pytest.fixture(scope="module")
def reference(controller_fmu):
    """Build A alone through fmpy in this process: final outputs with the start inputs, and with none."""
    with_inputs = fmpy_trace(controller_fmu, N, H, CONTROLLER_START, CONTROLLER_OUT, instance_name="ref")[-1][1:]
    without = fmpy_trace(controller_fmu, N, H, {}, CONTROLLER_OUT, instance_name="ref0")[-1][1:]
    assert with_inputs != without and all(abs(v) < OFFSET / 10 for v in with_inputs + without)
    return {"inputs": with_inputs, "none": without}


def _offset(outs: list[float]) -> list[float]:
    return [outs[0] + OFFSET, *outs[1:]]


def _neighbour(version: str, tmp_path_factory):
    """The plain pythonfmu FMU of tests/interop/fixtures/neighbour, built with pythonfmu ``version``."""
    python = sys.executable if version == "0.7.0" else pythonfmu_env(version)
    if version == "0.7.0":
        import pythonfmu

        if pythonfmu.__version__ != version:
            pytest.skip(f"the project's environment has pythonfmu {pythonfmu.__version__}, not {version}")
    work = tmp_path_factory.mktemp(f"neighbour_{version}")
    shutil.copytree(NEIGHBOUR, work / "src", ignore=shutil.ignore_patterns("__pycache__"))
    r = subprocess.run([str(python), "-m", "pythonfmu", "build", "-f", "attractor_dob_fmu.py", "-d", str(work),
                        "dobcore"], capture_output=True, text=True, cwd=work / "src", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    (path,) = work.glob("*.fmu")
    with zipfile.ZipFile(path) as z:
        assert z.read("resources/pythonfmu/_version.py").decode().strip() == f'__version__ = "{version}"'
        assert z.read("resources/slavemodule.txt").decode().strip() == "attractor_dob_fmu"
    return describe(path, work / "unzipped")


@pytest.fixture(scope="module", params=["0.6.9", "0.7.0"])
def neighbour(request, tmp_path_factory):
    return request.param, _neighbour(request.param, tmp_path_factory)


def _code_log(res: dict, name: str) -> str:
    (line,) = [m for inst, _, m in res["logs"] if inst == name and m.startswith("Python code:")]
    return line


def _assert_runs_own_code(line: str, fmu) -> None:
    """The instantiate log names the FMU's own private slave module and dobcore.fmu.exchange, from its own folder."""
    slave = re.search(r"(attractor_dob_fmu_[0-9a-f]+) from ([^;\s]+)", line)
    exchange = re.search(r"(adob_[0-9a-f]+)\.dobcore\.fmu\.exchange from ([^;\s]+)", line)
    assert slave and exchange, line
    res = fmu.unzipped / "resources"
    assert slave.group(2) == f"{res}/{slave.group(1)}.py"
    assert exchange.group(2) == f"{res}/{exchange.group(1)}/dobcore/fmu/exchange.py"
    assert (res / "slavemodule.txt").read_text() == slave.group(1)


# ---------------------------------------------------------------------------------------------------------------
# the build step's part: names unique to the build


def test_two_builds_have_different_private_names(controller_fmu, build_b):
    names = []
    for fmu in (controller_fmu, build_b):
        res = fmu.unzipped / "resources"
        slave = (res / "slavemodule.txt").read_text()
        (pkg,) = [p.name for p in res.glob("adob_*") if p.is_dir()]
        assert slave == f"attractor_dob_fmu_{pkg[5:]}" and (res / f"{slave}.py").is_file()
        assert not (res / "dobcore").exists() and not (res / "pythonfmu").exists()
        assert not (res / "attractor_dob_fmu.py").exists()
        cfg = (res / "attractor_dob_python.cfg").read_text().splitlines()
        assert f"exchange_module={pkg}.dobcore.fmu.exchange" in cfg and f"state_module={pkg}.dobcore.fmu.state_format" in cfg
        assert f"slave_module={slave}" in cfg
        names.append((pkg, slave))
    assert names[0][0] != names[1][0] and names[0][1] != names[1][1]


def test_rewrite_imports_keeps_lines_and_relative_imports():
    src = ("from __future__ import annotations\n"
           "import os, dobcore.fmu.exchange\n"
           "import dobcore\n"
           "import dobcore.fmu.clock as clk\n"
           "from dobcore import (\n    exchange,\n    clock,  # comment\n)\n"
           "from .errors import DobError\n"
           "from pythonfmu.enums import Fmi2Status\n"
           "import importlib\n"
           "m = importlib.import_module('dobcore.fmu.runtime')\n"
           "s = 'from dobcore import x'\n"
           "def f():\n    import pythonfmu\n    return pythonfmu\n"
           "x = 1  # last\n")
    out = rewrite_imports(src, {"dobcore", "pythonfmu"}, "adob_t")
    lines = out.splitlines()
    assert len(lines) == len(src.splitlines()) and lines[-1] == "x = 1  # last"
    assert lines[1] == "import os; import adob_t.dobcore.fmu.exchange; from adob_t import dobcore"
    assert lines[2] == "from adob_t import dobcore"
    assert lines[3] == "import adob_t.dobcore.fmu.clock as clk"
    assert lines[4] == "from adob_t.dobcore import exchange, clock" and lines[5:8] == ["", "", ""]
    assert lines[8] == "from .errors import DobError"
    assert lines[9] == "from adob_t.pythonfmu.enums import Fmi2Status"
    assert lines[11] == "m = importlib.import_module('adob_t.dobcore.fmu.runtime')"
    assert lines[12] == "s = 'from dobcore import x'"  # a string is not an import
    assert lines[14] == "    from adob_t import pythonfmu"


def test_private_layout_refuses_a_version_specific_extension():
    from harness.build.controller import FmuBuildError

    entries = {"resources/s.py": b"import pkg\n", "resources/slavemodule.txt": b"s",
               "resources/pkg/__init__.py": b"", "resources/pkg/_x.cpython-311-x86_64-linux-gnu.so": b"\x7fELF"}
    with pytest.raises(FmuBuildError, match="built for one Python version"):
        private_layout(entries, "s", "guid")
    entries.pop("resources/pkg/_x.cpython-311-x86_64-linux-gnu.so")
    entries["resources/pkg/_x.abi3.so"] = b"\x7fELF"
    entries["resources/data.csv"] = b"1,2\n"
    lay = private_layout(entries, "s", "guid")
    assert lay.bundled == ("pkg",) and lay.module("pkg.sub") == f"{lay.package}.pkg.sub" and lay.module("os") == "os"
    assert set(lay.entries) == {f"resources/{lay.package}/__init__.py", f"resources/{lay.slave_module}.py",
                                "resources/slavemodule.txt", f"resources/{lay.package}/pkg/__init__.py",
                                f"resources/{lay.package}/pkg/_x.abi3.so", "resources/data.csv"}
    assert lay.entries[f"resources/{lay.slave_module}.py"] == f"from {lay.package} import pkg\n".encode()
    assert private_layout(entries, "s", "other guid").tag != lay.tag


# ---------------------------------------------------------------------------------------------------------------
# two builds of the controller in one process


@pytest.mark.parametrize("order", ["A then B", "B then A"])
def test_two_builds_in_one_fmpy_process(order, controller_fmu, build_b, reference):
    fmus = {"A": controller_fmu, "B": build_b}
    first, second = order.split(" then ")
    spec = {"fmus": [fmu_spec(fmus[k], k, CONTROLLER_START, CONTROLLER_OUT) for k in (first, second)],
            "n": N, "h": H, "logging": True}
    res = run_fmpy(sys.executable, spec)
    assert res["final"]["A"]["reals"] == reference["inputs"]
    assert res["final"]["B"]["reals"] == _offset(reference["inputs"])
    for k in ("A", "B"):
        _assert_runs_own_code(_code_log(res, k), fmus[k])
    assert res["modules"] == {"dobcore": None, "pythonfmu": None, "attractor_dob_fmu": None}
    assert len(res["private"]) == 4  # two packages, two slave modules


@pytest.mark.parametrize("order", ["A then B", "B then A"])
def test_two_builds_in_one_c_host(order, c_host, controller_fmu, build_b, reference):
    fmus = {"A": controller_fmu, "B": build_b}
    first, second = (fmus[k] for k in order.split(" then "))
    also = f"{second.unzipped}:{second.ident}:{second.guid}:{','.join(str(second.vr[o]) for o in CONTROLLER_OUT)}"
    r = run_clean([c_host, *host_args(first, N, H, CONTROLLER_START, CONTROLLER_OUT, "--also", also, "--logging")])
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_host_output(r.stdout)
    (also_line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("also ")]
    also_vals = [float(x) for x in also_line.split()[2:]]
    if first is controller_fmu:
        assert out["final"]["inst0"] == reference["inputs"] and also_vals == _offset(reference["none"])
    else:
        assert out["final"]["inst0"] == _offset(reference["inputs"]) and also_vals == reference["none"]
    (code,) = [ln for ln in out["log"] if "Python code:" in ln]  # the host logs only for its first FMU
    _assert_runs_own_code(code, first)


# ---------------------------------------------------------------------------------------------------------------
# the controller beside plain pythonfmu FMUs (0.6.9, 0.7) whose modules have the controller's names


@pytest.mark.parametrize("order", ["controller first", "neighbour first"])
def test_controller_and_plain_pythonfmu_fmu_in_one_fmpy_process(order, neighbour, controller_fmu, reference):
    version, nb = neighbour
    specs = {"ctrl": fmu_spec(controller_fmu, "ctrl", CONTROLLER_START, CONTROLLER_OUT),
             "nb": fmu_spec(nb, "nb", {"x": 0.5}, ["acc", "mark"], ["pythonfmu_version"])}
    names = ["ctrl", "nb"] if order == "controller first" else ["nb", "ctrl"]
    res = run_fmpy(sys.executable, {"fmus": [specs[k] for k in names], "n": N, "h": H, "logging": True})
    assert res["final"]["ctrl"]["reals"] == reference["inputs"]
    _assert_runs_own_code(_code_log(res, "ctrl"), controller_fmu)
    acc = 0.0
    for _ in range(N):
        acc += (0.5 + NEIGHBOUR_MARK) * H
    major, minor, patch = (int(p) for p in version.split("."))
    assert res["final"]["nb"] == {"reals": [acc, NEIGHBOUR_MARK], "integers": [10000 * major + 100 * minor + patch]}
    # the plain FMU owns the top-level names, from its own folder; the controller's code is only under its own
    res_nb = nb.unzipped / "resources"
    assert res["modules"] == {"dobcore": f"{res_nb}/dobcore/__init__.py",
                              "pythonfmu": f"{res_nb}/pythonfmu/__init__.py",
                              "attractor_dob_fmu": f"{res_nb}/attractor_dob_fmu.py"}
    assert all(f.startswith(f"{controller_fmu.unzipped}/resources/") for f in res["private"].values())


def test_controller_and_plain_pythonfmu_fmu_in_one_c_host(neighbour, c_host, controller_fmu, reference):
    version, nb = neighbour
    also = f"{nb.unzipped}:{nb.ident}:{nb.guid}:{nb.vr['acc']},{nb.vr['mark']}"
    r = run_clean([c_host, *host_args(controller_fmu, N, H, CONTROLLER_START, CONTROLLER_OUT, "--also", also)])
    assert r.returncode == 0, r.stdout + r.stderr
    assert parse_host_output(r.stdout)["final"]["inst0"] == reference["inputs"]
    (also_line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("also ")]
    acc = 0.0
    for _ in range(N):
        acc += NEIGHBOUR_MARK * H  # x = 0: the C host sets no input of the second FMU
    assert [float(x) for x in also_line.split()[2:]] == [acc, NEIGHBOUR_MARK]


# ---------------------------------------------------------------------------------------------------------------
# a host that imported the repo's own dobcore


def test_host_with_the_repos_dobcore_runs_the_fmus_copy(controller_fmu, reference):
    spec = {"fmus": [fmu_spec(controller_fmu, "ctrl", CONTROLLER_START, CONTROLLER_OUT)], "n": N, "h": H,
            "logging": True, "host_dobcore": str(REPO / "fmu_src")}
    res = run_fmpy(sys.executable, spec)
    assert res["host_dobcore"] == res["modules"]["dobcore"] == str(REPO / "fmu_src" / "dobcore" / "__init__.py")
    assert res["poisoned_calls"] == []  # the host's make_controller / take / publish were never called
    assert res["final"]["ctrl"]["reals"] == reference["inputs"]
    line = _code_log(res, "ctrl")
    _assert_runs_own_code(line, controller_fmu)
    assert str(REPO / "fmu_src") not in line


def test_fmu_private_package_records_its_build(controller_fmu):
    """resources/adob_<tag>/__init__.py names the GUID, the bundled packages and the slave module."""
    (init,) = (controller_fmu.unzipped / "resources").glob("adob_*/__init__.py")
    ns: dict = {}
    exec(compile(init.read_text(), str(init), "exec"), ns)
    assert ns["GUID"] == controller_fmu.guid and ns["BUNDLED"] == ("dobcore", "pythonfmu")
    assert ns["SLAVE_MODULE"] == (controller_fmu.unzipped / "resources" / "slavemodule.txt").read_text()
    assert Path(init).parent.name == "adob_" + ns["SLAVE_MODULE"].rsplit("_", 1)[1]
