"""An incremental encoder between the plant and the controller: quantized angles, and rates by
backward difference of the quantized angle (or the rig's own rate).

Most rigs have no tachometer. A scenario's ``[encoder]`` table makes the harness give the
controller what such a rig gives it::

    [encoder]
    bits = 14             # counts per revolution 2^bits: LSB = 2 pi / 2^bits rad
    rate = "difference"   # difference | input
    seed = 1              # optional: where the counts' edges lie (default: an edge at 0)

At every controller sample t_k each measured angle is the nearest whole count,
``Q(theta) = LSB * rint((theta - o) / LSB) + o`` where the offset ``o`` of each joint (rad,
where the encoder's counts lie against the angle's zero: 0 without a seed, else drawn uniform
in [-LSB/2, LSB/2) by ``numpy.random.default_rng(seed)``, joint 1 then joint 2) is what differs
between two mountings of the same encoder (round half to even: numpy's ``rint``, C's ``nearbyint``;
error uniform in +-LSB/2, standard deviation LSB / sqrt(12): 0.111 mrad at 14 bits, 0.443 mrad
at 12). With ``rate = "difference"`` each measured rate is the backward difference of its
quantized angle, ``(Q(theta(t_k)) - Q(theta(t_k-1))) / Ts`` (0 at k = 0: no earlier count), a
noise of about sqrt(2) LSB / (sqrt(12) Ts) rad/s; with ``rate = "input"`` the rig's own rate is
passed through, and a ``[noise]`` table's ``omega_sigma`` adds white noise to it. A ``[noise]``
table's draws are added after the encoder (so ``theta_sigma`` is extra angle noise). The
encoder is read at t_k and its values held over the sample's communication steps (a sampled
sensor). The record keeps the true state and what the controller read as ``*_meas``.

:meth:`Encoder.arrays` gives the plant-output-indexed arrays both runners of
:mod:`harness.engine.master` use (``harness/engine/_cosim.c`` and the Python runner make the same float
operations in the same order), :meth:`Encoder.reader` the per-sample function of
:func:`harness.engine.reference.run_reference_loop`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Encoder", "ENCODER_KEYS", "ENCODER_ARRAYS", "read_sample", "RATES", "check_encoder_table", "encoder_of",
           "EncoderError"]

#: How the measured rate is formed.
RATES = ("difference", "input")
#: keys of ``[encoder]`` and their types
ENCODER_KEYS = {"bits": int, "rate": str, "seed": int}
#: the encoder's resolution range (bits per revolution)
BITS_RANGE = (4, 32)
#: the arrays of :meth:`Encoder.arrays` (the loop plan's attributes of these names)
ENCODER_ARRAYS = ("enc_lsb", "enc_off", "enc_src", "enc_prev", "enc_hold")
#: the angles and the rates they give, by plant output name
_AXES = (("theta1", "omega1"), ("theta2", "omega2"))


class EncoderError(ValueError):
    """An ``[encoder]`` setting is wrong; the message names the key and what is allowed."""


@dataclass(frozen=True)
class Encoder:
    """An encoder of ``bits`` counts per revolution on both joints; ``rate`` is
    ``"difference"`` (backward difference of the quantized angle) or ``"input"`` (the rig's
    rate passed through); ``seed`` draws the counts' offsets (None: 0)."""

    bits: int = 14
    rate: str = "difference"
    seed: int | None = None

    @property
    def lsb(self) -> float:
        """One count (rad): 2 pi / 2^bits."""
        return 2.0 * math.pi / float(2 ** self.bits)

    @property
    def offsets(self) -> tuple[float, float]:
        """The counts' offsets (rad) of joints 1 and 2."""
        if self.seed is None:
            return (0.0, 0.0)
        u = np.random.default_rng(self.seed).uniform(-0.5, 0.5, 2)
        return tuple(float(v) * self.lsb for v in u)

    def arrays(self, names) -> dict:
        """For plant outputs ``names``: ``enc_lsb`` (the count of each output, 0 = not
        quantized), ``enc_off`` (its offset, rad), ``enc_src`` (for a rate formed by difference, the index in ``names`` of its
        angle, else -1) and the state buffers ``enc_prev`` (the quantized values of the
        previous sample) and ``enc_hold`` (what the controller reads this sample), float64."""
        names = list(names)
        lsb, src = np.zeros(len(names)), np.full(len(names), -1.0)
        off = np.zeros(len(names))
        for (angle, rate), o in zip(_AXES, self.offsets):
            if angle in names:
                lsb[names.index(angle)] = self.lsb
                off[names.index(angle)] = o
                if self.rate == "difference" and rate in names:
                    src[names.index(rate)] = float(names.index(angle))
        return {"enc_lsb": lsb, "enc_off": off, "enc_src": src, "enc_prev": np.zeros(len(names)),
                "enc_hold": np.zeros(len(names))}

    def reader(self, Ts: float):
        """A function ``read(k, theta1, theta2, omega1, omega2) -> the four values the
        controller reads at sample k`` (the reference loop's encoder; the same operations as
        :func:`read_sample`)."""
        a = self.arrays(("theta1", "theta2", "omega1", "omega2"))

        def read(k, *x):
            return tuple(read_sample(a, np.array(x, dtype=float), k, Ts).tolist())
        return read


def read_sample(a: dict, outputs: np.ndarray, k: int, Ts: float) -> np.ndarray:
    """The encoder of arrays ``a`` (:meth:`Encoder.arrays`) read at sample ``k`` from the
    plant's ``outputs``: ``a["enc_hold"]`` filled and returned, ``a["enc_prev"]`` advanced.
    The operations of ``harness/engine/_cosim.c``'s ``read_encoder``, element by element."""
    lsb, src, prev, hold = a["enc_lsb"], a["enc_src"], a["enc_prev"], a["enc_hold"]
    off = a["enc_off"]
    quant = outputs.copy()
    on = lsb > 0
    quant[on] = lsb[on] * np.rint((outputs[on] - off[on]) / lsb[on]) + off[on]
    hold[:] = quant
    for q in np.flatnonzero(src >= 0):
        s = int(src[q])
        hold[q] = 0.0 if k == 0 else (quant[s] - prev[s]) / Ts
    prev[:] = quant
    return hold


def check_encoder_table(table: dict, where: str = "encoder") -> dict:
    """The ``[encoder]`` table checked (known keys, types, bits in :data:`BITS_RANGE`, rate in
    :data:`RATES`), as plain data."""
    out = {}
    for k, v in table.items():
        if k not in ENCODER_KEYS:
            raise EncoderError(f"{where}.{k}: unknown key (known: {', '.join(ENCODER_KEYS)})")
        want = ENCODER_KEYS[k]
        if want is int and (isinstance(v, bool) or not isinstance(v, int)):
            raise EncoderError(f"{where}.{k} = {v!r}: a whole number is required")
        if want is str and not isinstance(v, str):
            raise EncoderError(f"{where}.{k} = {v!r}: a string is required")
        out[k] = v
    lo, hi = BITS_RANGE
    if table and "bits" not in out:
        raise EncoderError(f"{where}.bits is missing: the counts per revolution as a power of "
                           f"two ({lo}..{hi})")
    if "bits" in out and not lo <= out["bits"] <= hi:
        raise EncoderError(f"{where}.bits = {out['bits']!r}: a whole number in {lo}..{hi} "
                           f"(counts per revolution 2^bits)")
    if out.get("seed", 0) < 0:
        raise EncoderError(f"{where}.seed = {out['seed']!r}: a seed is >= 0")
    if out.get("rate", "difference") not in RATES:
        raise EncoderError(f"{where}.rate = {out['rate']!r}: allowed {', '.join(RATES)}")
    return out


def encoder_of(scenario) -> Encoder | None:
    """The scenario's (or a RunSpec's) encoder, or None when it has no ``[encoder]`` table."""
    table = getattr(scenario, "encoder", None) or {}
    if not table:
        return None
    seed = table.get("seed")
    return Encoder(int(table["bits"]), str(table.get("rate", "difference")),
                   None if seed is None else int(seed))
