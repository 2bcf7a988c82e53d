"""What a point needs, shipped to the workers by content: the FMUs, the base scenario's TOML and
every file a point's scenario names, so that a worker never reads a path of the client.

On the client, :func:`collect` reads each file once and names it by its SHA-256; the bytes go
to the scheduler once, in one :class:`ShipFiles` worker plugin, and the scheduler hands that
plugin to every worker that is or later joins the cluster (a worker restarted after a crash
too). Its ``setup`` stores each file under its digest in the worker's own cache folder
(:func:`cache_root`: ``<the Dask worker's local directory>/adob-files``, or
``$ADOB_SWEEP_CACHE``), checking the digest of what arrived. Each task carries only a
:class:`Shipment` (names and digests); :func:`localize`, on the worker, turns it into local
paths: the FMU folder (``dist-<digest>/``, the same for every point, so the harness engine's
session extracts the FMUs once per worker process and re-instantiates them per point), the base
TOML, and one ``--set`` assignment per named file that points the scenario at the local copy.

A scenario names a file (:func:`named_files`) with a string value under a key ``file``,
``file<N>``, ``*_file`` or ``*_file<N>``, or with any string value that ends in ``.csv``, in
any of its tables (``[disturbance] file`` today). A relative path is the client's working
folder's, as for ``attractor-dob run``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

from harness.engine.select import FMU_NAMES
from .spec import SweepError, toml_value

__all__ = ["Shipment", "Bundle", "ShipFiles", "ShipError", "collect", "localize", "named_files",
           "cache_root"]

#: a key whose string value is a file: file, file2, reference_file, d_file1, ...
_FILE_KEY = re.compile(r"(?:^|_)file\d*$")
#: the TOML table of each dict attribute of a Scenario that differs from its attribute name
_TABLE_OF = {"mode_overrides": "modes"}


class ShipError(RuntimeError):
    """A shipped file is missing or damaged on a worker (the message names it and its digest)."""


@dataclass(frozen=True)
class Shipment:
    """What one task needs, by content: ``base``: ``(file name, sha256)`` of the base
    scenario's TOML; ``fmus``: ``((file name, sha256), ...)`` of the FMU folder (empty for the
    reference engine); ``files``: ``((dotted key, file name, sha256), ...)``, one per file the
    point's scenario names."""

    base: tuple
    fmus: tuple = ()
    files: tuple = ()

    def digests(self) -> set[str]:
        return {self.base[1]} | {s for _, s in self.fmus} | {s for _, _, s in self.files}


@dataclass
class Bundle:
    """The files of a sweep: ``blobs`` sha256 -> bytes (each once); ``names`` sha256 -> a file
    name it was shipped under (for messages)."""

    blobs: dict = dataclasses.field(default_factory=dict)
    names: dict = dataclasses.field(default_factory=dict)
    #: resolved path -> (file name, sha256) of the files read so far
    read: dict = dataclasses.field(default_factory=dict)

    def add(self, path: Path, what: str) -> tuple[str, str]:
        """Read ``path`` and keep it; ``(file name, sha256)``, read once per path (a Monte Carlo
        names the same file in every point). SweepError naming ``what`` when it cannot be
        read."""
        key = str(Path(path).resolve())
        if key not in self.read:
            self.read[key] = self._read(Path(path), what)
        return self.read[key]

    def _read(self, path: Path, what: str) -> tuple[str, str]:
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise SweepError(f"{what} = {str(path)!r}: cannot be read on the client to ship it "
                             f"to the workers ({exc.strerror or exc})") from None
        sha = hashlib.sha256(data).hexdigest()
        self.blobs.setdefault(sha, data)
        self.names.setdefault(sha, Path(path).name)
        return Path(path).name, sha

    @property
    def digest(self) -> str:
        """One digest of the whole bundle (the plugin's name)."""
        return hashlib.sha256("".join(sorted(self.blobs)).encode()).hexdigest()

    @property
    def size(self) -> int:
        return sum(len(b) for b in self.blobs.values())


def named_files(scenario) -> list[tuple[str, str]]:
    """``(dotted key, value)`` of every file the scenario's tables name (module docstring);
    the key is what ``--set`` assigns (``disturbance.file``)."""
    out = []
    for f in dataclasses.fields(scenario):
        value = getattr(scenario, f.name)
        if isinstance(value, dict):
            _walk(_TABLE_OF.get(f.name, f.name), value, out)
    return out


def _walk(prefix: str, table: dict, out: list) -> None:
    for key, value in table.items():
        where = f"{prefix}.{key}"
        if isinstance(value, dict):
            _walk(where, value, out)
        elif isinstance(value, str) and (_FILE_KEY.search(str(key))
                                         or value.lower().endswith(".csv")):
            out.append((where, value))


def _base_path(base: str) -> Path:
    from harness.scenario.scenarios import builtin_scenarios
    return builtin_scenarios().get(base, Path(base))


def collect(tasks, dist: str | None) -> tuple[Bundle, list]:
    """The bundle of ``tasks`` (the FMUs of ``dist`` for the harness engine, the base TOML,
    every named file) and the tasks to submit: each with its :class:`Shipment`, without the
    client's parsed scenario (the worker loads the shipped TOML)."""
    bundle = Bundle()
    fmus = ()
    if any(t.engine == "harness" for t in tasks):
        fmus = tuple(bundle.add(Path(dist) / n, f"the FMU {n}") for n in FMU_NAMES)
    bases: dict[str, tuple] = {}
    out = []
    for t in tasks:
        if t.base not in bases:
            bases[t.base] = bundle.add(_base_path(t.base), "sweep.base")
        files = tuple((key, *bundle.add(Path(value), key))
                      for key, value in named_files(t.scenario)) if t.scenario else ()
        ship = Shipment(bases[t.base], fmus if t.engine == "harness" else (), files)
        out.append(dataclasses.replace(t, scenario=None, shipped=ship))
    return bundle, out


def cache_root(worker=None) -> Path:
    """This worker's cache folder: ``$ADOB_SWEEP_CACHE``, else ``adob-files`` in the Dask
    worker's local directory (the worker of this task when ``worker`` is None)."""
    env = os.environ.get("ADOB_SWEEP_CACHE")
    if env:
        return Path(env)
    if worker is None:
        from distributed import get_worker
        worker = get_worker()
    return Path(worker.local_directory) / "adob-files"


def _store(root: Path, sha: str, data: bytes) -> None:
    """Write one blob under its digest (atomically; kept when already there and whole)."""
    path = root / sha
    if path.is_file() and path.stat().st_size == len(data):
        return
    if hashlib.sha256(data).hexdigest() != sha:
        raise ShipError(f"a shipped file arrived damaged: its content is not sha256 {sha}")
    tmp = root / f".{sha}.{os.getpid()}.tmp"
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _plugin_base():
    from distributed.diagnostics.plugin import WorkerPlugin
    return WorkerPlugin


class ShipFiles(_plugin_base()):
    """The worker plugin that carries a sweep's files (:class:`Bundle`) to every worker and
    stores them in its cache (:func:`cache_root`). Its name is the bundle's digest: the same
    files registered again (``--resume``, another sweep) replace it with the same."""

    def __init__(self, bundle: Bundle):
        self.blobs = dict(bundle.blobs)
        self.name = f"adob-files-{bundle.digest[:16]}"

    def setup(self, worker):
        root = cache_root(worker)
        root.mkdir(parents=True, exist_ok=True)
        for sha, data in self.blobs.items():
            _store(root, sha, data)


def _blob(root: Path, name: str, sha: str) -> Path:
    path = root / sha
    if not path.is_file():
        raise ShipError(f"{name} (sha256 {sha[:16]}...) is not in this worker's cache {root}: "
                        f"the sweep's files did not reach it")
    return path


def _link(src: Path, dst: Path) -> None:
    """``dst`` as a hard link to ``src``, made atomically (another process may race)."""
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    os.link(src, tmp)
    os.replace(tmp, dst)


def _dist(root: Path, fmus: tuple) -> Path:
    """The FMU folder of a shipment: ``dist-<digest>/<name>`` linked to the blobs, made once."""
    key = hashlib.sha256(repr(sorted(fmus)).encode()).hexdigest()[:16]
    folder = root / f"dist-{key}"
    folder.mkdir(exist_ok=True)
    for name, sha in fmus:
        if not (folder / name).is_file():
            _link(_blob(root, name, sha), folder / name)
    return folder


def localize(task, root: Path | None = None):
    """``task`` with local paths from its shipment (on a worker): ``base`` the cached TOML,
    ``dist`` the cached FMU folder, ``local_sets`` the assignments that point each named file
    at its cached copy. A task without a shipment is returned as it is."""
    ship = task.shipped
    if ship is None:
        return task
    root = cache_root() if root is None else Path(root)
    base = _blob(root, *ship.base)
    dist = str(_dist(root, ship.fmus)) if ship.fmus else None
    sets = tuple(f"{key}={toml_value(str(_blob(root, n, s)))}" for key, n, s in ship.files)
    return dataclasses.replace(task, base=str(base), dist=dist, local_sets=sets, shipped=None)
