"""Phrases that tell how the project was made instead of what it is, in user-facing text.

    python scripts/making_of.py FILE [FILE ...]     # prints FILE:LINE: 'phrase' (what it is); exit 1 if any

A user needs the CPU, the command and the commit a number was measured on, not the order in which work
was done. Flagged: a work session by its number ("session 9", "sessions 6 to 9"), an assistant called a
helper ("review helpers", "a helper's process"; a "helper function", ``helpers.py`` are code and pass),
an issue by its number ("issue 21", "issue #21", "issues 19"). A sweep's own sessions (the attempts of one
resumed sweep in ``costs/sweep.json``: "two sessions", "sessions (the wall time is their sum)") carry no
number after the word and pass. The history belongs in CHANGELOG.md, in versions and dates.

tests/test_user_facing_words.py applies these to the README, docs/ and every command's ``--help``;
scripts/publish_report.py to a published report's header.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

_CODE_NOUN = r"(?:functions?|methods?|class(?:es)?|modules?|scripts?|routines?|utilit(?:y|ies))"
MAKING_OF: dict[str, re.Pattern[str]] = {
    "a work session by its number": re.compile(r"\bsessions?[\s-]+\d+", re.IGNORECASE),
    "an assistant called a helper": re.compile(
        rf"(?<![\w./`-])helpers?(?:['’]s)?(?![\w/`(-]|\.\w)(?!\s+{_CODE_NOUN}\b)", re.IGNORECASE),
    "an issue by its number": re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE),
}


def find_making_of(text: str) -> list[tuple[int, str, str]]:
    """Every making-of phrase in ``text`` as (line number, the phrase, what it is), in text order. A
    phrase wrapped over two lines is found too, on the line where it starts."""
    hits = []
    for what, pattern in MAKING_OF.items():
        for m in pattern.finditer(text):
            hits.append((m.start(), text.count("\n", 0, m.start()) + 1, " ".join(m.group().split()), what))
    return [(line, phrase, what) for _, line, phrase, what in sorted(hits)]


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__ if argv else "usage: python scripts/making_of.py FILE [FILE ...]",
              file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    found = False
    for name in argv:
        for line, phrase, what in find_making_of(Path(name).read_text(encoding="utf-8")):
            print(f"{name}:{line}: {phrase!r} ({what})")
            found = True
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
