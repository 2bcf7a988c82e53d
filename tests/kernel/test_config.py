"""The named configuration between Python and the compiled kernel (dobcore.kernel.config,
adob_config.h): the committed header is the generated one, the kernel takes every field by name
and refuses a missing, unknown or mistyped one naming it, and the binding's names are the table's."""
from __future__ import annotations

import pytest

from dobcore.kernel import compiled
from dobcore.signals import EXCHANGE_INPUTS, EXCHANGE_OUTPUTS
from dobcore.kernel.config import CONFIG_NAMES, KERNEL_CONFIG, kernel_config
from dobcore.params import ControllerParams
from harness.build.kernel_header import HEADER, header_text

pytestmark = pytest.mark.skipif(not compiled.kernel_available(), reason="compiled kernel not built")


def test_committed_header_is_the_generated_one():
    assert HEADER.read_text(encoding="utf-8") == header_text(), \
        "fmu_src/dobcore/adob_config.h is stale: run python -m harness.build.kernel_header"


def test_binding_names_are_the_tables():
    ck = compiled._ckernel
    assert tuple(ck.CONFIG_NAMES) == CONFIG_NAMES == tuple(n for n, _, _ in KERNEL_CONFIG)
    assert tuple(ck.INPUT_NAMES) == EXCHANGE_INPUTS
    assert tuple(ck.OUTPUT_NAMES) == EXCHANGE_OUTPUTS


@pytest.mark.parametrize("predictor", ["none", "estimate", "linear", "attractor"])
def test_config_has_every_field_of_its_type(predictor):
    config = kernel_config(ControllerParams(predictor=predictor).validate())
    assert tuple(config) == CONFIG_NAMES
    for name, ctype, _ in KERNEL_CONFIG:
        assert isinstance(config[name], float if ctype == "double" else int), name


def _config():
    return kernel_config(ControllerParams().validate())


def test_missing_field_is_named():
    config = _config()
    del config["gate2"]
    with pytest.raises(TypeError, match="misses the configuration field gate2"):
        compiled._ckernel.Kernel(**config)


def test_unknown_field_is_named():
    with pytest.raises(TypeError, match="unknown configuration field 'gate'"):
        compiled._ckernel.Kernel(**_config(), gate=0.1)


def test_positional_arguments_are_refused():
    with pytest.raises(TypeError, match="keywords only"):
        compiled._ckernel.Kernel(*_config().values())


def test_integer_field_given_a_float_is_refused():
    config = _config()
    config["q"] = 3.0
    with pytest.raises(TypeError, match="field q must be an int"):
        compiled._ckernel.Kernel(**config)


def test_kernel_checks_what_it_needs():
    config = _config()
    config["q"] = 33
    with pytest.raises(ValueError, match=r"q = 33 is not allowed by the compiled kernel: 1\.\.32"):
        compiled._ckernel.Kernel(**config)
    config = _config()
    config["output_delay"] = 2
    with pytest.raises(ValueError, match=r"output_delay = 2 is not allowed: -1 \(auto\), 0 or 1"):
        compiled._ckernel.Kernel(**config)


def test_each_field_reaches_the_kernel():
    """Changing one gain changes the torque (a swapped or dropped field would not)."""
    def first_torque(**change):
        p = ControllerParams(predictor="estimate", **change).validate()
        return compiled.CompiledController(p).sample(0.01, 0.02, 0.1, 0.2).tau1
    base = first_torque()
    assert first_torque(kp1=2 * ControllerParams().kp1) != base
    assert first_torque(kd1=2 * ControllerParams().kd1) != base
