"""The compiled kernel under AddressSanitizer and UBSan: every path of it exercised once
(tests/support/kernel_exercise.py) with the extension built with -fsanitize=address,undefined,
in a subprocess whose Python preloads the sanitizer runtimes. A buffer overrun, a use after
free or undefined behaviour makes the subprocess fail. The same run feeds the state reader
(Kernel.set_state) tens of thousands of mutated images of real states (every 8-byte word
overwritten with extreme values, truncations, bit flips) and runs samples on the accepted ones."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CORE = REPO / "fmu_src" / "dobcore"


def _runtime(name: str) -> str | None:
    out = subprocess.run(["gcc", f"-print-file-name={name}"], capture_output=True, text=True).stdout.strip()
    return out if out and os.path.isabs(out) and os.path.isfile(out) else None


@pytest.mark.slow
def test_kernel_is_clean_under_asan_and_ubsan(tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    asan, ubsan = _runtime("libasan.so"), _runtime("libubsan.so")
    if not (asan and ubsan):
        pytest.skip("gcc's sanitizer runtimes are not installed")
    pkg = tmp_path / "dobcore"
    pkg.mkdir()
    for f in CORE.glob("*.py"):
        shutil.copy(f, pkg / f.name)
    so = pkg / ("_ckernel" + sysconfig.get_config_var("EXT_SUFFIX"))
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-g", "-fsanitize=address,undefined",
                    "-fno-omit-frame-pointer", "-fno-sanitize-recover=all", "-ffp-contract=off",
                    f"-I{sysconfig.get_paths()['include']}", str(CORE / "_ckernel.c"), "-o", str(so)],
                   check=True, capture_output=True)
    env = dict(os.environ, LD_PRELOAD=f"{asan}:{ubsan}", ASAN_OPTIONS="detect_leaks=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    res = subprocess.run([sys.executable, str(REPO / "tests" / "support" / "kernel_exercise.py"),
                          str(tmp_path)], capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert "ERROR: AddressSanitizer" not in res.stderr and "runtime error" not in res.stderr
    assert res.stdout.count("ok ") == 17 + 5, res.stdout  # 17 paths, 5 state-reader configurations
    for line in res.stdout.splitlines():
        if "fuzz" in line:
            print(line)  # the counts per configuration (pytest -s shows them)
    totals = dict(re.findall(r"(\w+)=(\d+)", res.stdout.split("fuzz total:")[1]))
    cases, refused, accepted = (int(totals[k]) for k in ("cases", "refused", "accepted"))
    assert cases == refused + accepted and cases >= 5000
    assert refused > 0.5 * cases and accepted > 0, totals
