"""The command line's start-up imports no compiled code: ``attractor-dob build`` must run where the
compiled kernel is stale (a checkout after a pull that changed the kernel's tables) or missing,
since building it is what the command is for."""
from __future__ import annotations

import subprocess
import sys


def test_parser_loads_without_the_compiled_kernel_or_the_master_loop():
    probe = ("import sys; from harness.cli import build_parser; build_parser(); "
             "print(sorted(m for m in sys.modules if m.endswith(('_ckernel', '_cosim', 'kernel.compiled'))))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
