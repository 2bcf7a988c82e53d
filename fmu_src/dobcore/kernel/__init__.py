"""The one fast implementation of the controller and its binding: the C kernel
(``fmu_src/dobcore/adob_kernel.c``, compiled as ``dobcore._ckernel``) behind
:class:`dobcore.kernel.compiled.CompiledController`, and the kernel's configuration table
(:mod:`dobcore.kernel.config`, from which ``adob_config.h`` is generated). Standard library only."""
