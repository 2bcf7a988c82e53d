"""The compiled kernel's configuration, by name: the one table both sides are built from.

:data:`KERNEL_CONFIG` lists every field of the C struct ``AdobConfig`` (``adob_config.h``, which
``attractor-dob build`` generates from this table and :mod:`dobcore.fmu.exchange`, see
``harness/build/kernel_header.py``), in struct order, with its C type and meaning. :func:`kernel_config`
maps validated :class:`~dobcore.params.ControllerParams` to a dict of exactly these names; the
binding (``_ckernel.Kernel(**config)``) takes keywords only, refuses a missing or unknown name, and
exports the names it was compiled with as ``CONFIG_NAMES``, which :mod:`dobcore.kernel.compiled` compares
with this table when it imports the kernel. Units: s, rad, rad/s, kg m^2, N m.
"""
from __future__ import annotations

from dobcore.observer import discretise_lowpass
from dobcore.params import ControllerParams

__all__ = ["KERNEL_CONFIG", "KIND_CODES", "CONFIG_NAMES", "kernel_config"]

#: predictor name -> the kernel's kind code (``attractor_literal`` runs the attractor kernel)
KIND_CODES = {"none": 0, "estimate": 1, "linear": 2, "attractor": 3, "attractor_literal": 3}

#: (name, C type, meaning) of each field of AdobConfig, in struct order. C types: double, int
#: (flags are int 0/1), long (sizes and counts that may exceed an int).
KERNEL_CONFIG: tuple[tuple[str, str, str], ...] = (
    ("Ts", "double", "sampling time, s"),
    ("pole", "double", "observer low-pass: pole of the discretised g/(s+g)"),
    ("gain", "double", "observer low-pass: gain of the discretised g/(s+g)"),
    ("Jn1", "double", "nominal inertia of axis 1, constant part, kg m^2"),
    ("Jn1_cos", "double", "nominal inertia of axis 1, part times cos(theta2), kg m^2"),
    ("Jn2", "double", "nominal inertia of axis 2, constant part, kg m^2"),
    ("Jn2_cos", "double", "nominal inertia of axis 2, part times cos(theta2), kg m^2"),
    ("kp1", "double", "PD proportional gain of axis 1, 1/s^2"),
    ("kd1", "double", "PD derivative gain of axis 1, 1/s"),
    ("tau_max1", "double", "torque limit of axis 1, N m"),
    ("kp2", "double", "PD proportional gain of axis 2, 1/s^2"),
    ("kd2", "double", "PD derivative gain of axis 2, 1/s"),
    ("tau_max2", "double", "torque limit of axis 2, N m"),
    ("actuated1", "int", "axis 1 has a motor (flag)"),
    ("actuated2", "int", "axis 2 has a motor (flag)"),
    ("ref_internal", "int", "reference generated inside (1) or read from the inputs (0)"),
    ("ref_amp1", "double", "internal reference amplitude of axis 1, rad"),
    ("ref_freq1", "double", "internal reference frequency of axis 1, Hz"),
    ("ref_amp2", "double", "internal reference amplitude of axis 2, rad"),
    ("ref_freq2", "double", "internal reference frequency of axis 2, Hz"),
    ("ref_ramp", "double", "internal reference ramp time, s"),
    ("kind", "int", "predictor kind code (KIND_CODES)"),
    ("q", "int", "attractor: embedding dimension"),
    ("N", "int", "attractor: number of neighbours"),
    ("lag", "int", "attractor: embedding delay, samples"),
    ("theiler", "int", "attractor: Theiler window, samples"),
    ("cap", "long", "attractor: library capacity, rows"),
    ("reseed_every", "long", "attractor: samples between exact neighbour searches"),
    ("min_library", "long", "attractor: rows before the predictor switches on"),
    ("prior", "double", "attractor: value the ridge pulls the first coefficient toward"),
    ("ridge", "double", "attractor: ridge weight"),
    ("gate2", "double", "attractor: squared distance gate over all q coordinates"),
    ("nearest", "int", "attractor: nearest-neighbour expansion (flag)"),
    ("exact", "int", "attractor: exact neighbour search (flag)"),
    ("lstsq", "int", "attractor: least-squares solver (flag)"),
    ("output_delay", "int", "compensate a one-sample output delay (0 or 1)"),
    ("blend_alpha", "double", "attractor: weight of the evidence blend's averages (0: no blend)"),
    ("rate_angle", "int", "rate from the sampled angle: 0 measured (input), 1 angle, 2 angle_lead"),
)

CONFIG_NAMES = tuple(name for name, _, _ in KERNEL_CONFIG)


def kernel_config(p: ControllerParams) -> dict:
    """The kernel's configuration for validated parameters ``p``: a dict keyed by
    :data:`CONFIG_NAMES`. The attractor fields carry ``p.attractor``'s values whatever the
    predictor kind (the kernel reads them only for the attractor kind)."""
    pole, gain = discretise_lowpass(p.dob_cutoff, p.Ts)
    a = p.attractor
    n = a.run_numbers(p.Ts)
    config = {
        "Ts": p.Ts, "pole": pole, "gain": gain,
        "Jn1": p.Jn1, "Jn1_cos": p.Jn1_cos, "Jn2": p.Jn2, "Jn2_cos": p.Jn2_cos,
        "kp1": p.kp1, "kd1": p.kd1, "tau_max1": p.tau_max1,
        "kp2": p.kp2, "kd2": p.kd2, "tau_max2": p.tau_max2,
        "actuated1": int(p.actuated1), "actuated2": int(p.actuated2),
        "ref_internal": int(p.ref_source == "internal"),
        "ref_amp1": p.ref_amp1, "ref_freq1": p.ref_freq1,
        "ref_amp2": p.ref_amp2, "ref_freq2": p.ref_freq2, "ref_ramp": p.ref_ramp,
        "kind": KIND_CODES[p.predictor],
        "q": a.q, "N": a.N, "lag": n.lag, "theiler": n.theiler, "cap": a.library_size,
        "reseed_every": n.reseed_every, "min_library": a.min_library,
        "prior": n.prior, "ridge": a.ridge, "gate2": n.gate2,
        "nearest": int(a.expansion == "nearest"), "exact": int(a.search == "exact"),
        "lstsq": int(a.solver == "lstsq"),
        "output_delay": int(p.output_delay),
        "blend_alpha": n.blend_alpha if p.predictor == "attractor" else 0.0,
        "rate_angle": ("input", "angle", "angle_lead").index(p.rate_source),
    }
    assert tuple(config) == CONFIG_NAMES, "kernel_config and KERNEL_CONFIG disagree"
    return config
