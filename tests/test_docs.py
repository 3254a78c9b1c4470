"""The project's texts: they speak of the project, their links resolve, the README stays short.

* No reference to a work item ("issue 12", "issue #3", "the issue's bound") in the README, the docs, the
  package, the benchmarks or the notebooks: the texts describe the project, not where its work was planned.
* Every relative link and image of README.md and docs/*.md points to an existing file, and a ``#anchor`` on a
  Markdown page to one of its headings (GitHub's slugs); every docs page is linked from the README.
* README.md is under 250 lines; docs/paper_differences.md numbers its items 1, 2, ... without a gap (code,
  tests and captions cite them by number).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOC_PAGES = sorted((ROOT / "docs").glob("*.md"))
MAX_README_LINES = 250

#: "issue 12", "issues 4 and 5", "issue #3", "issue#3", "the issue", "the issue's", "added by the sensing work".
WORK_ITEM = re.compile(
    r"\bissues?\s*#|\bissues?\s+\d|\bthe\s+issue\b|\badded\s+by\s+the\s+[\w-]+\s+work\b", re.IGNORECASE
)


def _texts() -> list[Path]:
    files = [README, *DOC_PAGES]
    files += sorted((ROOT / "ptp_drake").rglob("*.py"))
    files += sorted((ROOT / "benchmarks").glob("*.py"))
    files += sorted((ROOT / "notebooks").glob("*.ipynb"))
    files += sorted((ROOT / "notebooks").glob("*.md")) + sorted((ROOT / "models").glob("*.md"))
    files += sorted((ROOT / "tests").glob("*.py")) + sorted((ROOT / "docs").glob("*.yaml"))
    files += [ROOT / "pyproject.toml", ROOT / ".ci" / "run"]
    return [f for f in files if f.name != "test_docs.py"]  # this file names the patterns it refuses


def _notebook_text(path: Path) -> str:
    """The sources of every cell (outputs are not committed, and would not be the project's words)."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    return "\n".join("".join(cell.get("source", [])) for cell in nb.get("cells", []))


def _read(path: Path) -> str:
    return _notebook_text(path) if path.suffix == ".ipynb" else path.read_text(encoding="utf-8")


def test_the_pattern_catches_work_item_references_and_spares_plain_words():
    for text in (
        "see issue 12",
        "Issue #4",
        "(issue#7)",
        "the issue's 0.05 deg",
        "issues 10 and 11",
        "added by the sensing work",
    ):
        assert WORK_ITEM.search(text), text
    for text in (
        "issue a warning",
        "tissue 3",
        "the issued command",
        "before any work",
        "added by the formation block",
    ):
        assert not WORK_ITEM.search(text), text


def test_no_text_refers_to_a_work_item():
    files = _texts()
    assert README in files and len(DOC_PAGES) >= 10 and any(p.suffix == ".ipynb" for p in files)
    hits = []
    for path in files:
        for n, line in enumerate(_read(path).splitlines(), 1):
            if WORK_ITEM.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not hits, "\n".join(hits)


_FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_MD_LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_HTML_SRC = re.compile(r"<(?:img|a)\s[^>]*?(?:src|href)=[\"']([^\"']+)[\"']", re.IGNORECASE)


def _prose(text: str) -> str:
    """The text without fenced code blocks and inline code spans (where brackets are not links)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def _links(path: Path) -> list[str]:
    prose = _prose(path.read_text(encoding="utf-8"))
    return _MD_LINK.findall(prose) + _HTML_SRC.findall(prose)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation but ``-`` and ``_`` dropped, spaces to hyphens."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = _FENCE.sub("", page.read_text(encoding="utf-8"))
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.MULTILINE)}


def test_the_slug_is_githubs():
    assert _slug("Table 2") == "table-2"
    assert _slug("The set-up commands") == "the-set-up-commands"
    assert (
        _slug("Maps (`ptp-drake maps`, see docs/maps_and_global.md)") == "maps-ptp-drake-maps-see-docsmaps_and_globalmd"
    )


@pytest.mark.parametrize("page", [README, *DOC_PAGES], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_points_to_an_existing_file(page):
    broken = []
    for target in _links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        dest = (page.parent / file_part).resolve() if file_part else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target}: no heading with that anchor")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(README.parent / t.partition("#")[0]).resolve() for t in _links(README)}
    assert (ROOT / "docs" / "img" / "diagram.png").resolve() in linked
    missing = [p.name for p in DOC_PAGES if p.resolve() not in linked]
    assert not missing, missing


def test_the_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert 0 < n < MAX_README_LINES, n


def test_the_paper_differences_are_numbered_without_a_gap():
    text = _prose((ROOT / "docs" / "paper_differences.md").read_text(encoding="utf-8"))
    numbers = [int(m) for m in re.findall(r"^(\d+)\. \*\*", text, re.MULTILINE)]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 19, numbers


@pytest.mark.parametrize("page", ["README.md", "docs/architecture.md"])
def test_the_python_snippets_run(page, tmp_path):
    """Every ```python block of the page runs as written (a fresh interpreter, the repository on the path)."""
    import subprocess
    import sys

    blocks = re.findall(r"```python\n(.*?)```", (ROOT / page).read_text(encoding="utf-8"), flags=re.S)
    assert blocks, f"{page} has no Python snippet"
    for code in blocks:
        r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"})  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
