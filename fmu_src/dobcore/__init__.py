"""The attractor-predictor disturbance observer in three layers.

The package itself is the specification (numpy/scipy/python-control): the readable reference
the compiled kernel is tested against. Nothing in it imports FMI.

errors      exceptions with messages that name the parameter, the value and what is allowed
params      validated parameter objects (controller, observer, predictor)
signals     what a sample reads and produces: the exchange layout, ControllerOutput
observer    the discrete disturbance observer (DOB)
embedding   delay-coordinate embedding (eq. 2) and the bounded attractor library
predictors  none / estimate / linear (eq. 10) / attractor (eq. 4) behind one protocol
control_law reference generator, acceleration-level PD and the torque law
controller  one sampled controller: observer + predictor + PD per axis

``dobcore.kernel``: the one fast implementation (``kernel.compiled``: the same controller with its
per-sample path in C, adob_kernel.c bound by _ckernel.c, built by ``attractor-dob build``;
``kernel.config``: the kernel's configuration by name, the fields of its C struct AdobConfig).

``dobcore.fmu``: what an FMU adapter needs, standard library only (``fmu.variables``, the one
variable table; ``fmu.exchange``, the buffer's hand-over to the native loader; ``fmu.clock``;
``fmu.state_format``; ``fmu.runtime``, which picks the backend).
"""
from .errors import DobError, InputError, ParameterError

__all__ = ["DobError", "InputError", "ParameterError"]
__version__ = "0.1.0"
