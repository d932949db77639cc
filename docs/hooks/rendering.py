"""MkDocs hook: the rendering faults a Markdown source can hide, checked on every built page, and a 404 page
that also works from disk.

A page's HTML is checked for the classes of fault a reader has met: a table whose header row is empty (a
Markdown table written without column names), an ordered list that starts past 1 (a nested list indented
too little, so it continues the outer list), a command-line flag broken across a line as ``- -flag``, and a
large number in e-notation (``2.689e+04`` core-seconds) in a table. Each is a warning, so
``mkdocs build --strict`` fails on it. The 404 page's root-absolute links (``/assets/...``) are made
relative, since the site also browses from disk, where ``/`` is the file system's root.
"""

from __future__ import annotations

import logging
import re

log = logging.getLogger("mkdocs.hooks.rendering")

# pages that are a published report of an older version, kept as they were made (their numbers are their own
# run's): their faults are the old renderer's, and go when the preset is run again
PUBLISHED_AS_MADE = {"results-paper.md": "the paper preset's report, made by an earlier version's renderer"}

_HEADER_ROW = re.compile(r"<thead>\s*<tr>(.*?)</tr>", re.S)
_HEADER_CELL = re.compile(r"<th[^>]*>(.*?)</th>", re.S)
_OL_START = re.compile(r'<ol start="(\d+)"')
_BROKEN_FLAG = re.compile(r"(?<!-)- -[a-z]")
_TABLE = re.compile(r"<table>.*?</table>", re.S)
_CODE = re.compile(r"<code>.*?</code>", re.S)
_E_NOTATION = re.compile(r"(?<![\w.])\d+(?:\.\d+)?e\+\d+\b")  # a large one (a small p-value's 1e-06 reads well)
_TAG = re.compile(r"<[^>]+>")
_ROOT_ABSOLUTE = re.compile(r'((?:href|src)=")/(?!/)')


def problems(html: str) -> list[str]:
    """The rendering faults of one page's HTML, one line each (none: an empty list)."""
    found = []
    for row in _HEADER_ROW.finditer(html):
        cells = _HEADER_CELL.findall(row.group(1))
        if cells and not any(_TAG.sub("", c).strip() for c in cells):
            found.append("a table whose header row is empty (give its columns names)")
    found += [f"an ordered list that starts at {n} (a nested list indented too little?)"
              for n in _OL_START.findall(html) if n != "1"]
    text = _TAG.sub("", html)
    found += [f"a flag broken as {m.group(0)!r}" for m in _BROKEN_FLAG.finditer(text)]
    for table in _TABLE.findall(html):
        found += [f"a number in e-notation in a table: {m.group(0)}"
                  for m in _E_NOTATION.finditer(_TAG.sub(" ", _CODE.sub("", table)))]
    return found


def relative_root(html: str) -> str:
    """``html`` of a page at the site's root with its root-absolute links made relative."""
    return _ROOT_ABSOLUTE.sub(r"\1", html)


def on_page_content(html, page, config, files):
    """Warn (an error under ``--strict``) of every rendering fault of the page."""
    if page.file.src_uri not in PUBLISHED_AS_MADE:
        for problem in problems(html):
            log.warning("%s: %s", page.file.src_uri, problem)
    return html


def on_post_template(output_content, template_name, config):
    """The 404 page: relative links, as every other page has (``use_directory_urls: false``)."""
    return relative_root(output_content) if template_name == "404.html" else output_content
