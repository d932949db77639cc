"""Publish a finished sweep's report into docs/, the way docs/results-quick.md is made.

    python scripts/publish_report.py SWEEP NAME --header "how and where it ran" [--replace]

Writes ``docs/NAME.md`` (the sweep's report.md, its figure paths pointing into ``docs/NAME/``, under an
HTML comment holding ``--header``: the command, the CPU model, the commit, the wall time, any interruption)
and copies the report's figures (PNG, GIF) and ``summary.json`` into ``docs/NAME/``. Refuses to replace an
earlier publication unless ``--replace``, and ``--replace`` anything but an earlier publication (a folder of
a summary.json and figures beside a page that opens with the header: never the docs' own pages), and a
header that tells how the work was done instead of what ran
(a work session by its number, a helper, an issue number: scripts/making_of.py). ``docs/NAME/`` is made
whole beside the old one and then takes its place, so a republication keeps no file of the earlier one and
a failure leaves the earlier one as it was. A symbolic link in the sweep folder is refused, and no copy is
more readable than its source (scripts/safe_copy.py). Errors are one line: exit 2 for bad input, 1 for the
machine.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from pathlib import Path

from introspect.errors import UsageError
from introspect.experiments.analysis.report import REPORT_MD, SUMMARY_JSON
from introspect.experiments.layout import FIGURES_DIR
from introspect.fileio import check_target, os_fault
from making_of import find_making_of  # scripts/making_of.py, beside this script
from safe_copy import check_no_link, copy_file, dest_problem, new_folder, read_source, temp_file, walk
from script_main import Parser, run_main

DOCS = Path(__file__).resolve().parent.parent / "docs"
FIGURE_SUFFIXES = (".png", ".gif")
PROG = "publish_report.py"


def _figures(sweep: Path) -> list[Path]:
    """The sweep's figures (PNG, GIF in ``figures/``); none if it has no such folder. A link is refused."""
    folder = sweep / FIGURES_DIR
    check_no_link(folder)
    if not folder.is_dir():
        return []
    return [p for p in walk(folder) if p.parent == folder and p.suffix in FIGURE_SUFFIXES]


def publication_problem(out_dir: Path, md: Path) -> str | None:
    """Why ``docs/NAME/`` and ``docs/NAME.md`` are not an earlier publication, which alone ``--replace`` may
    replace (None if they are, or do not exist): the folder holds only a summary.json and figures, and the
    page opens with the publication header. The docs' own pages and folders are never one."""
    if not os.path.lexists(out_dir) and not os.path.lexists(md):
        return None
    what = f"{out_dir.parent.name}/{out_dir.name}"
    if not out_dir.is_dir() or not (out_dir / SUMMARY_JSON).is_file():
        return f"{what}/ is not an earlier publication (no {SUMMARY_JSON}): --replace replaces only those"
    others = [p.name for p in out_dir.iterdir()
              if p.is_symlink() or not p.is_file() or (p.name != SUMMARY_JSON and p.suffix not in FIGURE_SUFFIXES)]
    if others:
        return f"{what}/ holds {sorted(others)[0]}, which no publication writes: --replace replaces only publications"
    try:
        with open(md, "rb") as fh:
            first = fh.readline()
    except OSError:
        return f"{what}.md is missing or unreadable: {what}/ is not a whole publication"
    if not (first.startswith(b"<!-- ") and first.rstrip(b"\n").endswith(b" -->")):
        return f"{what}.md does not open with a publication's header: --replace replaces only publications"
    return None


def publish(sweep: Path, name: str, header: str, docs: Path = DOCS, replace: bool = False) -> list[Path]:
    """Copy the report of ``sweep`` to ``docs/NAME.md`` and its figures and summary to ``docs/NAME/``
    (made beside it, then swapped in); the paths written."""
    for p in (sweep / REPORT_MD, sweep / SUMMARY_JSON):
        check_no_link(p)
    data, report_mode = read_source(sweep / REPORT_MD)
    try:
        report = data.decode("utf-8")
    except UnicodeDecodeError:
        raise UsageError(f"{sweep / REPORT_MD} is not UTF-8 text") from None
    figures = _figures(sweep)
    shown = sorted(set(re.findall(rf"\]\({re.escape(FIGURES_DIR)}/([^)\s]+)\)", report)))
    missing = [f for f in shown if f not in {p.name for p in figures}]
    if missing:
        raise UsageError(f"{sweep / REPORT_MD} shows {FIGURES_DIR}/{missing[0]}, which {sweep} does not hold "
                         f"(run `introspect report {sweep}` again)")
    out_dir, md = docs / name, docs / f"{name}.md"
    check_target(md)
    problem = dest_problem(out_dir, replace=replace) or (publication_problem(out_dir, md) if replace else None)
    if problem is not None:
        raise UsageError(problem)
    # the report names its figures relative to the sweep folder ("figures/x.png")
    body = re.sub(rf"\]\({re.escape(FIGURES_DIR)}/", f"]({name}/", report)
    text = f"<!-- {header} -->\n{body}".encode()
    md_tmp = temp_file(md, report_mode, lambda f: f.write(text))
    try:
        with new_folder(out_dir, replace=replace) as stage:
            for src in [*figures, sweep / SUMMARY_JSON]:
                copy_file(src, stage / src.name)
        try:
            os.replace(md_tmp, md)
        except OSError as exc:
            raise os_fault(exc, "write", md) from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(md_tmp)
    return [*(out_dir / src.name for src in [*figures, sweep / SUMMARY_JSON]), md]


def main() -> int:
    ap = Parser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("name", help="docs/NAME.md and docs/NAME/, e.g. results-paper")
    ap.add_argument("--header", required=True,
                    help="the comment above the report: command, CPU model, commit, wall time")
    ap.add_argument("--replace", action="store_true", help="replace an earlier publication of NAME")
    a = ap.parse_args()
    docs = DOCS
    if not (a.sweep / REPORT_MD).is_file() or not (a.sweep / SUMMARY_JSON).is_file():
        raise UsageError(f"{a.sweep} holds no report (run `introspect report {a.sweep}` first)")
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", a.name):
        raise UsageError(f"NAME must be a plain file name, got {a.name!r}")
    if not a.header.strip():
        raise UsageError("--header is empty: state the command, the CPU model, the commit and the wall time")
    # what HTML forbids inside a comment: what closes it ("-->", "--!>"), opens another, or ends it early
    closing = next((t for t in ("-->", "--!>", "<!--") if t in a.header), None) or \
        ("<!-" if a.header.rstrip().endswith("<!-") else None)
    if closing:
        raise UsageError(f"--header must not contain {closing!r} (the header is written in an HTML comment, "
                         "which it would end)")
    if making_of := find_making_of(a.header):
        raise UsageError(f"--header says how the work was done ({making_of[0][1]!r}); state the command, the CPU "
                         "model, the commit and the wall time")
    if not a.replace and (os.path.lexists(docs / f"{a.name}.md") or os.path.lexists(docs / a.name)):
        raise UsageError(f"docs/{a.name}.md or docs/{a.name}/ exists (pass --replace to replace it)")
    for p in publish(a.sweep, a.name, a.header, docs, replace=a.replace):
        print(p.relative_to(docs.parent))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main, PROG, "interrupted: nothing was written"))
