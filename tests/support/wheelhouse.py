"""A local wheelhouse for installing a wheel into a fresh venv without the network.

:func:`make_wheelhouse` repacks the distributions that satisfy a wheel's requirements (and theirs,
recursively) from the running environment into wheels: the files each one's RECORD lists under
site-packages, with a new RECORD, stored uncompressed (fast to write and to unpack).
``pip install --no-index --find-links <house> <wheel>`` then resolves the wheel's declared
dependencies against exactly the versions the test suite runs with. Console scripts are not copied
(pip writes them from ``entry_points.txt``); byte-code and installer records are left out.
"""
from __future__ import annotations

import base64
import hashlib
import importlib.metadata as md
import re
import zipfile
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

__all__ = ["wheel_requirements", "dependency_closure", "repack", "make_wheelhouse"]

_SKIP_DIST_INFO = {"RECORD", "INSTALLER", "REQUESTED", "direct_url.json"}


def wheel_requirements(wheel: Path) -> list[Requirement]:
    """The ``Requires-Dist`` of ``wheel`` that apply without extras in this environment."""
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        text = z.read(meta).decode("utf-8")
    reqs = [Requirement(line.split(":", 1)[1].strip()) for line in text.splitlines()
            if line.startswith("Requires-Dist:")]
    return [r for r in reqs if _applies(r)]


def _applies(req: Requirement) -> bool:
    env = {**default_environment(), "extra": ""}
    return req.marker is None or req.marker.evaluate(env)


def dependency_closure(reqs: list[Requirement]) -> list[md.Distribution]:
    """The installed distributions that ``reqs`` need, recursively (LookupError for one that is not
    installed, naming it)."""
    seen: dict[str, md.Distribution] = {}
    todo = list(reqs)
    while todo:
        req = todo.pop()
        key = canonicalize_name(req.name)
        if key in seen:
            continue
        try:
            dist = md.distribution(req.name)
        except md.PackageNotFoundError:
            raise LookupError(f"{req} is needed but not installed in the running environment") from None
        seen[key] = dist
        todo += [r for r in map(Requirement, dist.requires or []) if _applies(r)]
    return list(seen.values())


def _record_hash(data: bytes) -> str:
    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def _compressed_tag(tags: list[str]) -> str:
    """``py2-none-any`` + ``py3-none-any`` -> ``py2.py3-none-any`` (the wheel file name's tag set)."""
    parts = [t.split("-") for t in tags]
    return "-".join(".".join(dict.fromkeys(p[i] for p in parts)) for i in range(3))


def repack(dist: md.Distribution, out_dir: Path) -> Path:
    """Write ``dist`` (installed) as a wheel into ``out_dir``; return its path."""
    info = next(f for f in dist.files if f.name == "METADATA").parent.as_posix()  # <name>-<ver>.dist-info
    wheel_meta = Path(dist.locate_file(f"{info}/WHEEL")).read_text(encoding="utf-8")
    tag = _compressed_tag(re.findall(r"^Tag:\s*(\S+)", wheel_meta, re.M))
    name = re.sub(r"[-_.]+", "_", dist.metadata["Name"])
    path = Path(out_dir) / f"{name}-{dist.version}-{tag}.whl"
    rows = []
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        for f in dist.files:
            rel = f.as_posix()
            if rel.startswith("..") or "__pycache__" in rel or rel.endswith(".pyc"):
                continue
            if rel.startswith(info + "/") and f.name in _SKIP_DIST_INFO:
                continue
            src = Path(dist.locate_file(f))
            if not src.is_file():
                continue
            data = src.read_bytes()
            z.writestr(rel, data)
            rows.append(f"{rel},{_record_hash(data)},{len(data)}")
        z.writestr(f"{info}/RECORD", "\n".join(rows + [f"{info}/RECORD,,"]) + "\n")
    return path


def make_wheelhouse(wheel: Path, out_dir: Path) -> list[Path]:
    """Repack every installed distribution that ``wheel`` needs into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [repack(d, out_dir) for d in dependency_closure(wheel_requirements(wheel))]
