"""Build a pythonfmu FMU that loads in any FMI host, Python or not.

pythonfmu's binary leaves the Python C API unresolved, so a plain C host fails at ``dlopen`` with
``undefined symbol: _Py_NoneStruct`` (pythonfmu issues 202, 206). :func:`build_controller_fmu` runs pythonfmu's
builder and then rewrites the FMU:

- ``binaries/linux64/<id>.so`` becomes the native loader compiled here from ``fmu_src/loader/`` (C, gcc; it links
  no Python), and pythonfmu's library moves beside it as ``binaries/linux64/<id>_pythonfmu.so``;
- ``resources/attractor_dob_python.cfg`` records the Python the FMU was built with (interpreter, libpython,
  version, site directories, modules that must import) and, for the controller, ``error_status_vr``: the value
  reference of the slave's Integer error flag, taken from ``dobcore.fmu.variables`` (the loader reads it after
  fmi2SetupExperiment/EnterInitializationMode/ExitInitializationMode/DoStep/Set* and returns fmi2Error when it
  is nonzero; pythonfmu itself only knows fmi2OK and fmi2Fatal);
- ``resources/loader/`` carries the loader's C source, for rebuilding on another Linux;
- the FMU's Python code lives under build-unique names (:func:`private_layout`), so that it never meets another
  FMU's or the host's modules of the same name in one interpreter: the bundled packages (the project's, e.g.
  ``dobcore``, and ``pythonfmu``) move into ``resources/<prefix>_<tag>/`` and the slave script becomes
  ``resources/<script stem>_<tag>.py`` (the name ``slavemodule.txt`` gives pythonfmu), with their absolute imports
  of the bundled names rewritten; ``<tag>`` is a short hash of the FMU's GUID and content. The cfg's
  ``exchange_module``/``state_module`` name the private modules.

Finding Python at run time (see ``fmu_src/loader/attractor_dob_loader.c``):

- a host process that already runs Python (fmpy, libcosimpy, ...) is used as it is;
- otherwise the recorded Python is loaded, or the one named by the environment variables

  ``ATTRACTOR_DOB_PYTHON``
      path of a Python interpreter (``/path/to/venv/bin/python``) or of an environment directory containing
      ``bin/python3``, any CPython 3.9 or later (the controller's compiled kernel is built against the stable ABI);
      its environment must have the ``require`` entries of the cfg (none for the controller);
  ``ATTRACTOR_DOB_LIBPYTHON``
      optional, the matching ``libpython3.X.so.1.0`` when it is not in the interpreter's ``<prefix>/lib``.

  The interpreter is initialised isolated from the host's ``PYTHON*`` variables, without signal handlers, and
  stays alive until the process exits; the same version-independent initialisation serves every Python version
  (the loader is compiled without Python headers). If no Python is found, ``fmi2Instantiate`` returns NULL and
  logs (fmi2Error) what was looked for and how to set ``ATTRACTOR_DOB_PYTHON``. In a host that already runs
  Python, that interpreter is used (one per process) and ``ATTRACTOR_DOB_PYTHON`` is ignored (said in the log).

The Python must be a shared-library build (``--enable-shared``), as pyenv/python.org/distribution builds are.

What the controller FMU ships of its core is declared in ``harness.build.core_files.CORE_RUNTIME`` (and staged from
``fmu_src/dobcore`` by ``stage_core``), not the whole folder: the run-time path of ``backend = compiled``
(standard library plus ``_ckernel.abi3.so``) and the numpy reference of ``backend = python`` (``controller``,
``predictors``, ``embedding``). The reference stays in the FMU because ``backend = python`` is a documented
parameter value: it is the readable statement of the algorithm the kernel is checked against, and it makes
``backend = python`` work in the FMU wherever the host's Python has numpy (without numpy it fails at
initialisation with the import error; the compiled default never imports it). Not shipped: the offline
embedding analysis (``harness/embedding/__init__.py``, numpy/scipy, used by ``attractor-dob embed``), the
kernel's C source (``fmu_src/dobcore/_ckernel.c``; the loader's C source is shipped, ``resources/loader/``),
byte-code and tests.
"""
from __future__ import annotations

import ast
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Iterable, Mapping, NamedTuple, Sequence

# one definition of each, shared with the plant's build (harness -> plant_model, never the reverse)
from plant_model.build import FmuBuildError, fmi2_include_dir  # noqa: F401  (re-exported)

from harness.resources import DIST, GATE_DIR, LOADER_DIR  # the checkout's or the installed package's (harness.resources)

LOADER_SOURCE = LOADER_DIR / "attractor_dob_loader.c"
CFG_NAME = "attractor_dob_python.cfg"
REAL_SUFFIX = "_pythonfmu.so"
ENV_PYTHON = "ATTRACTOR_DOB_PYTHON"
ENV_LIBPYTHON = "ATTRACTOR_DOB_LIBPYTHON"
DEFAULT_REQUIRE = ("numpy", "scipy")
#: first part of the private package's name, ``<prefix>_<tag>``
PRIVATE_PREFIX = "adob"
#: the private package's name ends in this many hex digits of the build's hash (40 bits)
TAG_LENGTH = 10
#: an extension module built for one Python version (``x.cpython-311-x86_64-linux-gnu.so``)
_VERSIONED_EXTENSION = re.compile(r"\.cpython-\d+[^/]*\.so$")

_PYTHON_INFO_SRC = r"""
import json, os, site, sys, sysconfig
libdir = sysconfig.get_config_var('LIBDIR') or ''
names = [sysconfig.get_config_var(k) for k in ('INSTSONAME', 'LDLIBRARY')]
cands = [os.path.join(libdir, n) for n in names if n and n.endswith(('.so', '.so.1.0')) or (n and '.so.' in n)]
lib = next((c for c in cands if os.path.isfile(c)), '')
print(json.dumps({
    'executable': sys.executable,
    'version': '%d.%d' % sys.version_info[:2],
    'libpython': os.path.realpath(lib) if lib else '',
    'shared': bool(sysconfig.get_config_var('Py_ENABLE_SHARED')),
    'include': sysconfig.get_paths()['include'],
    'site': [p for p in site.getsitepackages() if os.path.isdir(p)],
}))
"""

_BUILD_SRC = r"""
import json, sys
from pythonfmu.builder import FmuBuilder
a = json.loads(sys.argv[1])
p = FmuBuilder.build_FMU(a['script'], dest=a['dest'], project_files=a['project_files'], **a['options'])
print('FMU=' + str(p))
"""


def python_info(python: str | os.PathLike | None = None) -> dict:
    """What the loader records about ``python`` (default: the running interpreter)."""
    exe = str(python or sys.executable)
    out = subprocess.run([exe, "-c", _PYTHON_INFO_SRC], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise FmuBuildError(f"cannot query Python {exe}: {out.stderr.strip()}")
    info = json.loads(out.stdout)
    info["executable"] = exe if python else info["executable"]
    if not info["shared"] or not info["libpython"]:
        raise FmuBuildError(
            f"Python {exe} has no shared libpython (built without --enable-shared); the loader needs one "
            "to embed Python in a non-Python host"
        )
    return info


def compile_loader(output: Path, vars_dir: Path, *, cc: str = "gcc") -> Path:
    """Compile the loader into ``output`` (a shared object linking no Python, compiled without Python's headers:
    nothing in it depends on the version of the Python that builds the FMU), with the gate of ``fmu_src/fmi2/``
    and the ``adob_vars.h`` in ``vars_dir`` (:func:`loader_vars_header`)."""
    output = Path(output)
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Wno-format-truncation",
           "-fvisibility=hidden", "-Wl,--no-undefined", f"-I{fmi2_include_dir()}", f"-I{GATE_DIR}", f"-I{vars_dir}"]
    cmd += [str(LOADER_SOURCE), "-o", str(output), "-ldl", "-lpthread"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise FmuBuildError(f"compiling the loader failed:\n{' '.join(cmd)}\n{res.stderr}")
    return output


def loader_vars_header(xml: str) -> str:
    """The loader's ``adob_vars.h``, the variable table the gate (``fmu_src/fmi2/``) checks every call against.

    For the controller (its variables are :data:`dobcore.fmu.variables.VARIABLES`, in order) it is the header
    :func:`harness.build.native.vars_header` writes for the native FMU, with this FMU's GUID: one table, one
    generator. For another pythonfmu FMU (the interop fixtures) the same rows (:data:`harness.build.native.VAR_TYPEDEF`)
    written from its modelDescription: name, type, causality and min/max; starts 0, no exchange slots."""
    import xml.etree.ElementTree as ET

    from dobcore.fmu.variables import VARIABLES
    from harness.build.native import VAR_TYPEDEF, _c_double, _c_string, vars_header

    root = ET.fromstring(xml)
    guid = root.get("guid") or ""
    svs = [sv for sv in root.iter("ScalarVariable")]
    if [sv.get("name") for sv in svs] == [v.name for v in VARIABLES]:
        return vars_header(guid)
    caus = {"input": "i", "output": "o", "parameter": "p", "local": "l"}
    rows = {}
    for sv in svs:
        typed = sv[0]
        t = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S"}.get(typed.tag)
        if t is None:
            continue
        lo = _c_double(float(typed.get("min"))) if typed.get("min") else "-HUGE_VAL"
        hi = _c_double(float(typed.get("max"))) if typed.get("max") else "HUGE_VAL"
        rows[int(sv.get("valueReference"))] = (f"    {{{_c_string(sv.get('name'))}, '{t}', "
                                               f"'{caus.get(sv.get('causality', 'local'), 'x')}', {lo}, {hi}, "
                                               f'"", 0.0, 0, "", -1}},')
    n = max(rows, default=-1) + 1
    table = [rows.get(vr, '    {"", 0, 0, 0.0, 0.0, "", 0.0, 0, "", -1},') for vr in range(n)]
    return "\n".join([
        "/* adob_vars.h -- GENERATED by harness/build/controller.py from the FMU's modelDescription. */",
        "#ifndef ADOB_VARS_H", "#define ADOB_VARS_H", "", "#include <math.h>", "#include <stddef.h>", "",
        f"#define ADOB_GUID {_c_string(guid)}", f"#define ADOB_N_VARS {max(n, 1)}", "", *VAR_TYPEDEF, "",
        "static const AdobVar ADOB_VARS[ADOB_N_VARS] = {",
        *(table or ['    {"", 0, 0, 0.0, 0.0, "", 0.0, 0, "", -1},']),
        "};", "", "#endif", ""])


def loader_cfg_text(info: Mapping, require: Iterable[str], error_status_vr: int | None = None, *,
                    exchange_module: str | None = None, state_module: str | None = None,
                    layout: PrivateLayout | None = None) -> str:
    lines = [
        "# Python recorded by harness/build/controller.py for the FMU's native loader: the default in hosts that do",
        f"# not run Python. Override at run time with {ENV_PYTHON}=/path/to/python (and optionally {ENV_LIBPYTHON});",
        "# any CPython 3.9+ shared build runs the FMU. A host that runs Python uses its own interpreter.",
        f"python_executable={info['executable']}",
        f"libpython={info['libpython']}",
        f"python_version={info['version']}",
    ]
    if layout is not None:
        lines += [f"# the FMU's Python code: package {layout.package} (bundling {', '.join(layout.bundled)}) and the",
                  "# slave module (the loader names its file in the instantiate log)",
                  f"slave_module={layout.slave_module}"]
    lines += [f"require={m}" for m in require]
    if error_status_vr is not None:
        lines += ["# value reference of the slave's Integer error flag (dobcore.fmu.variables): after a call that",
                  "# logged an error, 2 means the instance's state is damaged (the FMI error state)",
                  f"error_status_vr={int(error_status_vr)}"]
    if exchange_module:
        lines += ["# after fmi2Instantiate/fmi2Reset the loader takes the slave's exchange buffer from this module's",
                  "# take() and serves fmi2SetReal of inputs and fmi2GetReal/GetBoolean of inputs/outputs from it",
                  f"exchange_module={exchange_module}"]
    if state_module:
        lines += ["# FMU states are bytes of this module's format; fmi2DeSerializeFMUstate asks its check(blob)",
                  f"state_module={state_module}"]
    return "\n".join(lines) + "\n"


class _FromTable:
    """Default of ``error_status_vr``: take it from :mod:`dobcore.fmu.variables` (see :func:`resolve_error_status_vr`)."""

    def __repr__(self) -> str:
        return "FROM_TABLE"


#: ``error_status_vr`` default: the controller table's ``error_status`` when the FMU has that variable.
FROM_TABLE = _FromTable()


def _status_variable_from_table() -> tuple[str, int]:
    from dobcore.fmu import variables as fmu_variables

    name = fmu_variables.STATUS_VARIABLE.name
    return name, fmu_variables.value_reference(name)


def _integer_variables(xml: str) -> dict[str, int]:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    return {sv.get("name"): int(sv.get("valueReference")) for sv in root.iter("ScalarVariable")
            if sv.find("Integer") is not None}


def resolve_error_status_vr(xml: str, error_status_vr: "int | None | _FromTable" = FROM_TABLE) -> int | None:
    """The value reference the loader checks after each fallible call, or None (no check).

    ``FROM_TABLE``: the variable ``dobcore.fmu.variables.STATUS_VARIABLE`` at its table position, when the
    modelDescription has a variable of that name (the controller); None for other slaves (fixtures, trivial
    FMUs). A name found at another value reference, or an explicit ``int`` that is not an Integer variable of
    the modelDescription, is a :class:`FmuBuildError` (the table and the FMU disagree).
    """
    ints = _integer_variables(xml)
    if error_status_vr is None:
        return None
    if isinstance(error_status_vr, _FromTable):
        name, vr = _status_variable_from_table()
        if name not in ints:
            return None
        if ints[name] != vr:
            raise FmuBuildError(f"{name} has value reference {ints[name]} in the modelDescription but {vr} in "
                                "dobcore.fmu.variables")
        return vr
    vr = int(error_status_vr)
    if vr not in ints.values():
        raise FmuBuildError(f"error_status_vr = {vr} is not the value reference of an Integer variable")
    return vr


class PrivateLayout(NamedTuple):
    """Where an FMU's Python code lives in ``resources/`` (see :func:`private_layout`)."""

    tag: str            #: short hash of the GUID and the content, unique to the build
    package: str        #: ``<prefix>_<tag>``: the package holding every bundled package and module
    slave_module: str   #: ``<script stem>_<tag>``: the slave module (named in slavemodule.txt)
    bundled: tuple      #: the top-level names moved into ``package`` (e.g. ``("dobcore", "pythonfmu")``)
    entries: dict       #: the FMU's zip entries, rearranged

    def module(self, name: str | None) -> str | None:
        """The private name of module ``name`` (``dobcore.fmu.exchange`` -> ``adob_<tag>.dobcore.fmu.exchange``);
        a name outside the bundled packages is returned as it is."""
        if not name:
            return name
        return f"{self.package}.{name}" if name.split(".")[0] in self.bundled else name


def rewrite_imports(source: str, bundled: Iterable[str], package: str, filename: str = "<source>") -> str:
    """``source`` with its absolute imports of the ``bundled`` top-level names moved under ``package``, and string
    literals naming them in ``importlib.import_module``/``__import__`` calls. Relative imports are kept. Each
    rewritten statement takes one line followed by blank ones, so every other line keeps its number.

    ``from dobcore.x import y`` -> ``from P.dobcore.x import y``; ``import dobcore`` -> ``from P import dobcore``;
    ``import dobcore.x`` -> ``import P.dobcore.x; from P import dobcore``; ``import dobcore.x as z`` ->
    ``import P.dobcore.x as z``.
    """
    bundled = set(bundled)
    tree = ast.parse(source, filename)
    edits = [e for e in (_import_edit(node, bundled, package) for node in ast.walk(tree)) if e is not None]
    return _apply_edits(source, edits)


def _moved(name: str | None, bundled: set) -> bool:
    """Whether the module ``name`` (dotted) lies in one of the ``bundled`` top-level names."""
    return bool(name) and name.split(".")[0] in bundled


def _import_edit(node: ast.AST, bundled: set, package: str) -> tuple[ast.AST, str] | None:
    """(the node to replace, its new text) when ``node`` imports a bundled name, else None: a
    ``from ... import``, an ``import`` or the string argument of an import call."""
    if isinstance(node, ast.ImportFrom) and node.level == 0 and _moved(node.module, bundled):
        return node, ast.unparse(ast.ImportFrom(module=f"{package}.{node.module}", names=node.names, level=0))
    if isinstance(node, ast.Import) and any(_moved(a.name, bundled) for a in node.names):
        return node, "; ".join(_import_alias_text(a, bundled, package) for a in node.names)
    if _is_import_call(node) and _moved(node.args[0].value, bundled):
        return node.args[0], repr(f"{package}.{node.args[0].value}")
    return None


def _import_alias_text(alias: ast.alias, bundled: set, package: str) -> str:
    """One name of an ``import`` statement as a statement of its own, under ``package`` when bundled."""
    root = alias.name.split(".")[0]
    if not _moved(alias.name, bundled):
        return ast.unparse(ast.Import(names=[alias]))
    if alias.asname:
        return f"import {package}.{alias.name} as {alias.asname}"
    if "." in alias.name:
        return f"import {package}.{alias.name}; from {package} import {root}"
    return f"from {package} import {root}"


def _is_import_call(node: ast.AST) -> bool:
    """``importlib.import_module("...")``, ``import_module("...")`` or ``__import__("...")`` with a
    string literal first argument."""
    return (isinstance(node, ast.Call) and bool(node.args) and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and (getattr(node.func, "attr", None) == "import_module"
                 or getattr(node.func, "id", None) in ("import_module", "__import__")))


def _apply_edits(source: str, edits: list[tuple[ast.AST, str]]) -> str:
    """``source`` with each (node, text) edit applied, last first; a replaced span of several lines
    becomes its text on the first line and blank lines after it (ast columns are UTF-8 byte offsets)."""
    lines = source.encode("utf-8").splitlines(keepends=True)
    for node, new in sorted(edits, key=lambda e: (e[0].lineno, e[0].col_offset), reverse=True):
        first, last = node.lineno - 1, node.end_lineno - 1
        head = lines[first][:node.col_offset]
        tail = lines[last][node.end_col_offset:]
        lines[first:last + 1] = [head + new.encode("utf-8") + tail] + [b"\n"] * (last - first)
    return b"".join(lines).decode("utf-8")


def private_layout(entries: Mapping[str, bytes], script_stem: str, guid: str,
                   prefix: str = PRIVATE_PREFIX) -> PrivateLayout:
    """Move the Python code of a pythonfmu FMU under build-unique names.

    pythonfmu's FMU has the slave script as ``resources/<stem>.py``, named in ``resources/slavemodule.txt``, and
    the packages it needs as ``resources/<name>/`` (``pythonfmu`` and the project files, e.g. ``dobcore``); its
    binary puts ``resources`` first on ``sys.path`` and imports the slave module by name, which returns an
    already imported module of that name -- another FMU's, or the host's own ``dobcore``. Here every package
    (a folder with ``__init__.py``) and module of ``resources/`` moves into the package ``<prefix>_<tag>``, the
    slave script becomes ``<stem>_<tag>.py`` and slavemodule.txt names it; their absolute imports of the moved
    names are rewritten (:func:`rewrite_imports`), relative imports inside a package keep working. ``tag`` is a
    hash of the GUID (unique to a build) and of the content. Data files of ``resources/`` stay where they are.
    Byte-code caches are dropped; an extension module built for one Python version is refused (the FMU must run
    on any CPython 3.9+: build it against the stable ABI, as ``_ckernel.abi3.so`` is).
    """
    script = f"{script_stem}.py"
    res = _python_resources(entries, script)
    packages, modules = _top_level_code(res, script)
    bundled = tuple(sorted(packages | modules))
    tag = _layout_tag(guid, res)
    layout = PrivateLayout(tag, f"{prefix}_{tag}", f"{script_stem}_{tag}", bundled,
                           {n: d for n, d in entries.items() if not n.startswith("resources/")})
    layout.entries[f"resources/{layout.package}/__init__.py"] = _package_init(guid, layout)
    for rel, data in res.items():
        if "__pycache__" in rel.split("/") or rel.endswith(".pyc"):
            continue
        if rel == script:
            layout.entries[f"resources/{layout.slave_module}.py"] = _rewritten_code(rel, data, layout)
        elif rel == "slavemodule.txt":
            layout.entries["resources/slavemodule.txt"] = layout.slave_module.encode("utf-8")
        elif rel.split("/")[0] in packages or ("/" not in rel and rel[:-3] in modules):
            layout.entries[f"resources/{layout.package}/{rel}"] = _rewritten_code(rel, data, layout)
        else:
            layout.entries[f"resources/{rel}"] = data
    if "resources/slavemodule.txt" not in layout.entries:
        raise FmuBuildError("resources/slavemodule.txt is missing from pythonfmu's FMU")
    return layout


def _python_resources(entries: Mapping[str, bytes], script: str) -> dict[str, bytes]:
    """The files under ``resources/`` (paths relative to it), checked: the slave ``script`` is there and
    no extension module is built for one Python version."""
    res = {n[len("resources/"):]: d for n, d in entries.items() if n.startswith("resources/")}
    if script not in res:
        raise FmuBuildError(f"the slave script resources/{script} is missing from pythonfmu's FMU")
    for rel in res:
        if _VERSIONED_EXTENSION.search(rel):
            raise FmuBuildError(f"resources/{rel} is built for one Python version; the FMU runs on any CPython "
                                "3.9+: build the extension against the stable ABI (<name>.abi3.so)")
    return res


def _top_level_code(res: Mapping[str, bytes], script: str) -> tuple[set, set]:
    """(packages, modules) at the top of ``resources/``: folders with ``__init__.py``, and ``.py`` files
    other than the slave script (by module name)."""
    packages = {rel.split("/")[0] for rel in res if rel.count("/") == 1 and rel.endswith("/__init__.py")}
    modules = {rel[:-3] for rel in res if "/" not in rel and rel.endswith(".py") and rel != script}
    return packages, modules


def _layout_tag(guid: str, res: Mapping[str, bytes]) -> str:
    """:data:`TAG_LENGTH` hex digits of a SHA-256 of the GUID and of every resource's path and content."""
    h = hashlib.sha256(guid.encode("utf-8") + b"\0")
    for rel in sorted(res):
        h.update(rel.encode("utf-8") + b"\0" + hashlib.sha256(res[rel]).digest())
    return h.hexdigest()[:TAG_LENGTH]


def _package_init(guid: str, layout: PrivateLayout) -> bytes:
    """The private package's ``__init__.py``: what it holds (GUID, BUNDLED, SLAVE_MODULE)."""
    bundled, slave_module = layout.bundled, layout.slave_module
    return (f'"""The Python code of the FMU with GUID {guid}, under names unique to its build: the bundled '
            f'packages {", ".join(bundled) or "(none)"} and the slave module {slave_module} '
            '(harness/build/controller.py, private_layout)."""\n'
            f"GUID = {guid!r}\nBUNDLED = {bundled!r}\nSLAVE_MODULE = {slave_module!r}\n").encode("utf-8")


def _rewritten_code(rel: str, data: bytes, layout: PrivateLayout) -> bytes:
    """A ``.py`` file's bytes with its imports of the bundled names under the private package
    (:func:`rewrite_imports`); other files as they are."""
    if not rel.endswith(".py"):
        return data
    try:
        text = data.decode("utf-8")
        return rewrite_imports(text, layout.bundled, layout.package, rel).encode("utf-8")
    except (UnicodeDecodeError, SyntaxError) as exc:
        raise FmuBuildError(f"resources/{rel}: cannot rewrite its imports: {exc}") from None


def _model_identifier(xml: str) -> str:
    m = re.search(r"<CoSimulation\b[^>]*\bmodelIdentifier=\"([^\"]+)\"", xml)
    if not m:
        raise FmuBuildError("no CoSimulation modelIdentifier in the modelDescription")
    return m.group(1)


def build_controller_fmu(
    slave_script: Path,
    project_files: list[Path],
    dist_dir: Path,
    *,
    model_description_patch: Callable[[str], str] | None = None,
    python: str | os.PathLike | None = None,
    require: Sequence[str] = DEFAULT_REQUIRE,
    builder_options: Mapping[str, object] | None = None,
    error_status_vr: "int | None | _FromTable" = FROM_TABLE,
    exchange_module: str | None = None,
    state_module: str | None = None,
) -> Path:
    """Build ``slave_script`` with pythonfmu and make the FMU loadable in non-Python hosts.

    Args:
        slave_script: the pythonfmu ``Fmi2Slave`` script. Its code, pythonfmu and the project files' packages run
            under names unique to the build (:func:`private_layout`), so FMUs built from scripts or packages of the
            same names, or a host that imported those packages itself, do not meet in one interpreter.
        project_files: extra files/folders copied into ``resources/`` (e.g. the core package); Python packages and
            modules among them move into the FMU's private package.
        dist_dir: where ``<modelIdentifier>.fmu`` is written (created if needed; an existing FMU is replaced).
        model_description_patch: ``f(xml_text) -> xml_text`` applied to ``modelDescription.xml``.
        python: interpreter to build with and to record (default: the running one, i.e. ``sys.executable``).
        require: modules the loader imports at start-up to check the environment (numpy, scipy).
        builder_options: keyword options of ``FmuBuilder.build_FMU`` (e.g. ``canGetAndSetFMUstate=True``).
        error_status_vr: value reference of the slave's Integer error flag, written into the loader's cfg; the
            loader returns fmi2Error after a fallible call that left it nonzero. Default ``FROM_TABLE``: the
            ``error_status`` of ``dobcore.fmu.variables`` when the FMU has that variable, else no check; None: no
            check (see :func:`resolve_error_status_vr`).
        exchange_module: module whose ``take()`` hands the loader the slave's exchange buffer after
            fmi2Instantiate/fmi2Reset (the controller: ``dobcore.fmu.exchange``); None: every call is forwarded. A
            module of a bundled package is written into the cfg under its private name (as is ``state_module``).
        state_module: module whose ``check(blob)`` validates a serialized state, when the slave's FMU states are
            bytes of a documented format (the controller: ``dobcore.fmu.state_format``); the loader then serializes
            and deserializes them itself. None: pythonfmu's own (pickle-based) state path.

    Returns the path of the FMU.
    """
    slave_script = Path(slave_script).resolve()
    dist_dir = Path(dist_dir)
    dist_dir.mkdir(parents=True, exist_ok=True)
    info = python_info(python)

    with tempfile.TemporaryDirectory(prefix="adob_build_") as tmp:
        tmp = Path(tmp)
        built = _run_pythonfmu(info["executable"], slave_script, project_files, builder_options, tmp)
        with zipfile.ZipFile(built) as zin:
            entries = {i.filename: zin.read(i) for i in zin.infolist() if not i.is_dir()}
        xml = _patched_xml(entries["modelDescription.xml"].decode("utf-8"), model_description_patch)
        ident = _model_identifier(xml)
        status_vr = resolve_error_status_vr(xml, error_status_vr)
        import xml.etree.ElementTree as ET

        layout = private_layout(entries, slave_script.stem, ET.fromstring(xml).get("guid") or "")
        if f"binaries/linux64/{ident}.so" not in layout.entries:
            raise FmuBuildError(f"binaries/linux64/{ident}.so missing from pythonfmu's FMU")
        vars_h = loader_vars_header(xml)
        (tmp / "adob_vars.h").write_text(vars_h, encoding="utf-8")
        loader = compile_loader(tmp / f"{ident}.so", tmp)
        cfg = loader_cfg_text(info, require, status_vr, exchange_module=layout.module(exchange_module),
                              state_module=layout.module(state_module), layout=layout)
        return _write_fmu(dist_dir, ident, xml, layout.entries, loader.read_bytes(), cfg, vars_h)


def _run_pythonfmu(exe: str, slave_script: Path, project_files: Sequence[Path],
                   builder_options: Mapping[str, object] | None, tmp: Path) -> Path:
    """pythonfmu's FMU of ``slave_script``, built by the Python ``exe`` in a separate process (pythonfmu's
    builder imports the script and edits sys.path) under ``tmp``."""
    args = {
        "script": str(slave_script),
        "dest": str(tmp / "pythonfmu"),
        "project_files": [str(Path(p).resolve()) for p in project_files],
        "options": dict(builder_options or {}),
    }
    res = subprocess.run([exe, "-c", _BUILD_SRC, json.dumps(args)], capture_output=True, text=True,
                         cwd=str(tmp), check=False)
    fmu_line = [ln for ln in res.stdout.splitlines() if ln.startswith("FMU=")]
    if res.returncode != 0 or not fmu_line:
        raise FmuBuildError(f"pythonfmu build of {slave_script} failed:\n{res.stdout}\n{res.stderr}")
    return Path(fmu_line[-1][4:])


def _patched_xml(xml: str, patch: Callable[[str], str] | None) -> str:
    """The modelDescription text after ``patch`` (None: as it is); a patch must return text."""
    if patch is None:
        return xml
    xml = patch(xml)
    if not isinstance(xml, str):
        raise TypeError("model_description_patch must return the XML text")
    return xml


def _write_fmu(dist_dir: Path, ident: str, xml: str, entries: Mapping[str, bytes], loader: bytes,
               cfg: str, vars_h: str) -> Path:
    """Write ``dist_dir/<ident>.fmu`` (through a partial file, replaced at once): the modelDescription,
    the entries (pythonfmu's binary renamed ``<ident>_pythonfmu.so``, other platforms' binaries dropped),
    the ``loader`` in its place, the loader's cfg and its C sources (the loader's, the gate's, ``adob_vars.h``)."""
    pyfmu_bin = f"binaries/linux64/{ident}.so"
    out = dist_dir / f"{ident}.fmu"
    partial = dist_dir / f".{ident}.fmu.partial"
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
        zout.writestr("modelDescription.xml", xml.encode("utf-8"))
        for name, data in entries.items():
            if name == "modelDescription.xml" or _unsupported_binary(name):
                continue
            if name == pyfmu_bin:
                name = f"binaries/linux64/{ident}{REAL_SUFFIX}"
            zout.writestr(_zinfo(name, executable=name.endswith(".so")), data)
        zout.writestr(_zinfo(pyfmu_bin, executable=True), loader)
        zout.writestr(_zinfo(f"resources/{CFG_NAME}"), cfg)
        for src in sorted([*LOADER_DIR.glob("*.[ch]"), *GATE_DIR.glob("*.[ch]")]):
            zout.writestr(_zinfo(f"resources/loader/{src.name}"), src.read_bytes())
        zout.writestr(_zinfo("resources/loader/adob_vars.h"), vars_h.encode("utf-8"))
    os.replace(partial, out)
    return out


def _unsupported_binary(name: str) -> bool:
    """pythonfmu's stock binaries for platforms other than linux64 (win64, darwin64): they have no loader, no
    cfg and no kernel, and were never run, so the FMU does not ship them (it advertises linux64 only)."""
    return name.startswith("binaries/") and not name.startswith("binaries/linux64/")


def _zinfo(name: str, *, executable: bool = False) -> zipfile.ZipInfo:
    zi = zipfile.ZipInfo(name, date_time=(2024, 1, 1, 0, 0, 0))
    zi.compress_type = zipfile.ZIP_DEFLATED
    zi.external_attr = ((0o755 if executable else 0o644) | 0o100000) << 16
    return zi


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("script", type=Path)
    ap.add_argument("project_files", nargs="*", type=Path)
    ap.add_argument("-d", "--dist", type=Path, default=DIST)
    a = ap.parse_args(argv)
    print(build_controller_fmu(a.script, a.project_files, a.dist))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
