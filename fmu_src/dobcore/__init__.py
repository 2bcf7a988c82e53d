"""Pure core of the attractor-predictor disturbance observer (numpy/scipy/python-control only).

Nothing here imports FMI: the FMU adapter (``fmu_src/attractor_dob_fmu.py``) and the harness
delegate to these modules.

Modules
-------
errors      exceptions with messages that name the parameter, the value and what is allowed
params      validated parameter objects (controller, observer, predictor)
observer    the discrete disturbance observer (DOB)
embedding   delay-coordinate embedding (eq. 2) and the bounded attractor library
predictors  none / estimate / linear (eq. 10) / attractor (eq. 4) behind one protocol
control_law reference generator, acceleration-level PD and the torque law
controller  one sampled controller: observer + predictor + PD per axis; make_controller picks
            the backend
compiled    the same controller with its per-sample path in C (adob_kernel.c, the algorithm in
            plain C, bound by _ckernel.c; built by ``attractor-dob build``)
kernel_config  the kernel's configuration by name (the fields of its C struct AdobConfig)
exchange    hand-over of the FMU slave's input/output buffer to the FMU's native loader
"""
from .errors import DobError, InputError, ParameterError

__all__ = ["DobError", "InputError", "ParameterError"]
__version__ = "0.1.0"
