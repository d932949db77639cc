"""The document written as ``report.md`` and as a self-contained ``report.html`` (images as base64 data URIs,
inline CSS, no external resources), and the summary as ``summary.json``. Every file is written atomically
(temp file in the same folder + ``os.replace``)."""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from introspect.experiments.analysis.judgement import Judgement
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report.blocks import (
    Block,
    Cell,
    Document,
    Figure,
    Paragraph,
    Table,
    Written,
)
from introspect.experiments.analysis.report.document import build_document
from introspect.experiments.analysis.report.figures import make_figures
from introspect.experiments.analysis.summary import SweepSummary
from introspect.fileio import atomic_write_text

REPORT_HTML, REPORT_MD, SUMMARY_JSON = "report.html", "report.md", "summary.json"  # in the sweep's folder

_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".svg": "image/svg+xml", ".webp": "image/webp"}


# --------------------------------------------------------------------------- Markdown


def _rel(path: Path, run_dir: Path) -> str:
    try:
        return path.resolve().relative_to(run_dir.resolve()).as_posix()
    except ValueError:
        return f"figures/{path.name}"


def _md_cell(x: str | Cell | Written) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _md_block(block: Block, run_dir: Path) -> list[str]:
    if isinstance(block, Paragraph):
        return [block.text, ""]
    if isinstance(block, Table):
        return ["| " + " | ".join(_md_cell(h) for h in block.header) + " |",
                "|" + "|".join("---" for _ in block.header) + "|",
                *("| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows), ""]
    if isinstance(block, Figure):
        return [f"![{block.path.stem}]({_rel(block.path, run_dir)})", "", f"*{block.caption}*", ""]
    raise TypeError(f"not a report block: {block!r}")


def render_markdown(document: Document, run_dir: Path) -> str:
    """The document as Markdown, figures referenced by their path relative to ``run_dir``."""
    out = [f"# {document.title}", ""]
    for section in document.sections:
        out += [f"## {section.title}", ""]
        for block in section.blocks:
            out += _md_block(block, run_dir)
    return "\n".join(out).rstrip() + "\n"


# --------------------------------------------------------------------------- HTML


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em;display:block;max-width:100%;overflow-x:auto}
th,td{border:1px solid #ccc;padding:.3em .55em;text-align:left;vertical-align:top}
th{background:#f3f3f3}
td.agree{background:#e3f6e3;font-weight:600}td.disagree{background:#fbe3e3;font-weight:600}
td.cannot-tell{background:#f3f3f3;color:#666;font-weight:600}td.failed{color:#b00;font-weight:600}
p.warning{background:#fff3cd;border:1px solid #e0b000;padding:.5em .8em;font-weight:600}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.9em;color:#444;margin-top:.3em}
code{background:#f6f6f6;padding:0 .2em}
"""


def _data_uri(path: Path) -> str:
    mime = _MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _html_cell(c: str | Cell | Written) -> str:
    attr = f' class="{c.mark.value}"' if isinstance(c, Cell) else ""  # the mark is the CSS class
    return f"<td{attr}>{html.escape(str(c))}</td>"


def _html_block(block: Block) -> list[str]:
    e = html.escape
    if isinstance(block, Paragraph):
        cls = ' class="warning"' if block.warning else ""
        return [f"<p{cls}>{e(block.text)}</p>"]
    if isinstance(block, Table):
        head = ["<tr>" + "".join(f"<th>{e(h)}</th>" for h in block.header) + "</tr>"] if any(block.header) else []
        return ["<table>", *head, *("<tr>" + "".join(map(_html_cell, row)) + "</tr>" for row in block.rows),
                "</table>"]
    if isinstance(block, Figure):
        return [f'<figure><img alt="{e(block.path.stem)}" src="{_data_uri(block.path)}">'
                f"<figcaption><b>{e(block.path.stem)}</b> — {e(block.caption)}</figcaption></figure>"]
    raise TypeError(f"not a report block: {block!r}")


def render_html(document: Document) -> str:
    """The document as one self-contained HTML page."""
    e = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f"<title>{e(document.title)}</title><style>{_CSS}</style></head><body>", f"<h1>{e(document.title)}</h1>"]
    for section in document.sections:
        out.append(f"<h2>{e(section.title)}</h2>")
        for block in section.blocks:
            out += _html_block(block)
    out.append("</body></html>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- the files


def write_report(run_dir: str | Path, summary: SweepSummary, judged: Judgement, figures: Sequence[str | Path],
                 meta: RunMeta | None = None) -> tuple[Path, Path]:
    """Write ``run_dir/report.html`` (self-contained) and ``run_dir/report.md`` of ``summary`` and its
    judgement (figures referenced as ``figures/NAME.png``), with ``meta`` as the run's record. Missing figure
    files are left out. Deterministic for a given summary, judgement, meta and figure files."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    figs = [Path(f) for f in figures if Path(f).is_file()]
    document = build_document(summary, judged, figs, meta or RunMeta())
    html_path, md_path = run_dir / REPORT_HTML, run_dir / REPORT_MD
    atomic_write_text(md_path, render_markdown(document, run_dir))
    atomic_write_text(html_path, render_html(document))
    return html_path, md_path


def write_summary(run_dir: str | Path, summary: SweepSummary) -> Path:
    """Write ``run_dir/summary.json`` atomically (sorted keys, NaN → null)."""
    path = Path(run_dir) / SUMMARY_JSON
    atomic_write_text(path, json.dumps(summary.to_json(), indent=1, sort_keys=True, allow_nan=False) + "\n")
    return path


def build_report(run_dir: str | Path, summary: SweepSummary, judged: Judgement, meta: RunMeta | None = None,
                 extra_images: Mapping[str, str | Path | None] | None = None) -> tuple[Path, Path]:
    """``make_figures`` into ``run_dir/figures`` then ``write_report``."""
    figures = make_figures(summary, Path(run_dir) / "figures", extra_images)
    return write_report(run_dir, summary, judged, figures, meta)
