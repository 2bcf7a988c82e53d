"""The compiled kernel under AddressSanitizer and UBSan: every path of it exercised once
(tests/support/kernel_exercise.py) with the extension built with -fsanitize=address,undefined,
in a subprocess whose Python preloads the sanitizer runtimes. A buffer overrun, a use after
free or undefined behaviour makes the subprocess fail. The same run feeds the state reader
(Kernel.set_state) tens of thousands of mutated images of real states (every 8-byte word
overwritten with extreme values, truncations, bit flips) and runs samples on the accepted ones."""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CORE = REPO / "fmu_src" / "dobcore"


def _runtime(name: str) -> str | None:
    out = subprocess.run(["gcc", f"-print-file-name={name}"], capture_output=True, text=True).stdout.strip()
    return out if out and os.path.isabs(out) and os.path.isfile(out) else None


def _build_kernel(folder: Path, *flags: str) -> None:
    """A copy of the dobcore package in ``folder`` with its extension compiled with ``flags``."""
    pkg = folder / "dobcore"
    pkg.mkdir()
    for f in CORE.glob("*.py"):
        shutil.copy(f, pkg / f.name)
    so = pkg / ("_ckernel" + sysconfig.get_config_var("EXT_SUFFIX"))
    subprocess.run(["gcc", "-shared", "-fPIC", "-ffp-contract=off", *flags, f"-I{sysconfig.get_paths()['include']}",
                    str(CORE / "_ckernel.c"), "-o", str(so)], check=True, capture_output=True)


@pytest.mark.slow
def test_kernel_is_clean_under_asan_and_ubsan(tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    asan, ubsan = _runtime("libasan.so"), _runtime("libubsan.so")
    if not (asan and ubsan):
        pytest.skip("gcc's sanitizer runtimes are not installed")
    _build_kernel(tmp_path, "-O1", "-g", "-fsanitize=address,undefined", "-fno-omit-frame-pointer",
                  "-fno-sanitize-recover=all")
    env = dict(os.environ, LD_PRELOAD=f"{asan}:{ubsan}", ASAN_OPTIONS="detect_leaks=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    res = subprocess.run([sys.executable, str(REPO / "tests" / "support" / "kernel_exercise.py"),
                          str(tmp_path)], capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert "ERROR: AddressSanitizer" not in res.stderr and "runtime error" not in res.stderr
    assert res.stdout.count("ok ") == 21 + 6, res.stdout  # 21 paths (2 of output_delay = auto), 6 state-reader configurations
    for line in res.stdout.splitlines():
        if "fuzz" in line:
            print(line)  # the counts per configuration (pytest -s shows them)
    totals = dict(re.findall(r"(\w+)=(\d+)", res.stdout.split("fuzz total:")[1]))
    cases, refused, accepted = (int(totals[k]) for k in ("cases", "refused", "accepted"))
    assert cases == refused + accepted and cases >= 5000
    assert refused > 0.5 * cases and accepted > 0, totals


#: in a subprocess, with the dobcore package of folder argv[1]: a controller of both axes (attractor,
#: output_delay = 1) after 700 samples writes its state image to argv[2]; with argv[3], the image in that file is
#: restored into a fresh controller, whose image written back is printed as its sha256
_IMAGE_SCRIPT = """
import hashlib, math, sys
sys.path.insert(0, sys.argv[1])
from dobcore.kernel.compiled import CompiledController
from dobcore.params import AttractorParams, ControllerParams
p = ControllerParams(actuated2=True, output_delay=1, attractor=AttractorParams(library_size=300, min_library=50))
c = CompiledController(p)
for k in range(700):
    t = 0.01 * k
    c.sample(0.3 * math.sin(4.4 * t), math.sin(2.8 * t), 1.32 * math.cos(4.4 * t), 2.8 * math.cos(2.8 * t))
open(sys.argv[2], "wb").write(c._kernel.state())
if len(sys.argv) > 3:
    other = CompiledController(p)
    other._kernel.set_state(open(sys.argv[3], "rb").read())
    print(hashlib.sha256(other._kernel.state()).hexdigest())
"""


def test_the_byte_by_byte_path_of_a_big_endian_machine_writes_and_reads_the_same_image(tmp_path):
    """The kernel built with -DADOB_LITTLE_ENDIAN=0 (each 8-byte field assembled byte by byte, what a big-endian
    machine compiles) writes the same image as the build in use (the bytes of the values as they are) after the
    same samples, and reads that build's image back into the same bytes."""
    from dobcore.kernel.compiled import kernel_available

    if shutil.which("gcc") is None or not kernel_available():
        pytest.skip("gcc or the kernel build (attractor-dob build) not available")
    _build_kernel(tmp_path, "-O2", "-DADOB_LITTLE_ENDIAN=0")
    script = tmp_path / "image.py"
    script.write_text(_IMAGE_SCRIPT)
    mine, theirs = tmp_path / "mine.bin", tmp_path / "theirs.bin"
    subprocess.run([sys.executable, str(script), str(CORE.parent), str(mine)], check=True)
    back = subprocess.run([sys.executable, str(script), str(tmp_path), str(theirs), str(mine)], check=True,
                          capture_output=True, text=True)
    assert mine.read_bytes() == theirs.read_bytes()
    assert back.stdout.strip() == hashlib.sha256(mine.read_bytes()).hexdigest()
