"""The record every engine returns: :class:`LoopResult` and its column names.

One run of the closed loop, on any engine (:mod:`harness.engine`), is a :class:`LoopResult`: one
array per column, one value per controller sample, in SI units. The column names are those of
the FMU variables where they exist.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LoopResult", "COLUMNS", "DISTURBANCE_COLUMNS", "NOISE_COLUMNS"]

#: Columns of a loop result, in order (the same names as the FMU variables where they exist).
COLUMNS = ("time", "theta1", "theta2", "omega1", "omega2", "tau1", "tau2", "d_est1", "d_est2",
           "d_fb1", "d_fb2", "ref1", "ref2", "predictor_ready", "d_true1", "d_true2")
#: Columns a run with an external disturbance adds: d_ext_i over the sample's interval [N m]
#: (its mean over the communication steps; the value at t_k at one step per sample).
DISTURBANCE_COLUMNS = ("d_ext1", "d_ext2")
#: Columns a run with measurement noise adds: what the controller read at t_k (state + noise).
NOISE_COLUMNS = ("theta1_meas", "theta2_meas", "omega1_meas", "omega2_meas")


@dataclass
class LoopResult:
    """Per-sample record of a closed-loop run: ``data[name]`` is an array per column of
    :data:`COLUMNS` (SI units), then :data:`DISTURBANCE_COLUMNS` / :data:`NOISE_COLUMNS` when
    the run had a disturbance / noise. ``d_true{i}`` is the true disturbance of axis i averaged
    over the interval [t_k, t_k+1): u_i(k) - Jn_i(k) (omega_i(k+1) - omega_i(k)) / Ts, i.e. the
    interval mean of tau_i - Jn_i alpha_i with Jn_i frozen at its sample value (with u_i the
    controller's torque, so an external disturbance d_ext_i appears in it as -d_ext_i)."""

    data: dict
    error: str | None = None
    #: the :class:`harness.scenario.runspec.RunSpec` that ran (an ``auto`` one with its chosen
    #: embedding), set by ``Engine.run``
    spec: object = None
    #: what an ``auto`` predictor chose (:func:`harness.engine.auto.resolve_auto`), else None
    auto_embedding: dict | None = None

    def __getitem__(self, name):
        return self.data[name]
