"""One generated section of a docs page (between two HTML comments), written so that measured rows are never
lost: a section is replaced only by one with at least as many finished rows in its table, atomically, and a
``--commit`` is checked against the repository first. Errors are one line and exit 2.

Used by scripts/baseline_study.py, scripts/fe_study.py and scripts/lineage_study.py (``... table``), which
also write a row's median time to learn the same way (:func:`median_time_to_learn`).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from introspect.experiments.analysis.aggregate import time_to_learn


def _refuse(message: str) -> None:
    print(message, file=sys.stderr)
    raise SystemExit(2)


def check_commit(root: Path, commit: str) -> str:
    """``commit`` as its short hash, if the repository at ``root`` holds it (else exit 2)."""
    r = subprocess.run(["git", "-C", str(root), "rev-parse", "--verify", "--short", f"{commit}^{{commit}}"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        _refuse(f"--commit {commit} is not a commit of this repository")
    return r.stdout.strip()


def table_rows(text: str, header: str) -> int:
    """The rows of the Markdown table whose header line starts with ``header`` (0 if there is none)."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(header):
            body = lines[i + 2:]  # after the header and its |---| line
            return next((k for k, row in enumerate(body) if not row.startswith("|")), len(body))
    return 0


def write_section(doc: Path, start: str, end: str, lines: list[str], header: str) -> None:
    """Replace the section of ``doc`` between ``start`` and ``end`` (or append it) with ``lines``, unless its
    table (the one whose header starts with ``header``) would have fewer rows than the page's has now."""
    old = doc.read_text() if doc.exists() else ""
    current = old.split(start, 1)[1].split(end, 1)[0] if start in old and end in old else ""
    section = "\n".join([start, *lines, end])
    before, after = table_rows(current, header), table_rows(section, header)
    if after < before or after == 0:
        _refuse(f"{doc.name}: {after} finished rows, fewer than the {before} it holds (or none): nothing written "
                "(are the runs here?)")
    if current:
        head, rest = old.split(start, 1)
        new = head + section + rest.split(end, 1)[1]
    else:
        new = (old.rstrip("\n") + "\n\n" if old else "") + section + "\n"
    tmp = doc.with_name(f".{doc.name}.tmp")
    tmp.write_text(new)
    os.replace(tmp, doc)


def median_time_to_learn(first: list[int | None], last: int) -> str:
    """The Kaplan-Meier median of the seeds' first evaluation at the threshold (``first``; None: never, censored
    at ``last``, every seed's last evaluation), with its 95 % interval, as the study tables write it."""
    t = time_to_learn(first, [last] * len(first))
    if t.median is None:
        return f"not reached by {last}"
    lo, hi = (f"{x:.0f}" if x is not None else f"> {last}" for x in t.median_ci)
    return f"{t.median:.0f} [{lo}, {hi}]"
