"""What the win64 tests share: the MinGW-w64 cross compiler, Wine, and the C hosts compiled for win64.

Each piece skips the test with the reason when the tool is missing (Debian packages gcc-mingw-w64-x86-64 and
wine64; as root ``harness/scripts/env.sh`` installs the first, ``test.sh`` the second). Wine runs under
``env -i`` with only its own variables (a private ``WINEPREFIX`` made once per session, ``WINEDEBUG=-all``, ``HOME``).
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from plant_model.build import MINGW_CC, fmi2_include_dir, mingw_cc

from ._support import C_HOST_DIR, run_clean

__all__ = ["wine_binary", "compile_win64", "Wine"]

#: Where Debian's wine64 package puts its loader when the ``wine`` wrapper package is not installed.
DEBIAN_WINE64 = Path("/usr/lib/wine/wine64")


def wine_binary() -> Path:
    """The Wine loader (``wine64``, ``wine`` or Debian's /usr/lib/wine/wine64); skips the test without it."""
    for name in ("wine64", "wine"):
        found = shutil.which(name)
        if found:
            return Path(found)
    if DEBIAN_WINE64.is_file():
        return DEBIAN_WINE64
    pytest.skip("Wine not installed (Debian package wine64)")


def compile_win64(src: Path, out: Path, *extra: str) -> Path:
    """Cross-compile the C host ``src`` into the Windows executable ``out`` (statically linked)."""
    cc = mingw_cc()
    if cc is None:
        pytest.skip(f"{MINGW_CC} not installed (Debian package gcc-mingw-w64-x86-64)")
    cmd = [cc, "-O1", "-Wall", "-Wextra", "-Werror", f"-I{fmi2_include_dir()}", f"-I{C_HOST_DIR}", str(src),
           "-o", str(out), "-static", *extra]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


class Wine:
    """Runs Windows executables under Wine in a private prefix."""

    def __init__(self, prefix: Path):
        self.loader = wine_binary()
        self.prefix = prefix
        self.env = {"WINEPREFIX": str(prefix), "WINEDEBUG": "-all", "HOME": str(prefix.parent)}

    @staticmethod
    def path(p: Path) -> str:
        """``p`` as Windows sees it (Wine maps the Unix root to drive Z:)."""
        return "Z:" + str(Path(p).resolve()).replace("/", "\\")

    def run(self, exe: Path, *args, timeout: float = 300) -> subprocess.CompletedProcess:
        return run_clean([self.loader, exe, *args], env=self.env, timeout=timeout)
