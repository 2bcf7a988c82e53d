"""``output_delay = auto``: the controller finds from its own data whether its torque reaches the
plant in the sample it is output (delay 0, a Gauss-Seidel master) or one sample later (delay 1,
a Jacobi master at h = Ts).

The evidence. Over the interval [t_k-1, t_k] the axis accelerates by a(k) = omega(k) -
omega(k-1) (per sample); the torque that acted over it is u(k-1) when the delay is 0 and u(k-2)
when it is 1. The increments of the acceleration, y(k) = a(k) - a(k-1), are regressed without
intercept on the torque increment each hypothesis says acted:

    hypothesis 0:  x0(k) = u(k-1) - u(k-2)        hypothesis 1:  x1(k) = u(k-2) - u(k-3)

each with its own gain (the axis's inverse inertia times Ts, unknown to the detector: a
nominal-inertia error does not bias the decision). The increments remove every slowly varying
part of the motion (the reference's own acceleration, gravity, friction, coupling): what is
left is the plant's answer to the changes of the torque. The residual energies of the two fits,
with exponential forgetting (factor :data:`FORGET` per sample, about 50 samples of memory),

    R_h = S_yy - S_xhy^2 / S_xhxh        (S_yy when S_xhxh = 0)

are summed over the actuated axes; the detector switches from 0 to 1 when R0 > RATIO R1 and back
when R1 > RATIO R0 (:data:`RATIO`), after :data:`WARMUP` samples of evidence. In between it keeps
the setting it has: it starts at 0, the undelayed controller operation for operation, so under a
correct host the detector never changes the loop.

When it is unsure it takes 0, the setting whose worst case is smaller: 0 on a late host makes the
loop oscillate, which is the evidence that moves it to 1 within a few samples, whereas 1 on a
correct host can drive the torque to its limit, where a constant torque carries no evidence at
all. So while compensating, when the torque has been at its limit for most of the recent samples
(share above :data:`SATURATED` with the same forgetting) and the evidence for 1 is not decisive
(R0 <= RATIO R1), it goes back to 0; on a host that really is late the evidence returns and it
compensates again (see docs/fmu/delay-compensation.md for what it can and cannot tell apart).

Everything here is + - * / on float64 in a fixed order: ``adob_kernel.c`` (``delay_detect_*``)
computes the same numbers bit for bit.
"""
from __future__ import annotations

__all__ = ["AxisEvidence", "DelayDetector", "FORGET", "RATIO", "WARMUP", "SATURATED", "switch_message"]

#: forgetting factor of the evidence sums per sample (memory about 1 / (1 - FORGET) = 50 samples)
FORGET = 0.98
#: residual-energy ratio that moves the decision (measured on the paper's loop: at most 1.8 for
#: the true hypothesis, above 1e4 for the wrong one within 10 samples of the first torque)
RATIO = 20.0
#: samples of evidence before the first decision
WARMUP = 5
#: share of recent samples with the torque at its limit above which, compensating without decisive
#: evidence, the detector goes back to 0
SATURATED = 0.5


class AxisEvidence:
    """The regression sums of one actuated axis (rates in rad/s, torques in N m)."""

    __slots__ = ("w1", "w2", "u1", "u2", "u3", "seen", "n", "sxx0", "sxx1", "sx0y", "sx1y", "syy")

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.w1 = self.w2 = 0.0                 # omega(k-1), omega(k-2)
        self.u1 = self.u2 = self.u3 = 0.0       # u(k-1), u(k-2), u(k-3): 0 before the first output
        self.seen = 0                           # rates seen
        self.n = 0                              # samples of evidence
        self.sxx0 = self.sxx1 = self.sx0y = self.sx1y = self.syy = 0.0

    def observe(self, omega: float) -> None:
        """Take omega(k) (before u(k) is known)."""
        if self.seen >= 2:
            y = (omega - self.w1) - (self.w1 - self.w2)
            x0 = self.u1 - self.u2
            x1 = self.u2 - self.u3
            f = FORGET
            self.sxx0 = f * self.sxx0 + x0 * x0
            self.sxx1 = f * self.sxx1 + x1 * x1
            self.sx0y = f * self.sx0y + x0 * y
            self.sx1y = f * self.sx1y + x1 * y
            self.syy = f * self.syy + y * y
            self.n += 1
        self.seen += 1
        self.w2 = self.w1
        self.w1 = omega

    def output(self, u: float) -> None:
        """Take the torque u(k) output at this sample."""
        self.u3 = self.u2
        self.u2 = self.u1
        self.u1 = u

    def residuals(self) -> tuple[float, float]:
        """(R0, R1): the residual energies of the two hypotheses' fits."""
        r0 = self.syy - self.sx0y * self.sx0y / self.sxx0 if self.sxx0 > 0.0 else self.syy
        r1 = self.syy - self.sx1y * self.sx1y / self.sxx1 if self.sxx1 > 0.0 else self.syy
        return r0, r1


class DelayDetector:
    """The decision over the actuated axes (``axes``: their indices, 0 and/or 1).

    Per sample: :meth:`observe` with the measured rates, then read :attr:`delay` (the delay to
    compensate in this sample), then :meth:`output` with the torques. :attr:`switched` is True
    in the sample whose :meth:`observe` moved the decision; :attr:`switch_k` and
    :attr:`switch_ratio` say from which sample and on what evidence (R_old / R_new);
    :attr:`switch_saturated` that the last switch was the fall-back to 0 of a torque at its limit.
    """

    def __init__(self, axes):
        self.axes = tuple(axes)
        self.evidence = [AxisEvidence(), AxisEvidence()]
        self.reset()

    def reset(self) -> None:
        for e in self.evidence:
            e.reset()
        self.delay = 0
        self.switched = False
        self.switch_k = -1
        self.switch_ratio = 0.0
        self.switch_saturated = False
        self.saturation = 0.0  # share of recent samples with a torque at its limit

    def observe(self, k: int, omega) -> int:
        """Take the rates omega(k) of both axes at sample ``k``; returns the delay to use."""
        r0 = r1 = 0.0
        for ax in self.axes:
            e = self.evidence[ax]
            e.observe(omega[ax])
            a, b = e.residuals()
            r0 += a
            r1 += b
        self.switched = False
        if self.axes and self.evidence[self.axes[0]].n >= WARMUP:
            if self.delay == 0 and r0 > RATIO * r1:
                self._switch(k, 1, r0 / r1 if r1 > 0.0 else float("inf"))
            elif self.delay == 1 and r1 > RATIO * r0:
                self._switch(k, 0, r1 / r0 if r0 > 0.0 else float("inf"), False)
            elif self.delay == 1 and self.saturation > SATURATED and not r0 > RATIO * r1:
                self._switch(k, 0, r1 / r0 if r0 > 0.0 else float("inf"), True)
        return self.delay

    def _switch(self, k: int, delay: int, ratio: float, saturated: bool = False) -> None:
        self.delay = delay
        self.switched = True
        self.switch_k = k
        self.switch_ratio = ratio
        self.switch_saturated = saturated
        if saturated:
            self.saturation = 0.0

    def output(self, u, saturated: bool = False) -> None:
        """Take the torques u(k) of both axes (a passive axis's is 0); ``saturated``: one of them
        is at its limit."""
        for ax in self.axes:
            self.evidence[ax].output(u[ax])
        self.saturation = FORGET * self.saturation + (1.0 - FORGET) * (1.0 if saturated else 0.0)


def switch_message(delay: int, k: int, Ts: float, ratio: float, saturated: bool = False) -> str:
    """The logEvents message of a switch to ``delay`` at sample ``k`` (both FMUs say this; the
    C kernel's ``adob_delay_message`` formats the same words)."""
    if delay == 1:
        found = "the torque reaches the plant one sample after it is output (a Jacobi master at h = Ts)"
        action = "compensating a one-sample output delay"
    elif saturated:
        found = "the torque stayed at its limit without decisive evidence of a late output"
        action = "no output delay compensation"
    else:
        found = "the torque reaches the plant in the sample it is output"
        action = "no output delay compensation"
    return (f"output_delay = auto: {found}; {action} from sample {k} (t = {k * Ts:.6g} s); evidence: "
            f"residual ratio {ratio:.3g} of the other hypothesis over the last ~50 samples")
