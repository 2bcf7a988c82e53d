"""External Jacobi hosts at a communication step of Ts, the FMUs at their defaults
(``output_delay = auto``): the controller finds the one-sample output delay itself.

ecos (ecospy's Python API) runs the paper's closed loop for 60 s from SSPs written at step Ts (one
per mode, as ``attractor-dob run --engine libcosim`` writes them); metrics over 30..60 s as
``attractor-dob run`` computes them. The issue's goals: attractor <= 0.6 mrad, estimate <= 2.1 mrad,
no torque saturation (measured: 0.4125 and 2.0285 mrad, the harness's Jacobi loop at h = Ts to the
digits; docs/fmu/delay-compensation.md). libcosim and fmpy's SSP runner are run by
``attractor-dob run paper --engine libcosim|fmpy-ssp --set scenario.comm_divisor=1``.
"""
from __future__ import annotations

import pytest

from harness.engine.ssp import paper_parameters, write_ssp_for

from . import _external_hosts as xh

pytestmark = [pytest.mark.interop, pytest.mark.fmu, pytest.mark.slow]

T_END = 60.0
GOALS = {"attractor": 0.6e-3, "estimate": 2.1e-3}


@pytest.mark.parametrize("mode", ["attractor", "estimate"])
def test_ecos_at_ts_meets_the_goals_at_the_defaults(dist, tmp_path, mode, capsys):
    xh.import_ecospy()
    c, p, _ = paper_parameters(mode)
    c = {k: v for k, v in c.items() if k != "output_delay"}  # the FMU's default: auto
    path = write_ssp_for(tmp_path / f"{mode}.ssp", dist, c, p, t_end=T_END, step=float(c["Ts"]),
                         set_name=f"paper-{mode}")
    assert xh.ssp_step(path) == pytest.approx(float(c["Ts"]), rel=1e-12)
    r = xh.run_ecos_api(path, T_END, tmp_path / mode)
    m = xh.metrics_of(r["record"], path, 30.0, T_END)
    with capsys.disabled():
        print(f"\nHOSTS ecos Python API, h = Ts  {mode:<10} theta1 RMS error {m['theta1_rms_error'] * 1e3:.4f} mrad  "
              f"saturated {m['saturated']} ({m['saturation_fraction']:.3f})")
    assert not m["diverged"]
    assert m["saturation_fraction"] == 0.0
    assert m["theta1_rms_error"] <= GOALS[mode]
