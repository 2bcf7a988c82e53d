"""Fixtures shared by the test modules that co-simulate the built FMUs."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def dist(tmp_path_factory):
    """Both FMUs and the SSP, built once per test session into a temporary folder by the
    build step itself (``harness.cmd_build.build_all``, which validates each FMU)."""
    from harness.cmd_build import build_all
    d = tmp_path_factory.mktemp("dist")
    build_all(d, quiet=True)
    return d
