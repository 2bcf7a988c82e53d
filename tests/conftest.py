"""Fixtures shared by the test modules that co-simulate the built FMUs."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def dist(tmp_path_factory):
    """Both FMUs and the SSP, built once per test session into a temporary folder by the
    build step itself (``harness.build.build_all``, which validates each FMU)."""
    from harness.build import build_all
    d = tmp_path_factory.mktemp("dist")
    build_all(d, quiet=True)
    return d


@pytest.fixture(scope="module")
def session(dist):
    """One co-simulation session (harness.engine.master.CosimSession) on the built FMUs, per test module."""
    from harness.engine.master import CosimSession
    with CosimSession(dist) as s:
        yield s


@pytest.fixture(scope="module")
def paper():
    """The ``paper`` scenario and its runs by mode: ``(scenario, {mode: (controller, plant)})``
    (a module may define its own ``paper`` fixture, which then takes precedence)."""
    from harness.scenario.scenarios import load_scenario
    sc = load_scenario("paper")
    return sc, {m: (c, p) for _, m, c, p in sc.runs()}
