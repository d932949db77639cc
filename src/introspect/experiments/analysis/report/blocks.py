"""The report's typed blocks: what a document is made of (``document`` builds one, ``render`` writes it)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

FAILED_LABEL = "FAILED: "  # the first cell of a failed run's row (the HTML marks such rows)
DAGGER = "†"
VERDICTS = {True: "agree", False: "disagree", None: "cannot tell"}  # a claim's verdict cell (the HTML colours it)


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of text; a ``warning`` stands out (the HTML boxes it)."""

    text: str
    warning: bool = False


@dataclass(frozen=True)
class Table:
    """Rows of text cells under a header; a header of empty cells is no header (the HTML shows none)."""

    header: Sequence[str]
    rows: Sequence[Sequence[str]]


@dataclass(frozen=True)
class Figure:
    """An image file of the report, with its caption."""

    path: Path
    caption: str


Block = Paragraph | Table | Figure


@dataclass(frozen=True)
class Section:
    title: str
    blocks: Sequence[Block]


@dataclass(frozen=True)
class Document:
    title: str
    sections: Sequence[Section]
