"""Every "protocol §N" citation in the repository's documents, code and tests names a section of
docs/protocol.md, and no citation of the old, out-of-repository protocol file is left.

The forbidden patterns are assembled from pieces, so this file does not match them itself.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = ROOT / "docs" / "protocol.md"

# The top-level sections, numbered as the citations number them.
SECTIONS = {
    "1": "Pipeline",
    "2": "Environment",
    "3": "Episode structure and the expert",
    "4": "Reactive behaviours",
    "5": "Choreographer",
    "6": "Introspection",
    "7": "Experiments, statistics, report",
    "8": "Presets",
    "9": "Command-line contract",
    "10": "Deviations",
}

_NUMBER = r"§\d+(?:\.\d+)*"
# "<protocol> §6", "<protocol> §10.3", and lists: "<protocol> §1, §7", "<protocol> §3 and §5"
WORD = "proto" + "col"  # the examples below are built from it, so they are not citations of this file
CITATION = re.compile(rf"\b{WORD}\s+({_NUMBER}(?:\s*(?:,|and|/|–|-)\s*{_NUMBER})*)")
HEADING = re.compile(rf"^#{{2,6}}\s+({_NUMBER})\s+(.+?)\s*#*\s*$", re.MULTILINE)
OLD = "SP" + "EC"  # never written whole here
FORBIDDEN = re.compile(rf"\b{OLD}\s*§|\b{OLD}\.md\b")
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)


def scanned_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "ARCHITECTURE.md"]
    files += sorted((ROOT / "docs").rglob("*.md"))
    files += sorted((ROOT / "src").rglob("*.py"))
    files += sorted((ROOT / "tests").rglob("*.py"))
    files += sorted((ROOT / "scripts").glob("*.py"))
    files += sorted((ROOT / "examples").glob("*.py"))
    return [f for f in files if f.is_file()]


def headings(markdown: str) -> dict[str, str]:
    """Section number ("6", "10.3") -> heading text, for every numbered heading of ``markdown``."""
    return {m[1].lstrip("§"): m[2] for m in HEADING.finditer(_FENCE.sub("", markdown))}


def citations(text: str) -> list[str]:
    """Every section number cited as "protocol §N" in ``text`` (each number of a list)."""
    return [n.lstrip("§") for m in CITATION.finditer(text) for n in re.findall(_NUMBER, m[1])]


def unresolved(text: str, sections: dict[str, str]) -> list[str]:
    """The cited section numbers of ``text`` that are not headings in ``sections``."""
    return [n for n in citations(text) if n not in sections]


def slug(heading: str) -> str:
    """The anchor MkDocs (and GitHub) give a heading: punctuation dropped, lower case, spaces -> '-'."""
    return re.sub(r"[-\s]+", "-", re.sub(r"[^\w\s-]", "", heading).strip().lower())


@pytest.fixture(scope="module")
def sections() -> dict[str, str]:
    return headings(PROTOCOL.read_text(encoding="utf-8"))


def test_protocol_has_every_top_level_section_in_order():
    text = PROTOCOL.read_text(encoding="utf-8")
    top = re.findall(rf"^## ({_NUMBER}) (.+)$", text, re.MULTILINE)
    assert [(n.lstrip("§"), title) for n, title in top] == list(SECTIONS.items())


def test_every_citation_resolves_to_a_heading(sections):
    bad = {}
    for path in scanned_files():
        missing = unresolved(path.read_text(encoding="utf-8"), sections)
        if missing:
            bad[str(path.relative_to(ROOT))] = sorted(set(missing))
    assert not bad, f"citations of sections docs/protocol.md does not have: {bad}"


def test_the_code_and_tests_cite_the_protocol():
    cited = {n for path in scanned_files() if path.suffix == ".py" for n in citations(path.read_text("utf-8"))}
    assert cited, "no protocol citation found: has the citation form changed?"


def test_no_citation_of_the_old_protocol_file_remains():
    bad = []
    for path in scanned_files():
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if FORBIDDEN.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not bad, "cite docs/protocol.md as 'protocol §N' instead:\n" + "\n".join(bad)


def test_protocol_anchors_resolve():
    text = PROTOCOL.read_text(encoding="utf-8")
    anchors = {slug(re.sub(r"^#+\s+", "", line)) for line in _FENCE.sub("", text).splitlines()
               if line.startswith("#")}
    links = re.findall(r"\]\(#([^)\s]+)\)", text)
    assert links and not [a for a in links if a not in anchors]


def test_the_checks_can_fail(sections):
    """The checkers themselves: a section that does not exist, or the old file's name, is caught."""
    assert unresolved(f"see {WORD} §6 and {WORD} §99", sections) == ["99"]
    assert unresolved(f"({WORD} §1, §7, §42.1)", sections) == ["42.1"]
    assert unresolved(f"({WORD} §10.3, §10.99)", sections) == ["10.99"]
    assert citations(f"the readouts ({WORD} §6 table), and\n{WORD}\n§8") == ["6", "8"]
    assert FORBIDDEN.search(f"as {OLD} §3 says") and FORBIDDEN.search(f"read {OLD}.md")
    assert not FORBIDDEN.search("INTRO" + f"{OLD}T_TRACEBACK=1")
