"""Function size and complexity of the production code (harness/, fmu_src/, plant_model/; not tests or
benchmarks), measured by lizard: no function over 60 lines of code or cyclomatic complexity 15 unless a
``shape:`` comment at its definition says why (a flat table of checks, one per field, is a reason; a long
function is not). Every offender is listed at once."""
from __future__ import annotations

from pathlib import Path

import lizard  # the test extra installs it (pyproject.toml)

REPO = Path(__file__).resolve().parents[2]
ROOTS = ("harness", "fmu_src", "plant_model")
SKIP_PARTS = {"bench", "__pycache__", "build"}
MAX_NLOC, MAX_CCN = 60, 15
GENERATED = ("adob_config.h", "adob_vars.h", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def _sources():
    for root in ROOTS:
        for path in sorted((REPO / root).rglob("*")):
            if path.suffix not in (".py", ".c", ".h") or SKIP_PARTS & set(path.parts) or path.name in GENERATED:
                continue
            yield path


def _reason(lines: list[str], start: int) -> str | None:
    """The ``shape:`` reason in the three lines above a function's first line or its first three lines."""
    for line in lines[max(0, start - 4): start + 3]:
        if "shape:" in line:
            return line.split("shape:", 1)[1].strip(" */#")
    return None


def test_no_long_or_complex_function_without_a_reason():
    offenders = []
    for path in _sources():
        info = lizard.analyze_file(str(path))
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
        for f in info.function_list:
            if f.nloc <= MAX_NLOC and f.cyclomatic_complexity <= MAX_CCN:
                continue
            if _reason(lines, f.start_line - 1):
                continue
            offenders.append(f"{path.relative_to(REPO)}:{f.start_line} {f.name}: {f.nloc} lines, "
                             f"complexity {f.cyclomatic_complexity}")
    assert not offenders, (f"{len(offenders)} functions over {MAX_NLOC} lines or complexity {MAX_CCN} with no "
                           "'shape:' reason at their definition:\n" + "\n".join(offenders))


def test_reasons_are_words_not_placeholders():
    for path in _sources():
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if "shape:" in line:
                reason = line.split("shape:", 1)[1].strip(" */#")
                assert len(reason.split()) >= 4, f"{path.relative_to(REPO)}:{n}: 'shape:' needs a reason, not {reason!r}"
