"""The versions a sweep's rows depend on, and the refusal of a cluster whose workers differ.

:func:`fingerprint` is what this process runs: the ``attractor-dob`` package version (its
installed metadata), a digest of the package's own sources (the ``.py`` and ``.c`` files of
``harness``, ``dobcore`` and ``plant_model``, so that two checkouts of the same version number
that differ are told apart), and the versions of what the numbers depend on: Python
(major.minor), numpy (major) and fmpy (major.minor while it is 0.x; its major after). The
FMUs themselves are shipped by content (:mod:`harness.sweep.ship`) and their GUIDs are in every
row.

:func:`check_cluster` asks every worker for its fingerprint before any point is submitted and
raises a :class:`harness.sweep.SweepError` (``attractor-dob sweep`` exits 2) that names each
worker that differs, with its value and the client's. A worker that joins later is checked
by each of its batches (:func:`require`): a batch on a worker that differs fails, and its
points are ``failed`` rows naming the difference.
"""
from __future__ import annotations

import hashlib
import sys
from functools import lru_cache
from pathlib import Path

from .spec import SweepError

__all__ = ["fingerprint", "check_cluster", "require", "differences", "ClusterMismatch",
           "PACKAGES"]

#: the packages whose sources the digest covers
PACKAGES = ("harness", "dobcore", "plant_model")
_LABELS = {"attractor-dob": "attractor-dob", "sources": "the package's sources (sha256)",
           "python": "Python", "numpy": "numpy", "fmpy": "fmpy"}


class ClusterMismatch(RuntimeError):
    """This worker's fingerprint differs from the client's (the message names both)."""


def _major(version: str, zero_minor: bool = False) -> str:
    parts = version.split(".")
    if zero_minor and parts[0] == "0" and len(parts) > 1:
        return ".".join(parts[:2])
    return parts[0]


def _package_files(root: Path):
    """The ``.py`` and ``.c`` files of the package at ``root`` and of its subpackages (folders
    with an ``__init__.py``: a checkout and an installed wheel hold the same set)."""
    for path in sorted(root.iterdir()):
        if path.is_dir() and (path / "__init__.py").is_file():
            yield from _package_files(path)
        elif path.suffix in (".py", ".c") and path.is_file():
            yield path


def _sources_digest() -> str:
    """sha256 over the package's own sources (relative path and content, :func:`_package_files`)."""
    import importlib
    h = hashlib.sha256()
    for name in PACKAGES:
        for folder in importlib.import_module(name).__path__:
            root = Path(folder)
            for path in _package_files(root):
                h.update(f"{name}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def fingerprint() -> dict:
    """This process's versions (module docstring): a dict of text values."""
    from importlib.metadata import PackageNotFoundError, version

    import fmpy
    import numpy
    try:
        package = version("attractor-dob")
    except PackageNotFoundError:
        package = "not installed"
    return {"attractor-dob": package, "sources": _sources_digest(),
            "python": f"{sys.version_info.major}.{sys.version_info.minor}",
            "numpy": _major(numpy.__version__), "fmpy": _major(fmpy.__version__, True)}


def differences(theirs: dict, ours: dict) -> list[str]:
    """``"attractor-dob 0.0.1 (the client: 0.1.0)"`` for each key where ``theirs`` differs."""
    return [f"{_LABELS.get(k, k)} {theirs.get(k, 'unknown')} (the client: {v})"
            for k, v in ours.items() if theirs.get(k) != v]


def check_cluster(client, ours: dict | None = None) -> dict:
    """Every worker's fingerprint against ``ours`` (default this process's); SweepError naming
    each worker that differs or cannot answer. Returns ``{address: fingerprint}``."""
    ours = fingerprint() if ours is None else ours
    answers = client.run(fingerprint, on_error="return")
    problems = []
    for address, theirs in sorted(answers.items()):
        if isinstance(theirs, BaseException):
            problems.append(f"worker {address} cannot report its versions "
                            f"({type(theirs).__name__}: {theirs}): install attractor-dob there")
            continue
        diff = differences(theirs, ours)
        if diff:
            problems.append(f"worker {address} runs {', '.join(diff)}")
    if problems:
        raise SweepError(f"the cluster does not run what the client runs, nothing was "
                         f"submitted: {'; '.join(problems)}; install the client's version on "
                         f"every worker (docs/use/sweeps-on-dask.md)")
    return answers


def require(ours: dict) -> None:
    """On a worker: ClusterMismatch unless this worker's fingerprint equals the client's."""
    diff = differences(fingerprint(), ours)
    if diff:
        from .worker import worker_address
        raise ClusterMismatch(f"worker {worker_address()} runs {', '.join(diff)}")
