"""The report page's structure: unique HTML ids, every section in the table of contents, docs as links."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

from ptp_drake.report.config import Figure, ReproduceConfig, Section
from ptp_drake.report.html import PAPER_CITATION, PROJECT_ROOT, build_html, link_docs


class _Page(HTMLParser):
    """Collects every id, the table of contents' targets and every link of a page."""

    def __init__(self):
        super().__init__()
        self.ids, self.sections, self.toc, self.links = [], [], [], []
        self._in_nav = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "section":
            self.sections.append(a["id"])
        if tag == "nav":
            self._in_nav = True
        if tag == "a":
            (self.toc if self._in_nav else self.links).append(a["href"])

    def handle_endtag(self, tag):
        if tag == "nav":
            self._in_nav = False


def parse(page: str) -> _Page:
    p = _Page()
    p.feed(page)
    return p


def check_page(page: str) -> _Page:
    """The assertions shared with the browser test's real report."""
    p = parse(page)
    dup = sorted({i for i in p.ids if p.ids.count(i) > 1})
    assert not dup, f"ids used more than once: {dup}"
    assert p.sections and p.toc == [f"#{s}" for s in p.sections]  # every section, in order
    assert "differences" in p.sections
    return p


def _sections() -> list[Section]:
    # the shapes that collided before: a section and its figure both keyed "diagram", two "extra" figures
    return [
        Section("diagram", "The Drake diagram", figures=[Figure("fig/diagram.png", "diagram", "cap", "diagram")]),
        Section(
            "figures",
            "Simulation figures",
            note="Full comparison: docs/stability_vs_paper.md.",
            figures=[
                Figure("fig/fig07.png", "Fig. 7", "cap", "figures"),
                Figure("fig/points-misaligned.png", "extra", "cap", "figures"),
                Figure("fig/arm-large-misalignment-points-constant.png", "extra", "cap", "arm"),
            ],
        ),
    ]


def test_ids_are_unique_and_the_contents_list_every_section(tmp_path):
    cfg = ReproduceConfig(out=tmp_path / "report")
    page = build_html(_sections(), cfg)
    p = check_page(page)
    assert p.sections == ["diagram", "figures", "differences"]
    assert PAPER_CITATION in page


def test_docs_references_are_links_that_resolve(tmp_path):
    out = tmp_path / "report"
    page = build_html(_sections(), ReproduceConfig(out=out))
    hrefs = [h for h in parse(page).links if h.endswith(".md")]
    assert any(h.endswith("docs/stability_vs_paper.md") for h in hrefs) and any(
        h.endswith("docs/paper_differences.md") for h in hrefs
    )
    for h in hrefs:
        assert (out / h).resolve().is_file(), h
    # no plain-text reference left outside a link
    text = re.sub(r"<a [^>]*>.*?</a>", "", page)
    assert "docs/stability_vs_paper.md" not in text and "docs/paper_differences.md" not in text


def test_a_missing_doc_stays_plain_text(tmp_path):
    assert link_docs("see docs/nowhere.md", tmp_path) == "see docs/nowhere.md"
    assert link_docs("see docs/arm.md", tmp_path, root=Path("/nonexistent")) == "see docs/arm.md"
    assert (PROJECT_ROOT / "docs" / "arm.md").is_file()
