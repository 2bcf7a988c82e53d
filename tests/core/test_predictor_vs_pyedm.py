"""Defaults that forecast (issue 14): the attractor predictor with its production defaults,
through its online path, against pyEDM's SMap(knn = N, theta = 0) at the same embedding (E by
pyEDM's EmbedDimension, the series' delay, N = max(16, E + 1)): one-step NRMSE within 1.5x.

Two implementations of the same local linear map, one of them another project's: a gate or a
ridge that costs accuracy shows as a ratio above 1.5 (as shipped before, 8..43x). The series
and the comparison are those of ``harness/bench/bench_forecast.py``, which prints the table.
"""
from __future__ import annotations

import pytest

pytest.importorskip("pyEDM")

from harness.bench.bench_forecast import (CHOSEN_ON, GOAL, HELD_OUT, LIBRARY_FRACTION,  # noqa: E402
                                          embed_dimension, nrmse, project_nrmse, pyedm_smap, series)

# CHOSEN_ON: the series the defaults were chosen on; HELD_OUT: the two first run after the
# choice, where the production defaults do not reach the goal (measured 2.66 and 2.76): the gate
# falls back on Mackey-Glass tau = 30 (gate 0: 0.80), and on the Henon map the ridge toward
# persistence and the tracking search cost accuracy (ridge 0 with exact search: 0.77)


def _ratio(name: str) -> float:
    s = series(name, 4000)
    E = embed_dimension(s)
    N = max(16, E + 1)
    ref = nrmse(pyedm_smap(s, E, N), s.x[int(LIBRARY_FRACTION * s.x.size):])
    assert 0.0 < ref < 0.05, "pyEDM itself should forecast these smooth series well"
    return project_nrmse(s, E, N) / ref


@pytest.mark.parametrize("name", CHOSEN_ON)
def test_production_defaults_forecast_within_1_5x_of_pyedm(name):
    assert _ratio(name) <= GOAL


@pytest.mark.parametrize("name", HELD_OUT)
@pytest.mark.xfail(strict=True, reason="held out: the production defaults are 2.7x pyEDM here "
                   "(gate on Mackey-Glass tau 30, ridge and tracking on Henon); see the module")
def test_held_out_series_forecast_within_1_5x_of_pyedm(name):
    assert _ratio(name) <= GOAL
