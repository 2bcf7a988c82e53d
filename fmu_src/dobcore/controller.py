"""The sampled controller of the two-link arm: DOB + predictor + PD per actuated axis.

With :mod:`dobcore.observer`, :mod:`dobcore.control_law` and :mod:`dobcore.predictors` this is
the specification of the controller (plain Python, written to be read) and the oracle of the
compiled kernel ``adob_kernel.c``, the fast implementation (``backend = compiled``, the
default; ``tests/kernel/test_compiled_kernel.py`` compares them). ``backend = python`` runs this
class: the readable reference, slow.

One call of :meth:`Controller.sample` is one controller sample k (time k*Ts): it reads the
measured angles and rates, updates both observers, forms each actuated axis's fed-back
disturbance with the chosen predictor (``attractor``: through the evidence blend,
:class:`~dobcore.predictors.EvidenceBlend`, between its prediction and the estimate), and
returns the torques to hold until the next sample.
Passive axes get zero torque and zero feedback, but their observer still runs so that d_est2
is available as an output.

Delay compensation (``output_delay = 1``): the torque u(k) of sample k reaches the plant one
sample late, over [t_k+1, t_k+2) (a Jacobi master at h = Ts; a unit delay that breaks the
algebraic loop); over [t_k, t_k+1) the plant holds u(k-1), which the controller knows. Per axis:

1. The observer pairs each velocity change with the torque that acted over it: at sample k
   the interval [t_k-1, t_k] carried u(k-2) (with the inertia Jn(k-2) it was computed with),
   so ``applied`` is called one sample late, through a one-sample line (u, Jn) per axis. The
   first interval carried the FMU's initial output 0 (paired with Jn(0)).
2. The predictor gives d1, the disturbance over [t_k, t_k+1), and d2, over [t_k+1, t_k+2)
   (:meth:`~dobcore.predictors.AttractorPredictor.update2`; for the attractor two steps ahead
   of the DOB estimate d_hat(k), which describes [t_k-1, t_k]).
3. The state at t_k+1 is predicted with the nominal model under u(k-1) and d1 (``estimate``: the
   observer's raw, unfiltered estimate of [t_k-1, t_k], the freshest persistence forecast of the
   coming interval; the low-pass is kept for the value fed back):
   ``acc = (u(k-1) - d1) / Jn(k-1)``, ``dv = Ts acc``, ``omega_p = omega + dv``,
   ``theta_p = theta + Ts (omega + dv / 2)`` (exact for a rigid axis Jn, constant d1).
4. The PD law runs on (theta_p, omega_p) and the reference at t_k+1 (the internal sine at
   (k+1) Ts; an input reference extrapolated with its rate, ref_in + Ts rate), with d2 fed
   back and Jn(k) from the measured theta2(k): ``u(k) = Jn(k) a_ref + d2``, clipped.

The outputs ``ref1, ref2`` stay the reference at t_k (what theta(t_k) is compared with) and
``d_fb`` is d2, the value fed back. With ``output_delay = 0`` none of this runs: the sample
is the undelayed one, operation for operation.
"""
from __future__ import annotations

import math

from .control_law import SineReference, pd_torque
from dobcore.signals import ControllerOutput
from .errors import InputError
from dobcore.signals import EXCHANGE_INPUTS
from .delay_detector import DelayDetector, switch_message
from .observer import AngleObserver, DisturbanceObserver
from .params import AUTO, ControllerParams
from .predictors import EvidenceBlend, make_predictor

__all__ = ["Controller", "ControllerOutput"]


class Controller:
    """Observer + predictor + PD for axes 1 and 2.

    Parameters
    ----------
    params : ControllerParams
        Validated here; a bad value raises :class:`~dobcore.errors.ParameterError`.
    """

    def __init__(self, params: ControllerParams | None = None):
        self.params = p = (params or ControllerParams()).validate()
        self._Jn = ((p.Jn1, p.Jn1_cos), (p.Jn2, p.Jn2_cos))
        self._gains = ((p.kp1, p.kd1, p.tau_max1), (p.kp2, p.kd2, p.tau_max2))
        self._actuated = (p.actuated1, p.actuated2)
        self._refs = (SineReference(p.ref_amp1, p.ref_freq1, p.ref_ramp),
                      SineReference(p.ref_amp2, p.ref_freq2, p.ref_ramp))
        if p.rate_source == "input":
            self.observers = [DisturbanceObserver(p.Ts, p.dob_cutoff) for _ in range(2)]
        else:
            self.observers = [AngleObserver(p.Ts, p.dob_cutoff, lead=p.rate_source == "angle_lead")
                              for _ in range(2)]
        self._auto = p.output_delay == AUTO
        self._make_detector(p)
        self.predictors = [make_predictor(p.predictor, p.Ts, p.attractor) if act else None
                           for act in self._actuated]
        alpha = p.attractor.run_numbers(p.Ts).blend_alpha if p.predictor == "attractor" else 0.0
        #: per actuated axis the evidence blend of the attractor predictor (None: fed back as it is)
        self.blends = [EvidenceBlend(alpha) if act and alpha > 0.0 else None
                       for act in self._actuated]
        self.reset()

    def _make_detector(self, p: ControllerParams) -> None:
        """output_delay = auto: the observers of the other hypothesis (fed u(k-1)) and the detector."""
        self.late_observers = [DisturbanceObserver(p.Ts, p.dob_cutoff) for _ in range(2)] if self._auto else []
        self.detector = DelayDetector(ax for ax in (0, 1) if self._actuated[ax]) if self._auto else None

    def reset(self) -> None:
        """Back to the state after construction (sample counter 0)."""
        self.k = 0
        self._ref_prev = [None, None]
        self._pending = [(0.0, 0.0), (0.0, 0.0)]  # output_delay = 1: (u(k-1), Jn(k-1)) per axis
        self._raw = [0.0, 0.0]  # the raw estimate of the observer in use, this sample
        for obs in self.observers + self.late_observers:
            obs.reset()
        if self.detector is not None:
            self.detector.reset()
        for pred in self.predictors + self.blends:
            if pred is not None:
                pred.reset()

    @property
    def time(self) -> float:
        """Time of the next sample, s."""
        return self.k * self.params.Ts

    @property
    def output_delay_detected(self) -> int:
        """The output delay compensated in the last sample (0 or 1): the detector's decision with
        ``output_delay = auto``, else the setting."""
        return self.detector.delay if self._auto else self.params.output_delay

    @property
    def delay_switch(self):
        """``output_delay = auto``: (sample, logEvents message) of the last switch of the detector's
        decision, or None (no switch yet, or a fixed setting)."""
        d = self.detector
        if d is None or d.switch_k < 0:
            return None
        return d.switch_k, switch_message(d.delay, d.switch_k, self.params.Ts, d.switch_ratio, d.switch_saturated)

    @property
    def predictor_ready(self) -> bool:
        return all(p.ready for p in self.predictors if p is not None)

    def _reference(self, axis: int, t: float, ref_in: float):
        if self.params.ref_source == "internal":
            return self._refs[axis].at(t)
        prev = self._ref_prev[axis]
        self._ref_prev[axis] = ref_in
        rate = 0.0 if prev is None else (ref_in - prev) / self.params.Ts
        return (ref_in, rate, 0.0)

    def sample(self, theta1: float, theta2: float, omega1: float, omega2: float,
               ref1_in: float = 0.0, ref2_in: float = 0.0) -> ControllerOutput:
        """Run sample k with the measurements at t = k*Ts; return the torques for
        [k*Ts, (k+1)*Ts) (with ``output_delay = 1``: for [(k+1)*Ts, (k+2)*Ts)). Non-finite
        inputs raise :class:`~dobcore.errors.InputError` and leave the controller's state
        unchanged."""
        meas = (theta1, theta2, omega1, omega2, ref1_in, ref2_in)
        for name, value in zip(EXCHANGE_INPUTS, meas):
            if not math.isfinite(value):
                raise InputError(f"input {name} = {value!r} is not allowed: a finite number "
                                 f"(sample {self.k}, t = {self.time:g} s)")
        t = self.time
        theta, omega, ref_in = (theta1, theta2), (omega1, omega2), (ref1_in, ref2_in)
        c2 = math.cos(theta2)
        out_tau, out_est, out_fb, out_ref = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        auto = self._auto
        delayed = (self.detector.observe(self.k, omega) if auto else self.params.output_delay) == 1
        line = auto or delayed  # the one-sample line (u(k-1), Jn(k-1)) is kept
        for ax in (0, 1):
            d_hat, w = self._estimate(ax, theta[ax], omega[ax], delayed)
            ref = self._reference(ax, t, ref_in[ax])
            a, b = self._Jn[ax]
            Jn = a + b * c2
            u = 0.0
            d_fb = 0.0
            if line and self.k == 0:  # over [t_0, t_1) the plant holds the initial output 0
                self._pending[ax] = (0.0, Jn)
            if self._actuated[ax]:
                kp, kd, tmax = self._gains[ax]
                if delayed:
                    u, d_fb = self._delayed_torque(ax, d_hat, ref, Jn, theta[ax], w)
                else:
                    d_fb = self.predictors[ax].update(d_hat)
                    if self.blends[ax] is not None:
                        d_fb = self.blends[ax].feed(d_hat, d_fb)
                    u = pd_torque(Jn, ref, theta[ax], w, kp, kd, d_fb, tmax)
            self._applied(ax, u, Jn)
            out_tau[ax], out_est[ax], out_fb[ax], out_ref[ax] = u, d_hat, d_fb, ref[0]
        if auto:
            self.detector.output(out_tau, any(self._actuated[ax] and abs(out_tau[ax]) >= self._gains[ax][2]
                                              for ax in (0, 1)))
        self.k += 1
        return ControllerOutput(out_tau[0], out_tau[1], out_est[0], out_est[1],
                                out_fb[0], out_fb[1], out_ref[0], out_ref[1],
                                self.predictor_ready)

    def _estimate(self, ax: int, theta: float, omega: float, delayed: bool):
        """``(d_hat(k), rate)`` of axis ``ax``: the observer of the delay in use (with
        ``output_delay = auto``, which reads the measured rate, both hypotheses' observers run);
        its raw estimate in ``self._raw[ax]`` (rate_source = input; else 0)."""
        obs = self.observers[ax]
        d_hat, w = self._observe(obs, theta, omega)
        if self._auto:
            late = self.late_observers[ax]
            late.update(omega)
            if delayed:
                obs = late
        self._raw[ax] = obs.raw
        return obs.d_hat, w

    def _applied(self, ax: int, u: float, Jn: float) -> None:
        """Give the observers the torque that acts over [t_k, t_k+1): u(k) with output_delay = 0,
        u(k-1) with 1 (through the one-sample line); with auto each hypothesis's own."""
        if self._auto:
            self.observers[ax].applied(u, Jn)
            self.late_observers[ax].applied(*self._pending[ax])
            self._pending[ax] = (u, Jn)
        elif self.params.output_delay == 1:
            self.observers[ax].applied(*self._pending[ax])
            self._pending[ax] = (u, Jn)
        else:
            self.observers[ax].applied(u, Jn)

    def _observe(self, obs, theta, omega):
        """``(d_hat(k), rate)`` of one axis: the measured rate (``rate_source = input``) or the one
        the observer forms from the angle (``angle``, ``angle_lead``,
        :class:`~dobcore.observer.AngleObserver`)."""
        if self.params.rate_source != "input":
            return obs.update_angle(theta)
        return obs.update(omega), omega

    def _delayed_torque(self, ax, d_hat, ref, Jn, theta, omega):
        """``(u(k), d2)`` of actuated axis ``ax`` with ``output_delay = 1`` (steps 2 to 4 of the
        module docstring): d_hat = d_hat(k), ref the reference at t_k, Jn = Jn(k)."""
        Ts = self.params.Ts
        u_fl, Jn_fl = self._pending[ax]  # u(k-1), acting over [t_k, t_k+1), and its Jn
        d1, d2 = self.predictors[ax].update2(d_hat)
        if self.blends[ax] is not None:
            d1, d2 = self.blends[ax].feed2(d_hat, d1, d2)
        if self.params.predictor == "estimate" and self.params.rate_source == "input":
            d1 = self._raw[ax]
        acc = (u_fl - d1) / Jn_fl
        dv = Ts * acc
        omega_p = omega + dv
        theta_p = theta + Ts * (omega + 0.5 * dv)
        if self.params.ref_source == "internal":
            ref_p = self._refs[ax].at((self.k + 1) * Ts)
        else:
            ref_p = (ref[0] + Ts * ref[1], ref[1], 0.0)
        kp, kd, tmax = self._gains[ax]
        return pd_torque(Jn, ref_p, theta_p, omega_p, kp, kd, d2, tmax), d2

    def run(self, buffer, n: int) -> int:
        """Run ``n`` samples on an exchange buffer (float64, the layout of
        :mod:`dobcore.fmu.exchange`: the inputs of :meth:`sample`, then the outputs in
        :class:`ControllerOutput` order, ``predictor_ready`` as 0/1), the
        same inputs for each; the interface of :meth:`dobcore.kernel.compiled.CompiledController.run`.
        Returns ``n``; a non-finite input raises :class:`~dobcore.errors.InputError`."""
        n_in = len(EXCHANGE_INPUTS)
        for _ in range(n):
            o = self.sample(*(float(v) for v in buffer[:n_in]))
            for i, v in enumerate((o.tau1, o.tau2, o.d_est1, o.d_est2, o.d_fb1, o.d_fb2, o.ref1, o.ref2,
                                   1.0 if o.predictor_ready else 0.0)):
                buffer[n_in + i] = v  # any float64 buffer: numpy array or array.array
        return n

