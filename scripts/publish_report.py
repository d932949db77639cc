"""Publish a finished sweep's report into docs/, the way docs/results-quick.md is made.

    python scripts/publish_report.py SWEEP NAME --header "how and where it ran" [--replace]

Writes ``docs/NAME.md`` (the sweep's report.md, its figure paths pointing into ``docs/NAME/``, under an
HTML comment holding ``--header``: the command, the CPU model, the commit, the wall time, any interruption)
and copies the report's figures (PNG, GIF) and ``summary.json`` into ``docs/NAME/``. Refuses to replace an
earlier publication unless ``--replace``, and a header that tells how the work was done instead of what ran
(a work session by its number, a helper, an issue number: scripts/making_of.py); writes each file atomically,
so a failed copy leaves no half-written file.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from introspect.experiments.layout import FIGURES_DIR
from introspect.experiments.report import REPORT_MD, SUMMARY_JSON
from introspect.fileio import atomic_write_bytes, atomic_write_text
from making_of import find_making_of  # scripts/making_of.py, beside this script

DOCS = Path(__file__).resolve().parent.parent / "docs"
FIGURE_SUFFIXES = (".png", ".gif")


def publish(sweep: Path, name: str, header: str, docs: Path = DOCS) -> list[Path]:
    """Copy the report of ``sweep`` to ``docs/NAME.md`` and its figures and summary to ``docs/NAME/``."""
    report = (sweep / REPORT_MD).read_text()
    figures = [p for p in sorted((sweep / FIGURES_DIR).iterdir()) if p.suffix in FIGURE_SUFFIXES]
    out_dir = docs / name
    written = []
    for src in [*figures, sweep / SUMMARY_JSON]:
        atomic_write_bytes(out_dir / src.name, src.read_bytes())
        written.append(out_dir / src.name)
    # the report names its figures relative to the sweep folder ("figures/x.png")
    body = re.sub(rf"\]\({re.escape(FIGURES_DIR)}/", f"]({name}/", report)
    atomic_write_text(docs / f"{name}.md", f"<!-- {header} -->\n{body}")
    written.append(docs / f"{name}.md")
    return written


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("name", help="docs/NAME.md and docs/NAME/, e.g. results-paper")
    ap.add_argument("--header", required=True,
                    help="the comment above the report: command, CPU model, commit, wall time")
    ap.add_argument("--replace", action="store_true", help="replace an earlier publication of NAME")
    a = ap.parse_args()
    if not (a.sweep / REPORT_MD).is_file() or not (a.sweep / SUMMARY_JSON).is_file():
        print(f"error: {a.sweep} holds no report (run `introspect report {a.sweep}` first)", file=sys.stderr)
        return 2
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", a.name):
        print(f"error: NAME must be a plain file name, got {a.name!r}", file=sys.stderr)
        return 2
    if "-->" in a.header:
        print("error: --header must not contain '-->' (it closes the comment)", file=sys.stderr)
        return 2
    if making_of := find_making_of(a.header):
        print(f"error: --header says how the work was done ({making_of[0][1]!r}); state the command, the CPU "
              "model, the commit and the wall time", file=sys.stderr)
        return 2
    if not a.replace and ((DOCS / f"{a.name}.md").exists() or (DOCS / a.name).exists()):
        print(f"error: docs/{a.name}.md or docs/{a.name}/ exists (pass --replace to replace it)", file=sys.stderr)
        return 2
    for p in publish(a.sweep, a.name, a.header):
        print(p.relative_to(DOCS.parent))
    return 0


if __name__ == "__main__":
    sys.exit(main())
