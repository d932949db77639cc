"""The report's typed blocks: what a document is made of (``document`` builds one, ``render`` writes it)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

FAILED_LABEL = "FAILED: "  # the first cell of a failed run's row
DAGGER = "†"
VERDICTS = {True: "agree", False: "disagree", None: "cannot tell"}  # a claim's verdict, in words


class Mark(str, Enum):
    """What a table cell is, beyond its text: the renderers style from this (the HTML's CSS class)."""

    AGREE = "agree"
    DISAGREE = "disagree"
    CANNOT_TELL = "cannot-tell"
    FAILED = "failed"


VERDICT_MARKS = {True: Mark.AGREE, False: Mark.DISAGREE, None: Mark.CANNOT_TELL}


class Written(ABC):
    """A value the document holds in a cell or a sentence and writes when it is rendered: ``str()`` is its
    text (:mod:`.numbers` has the report's kinds)."""

    @abstractmethod
    def __str__(self) -> str: ...


@dataclass(frozen=True)
class Cell:
    """A table cell with a :class:`Mark`: a claim's verdict, or the first cell of a failed run's row."""

    text: str
    mark: Mark

    @classmethod
    def verdict(cls, agree: bool | None) -> Cell:
        return cls(VERDICTS[agree], VERDICT_MARKS[agree])

    @classmethod
    def failed(cls, what: str) -> Cell:
        return cls(FAILED_LABEL + what, Mark.FAILED)

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of text; a ``warning`` stands out (the HTML boxes it)."""

    text: str
    warning: bool = False


@dataclass(frozen=True)
class Table:
    """Rows of cells under a header; a header of empty cells is no header (the HTML shows none)."""

    header: Sequence[str]
    rows: Sequence[Sequence[str | Cell | Written]]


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
