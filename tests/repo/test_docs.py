"""The README and docs/*.md: the README's interface table is the generated one, and every repo path
or relative link they mention exists."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from dobcore.fmu.variables import VARIABLES
from harness.docs_tables import BEGIN, BEGIN_ALL, END, END_ALL, controller_table

REPO = Path(__file__).resolve().parents[2]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
_LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
#: a path in one of the repo's folders (dist/ and out/ are written by the build and the runs: not checked);
#: ``dobcore/...`` is short for ``fmu_src/dobcore/...``
_TOKEN = re.compile(r"(?<![\w./-])((?:fmu_src|harness|plant_model|tests|docs|\.ci|dobcore)/[\w./-]*[\w/])")


def test_readme_interface_table_is_generated():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    assert text[start:end].strip("\n") == controller_table(), "run: python -m harness.docs_tables"


def test_parameters_page_lists_every_variable_and_the_readme_the_rest():
    text = (REPO / "docs" / "fmu" / "parameters.md").read_text(encoding="utf-8")
    start, end = text.index(BEGIN_ALL) + len(BEGIN_ALL), text.index(END_ALL)
    assert text[start:end].strip("\n") == controller_table(every=True), "run: python -m harness.docs_tables"
    every, readme = controller_table(every=True), controller_table()
    for v in VARIABLES:
        assert f"| `{v.name}` |" in every
        hidden = v.advanced or v.causality == "local"
        assert (f"| `{v.name}` |" in readme) != hidden, v.name
        assert v.description.startswith("advanced: ") == v.advanced, v.name
    assert sum(v.advanced for v in VARIABLES) == 10


def _cited(page: Path):
    text = page.read_text(encoding="utf-8")
    for m in _LINK.finditer(text):
        target = m.group(1)
        if "://" in target or target.startswith("mailto:"):
            continue
        yield target, (page.parent / target)
    for m in _TOKEN.finditer(text):
        p = m.group(1).rstrip(".")
        if any(c in p for c in "<>*{}$"):
            continue
        yield p, REPO / ("fmu_src/" + p if p.startswith("dobcore/") else p)


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(REPO).as_posix() for p in PAGES])
def test_cited_paths_exist(page):
    missing = sorted({cited for cited, path in _cited(page) if not path.exists()})
    assert not missing, f"{page.name} cites paths that do not exist: {missing}"
