"""MkDocs hook: a link from a page to a repository file outside ``docs/`` becomes that file's path.

The pages are also read on the repository itself, where a link such as ``../examples/x.py`` or
``../ARCHITECTURE.md`` opens the file; the site holds only ``docs/``, so there the link has no target
(and ``mkdocs build --strict`` refuses it). Such a link, if its target exists in the repository, is
written on the site as the file's path in code: ``[`examples/x.py`](../examples/x.py)`` gives
``examples/x.py``, ``[the map](../ARCHITECTURE.md)`` gives "the map (``ARCHITECTURE.md``)". A link
whose target exists nowhere is left as it is, so the strict build still fails on it.
"""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

_LINK = re.compile(r"(?<!!)\[(?P<text>[^\]\n]*)\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
_FENCE = re.compile(r"^(```|~~~)", re.MULTILINE)


def repo_file(target: str, page_dir: Path, docs_dir: Path, repo: Path) -> Path | None:
    """The repository file a relative link points to, if it is outside ``docs_dir`` and exists."""
    if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith(("#", "/")):
        return None  # a URL, an anchor on the page, or an absolute path
    path = (page_dir / unquote(target.split("#", 1)[0])).resolve()
    docs, root = docs_dir.resolve(), repo.resolve()
    if path == docs or docs in path.parents or root not in path.parents or not path.exists():
        return None
    return path.relative_to(root)


def rewrite(markdown: str, page_dir: Path, docs_dir: Path, repo: Path) -> str:
    """``markdown`` with its links to repository files outside ``docs_dir`` written as paths in code
    (fenced code blocks are left alone)."""

    def one(m: re.Match) -> str:
        rel = repo_file(m["target"], page_dir, docs_dir, repo)
        if rel is None:
            return m[0]
        text, code = m["text"].strip(), f"`{rel.as_posix()}`"
        if not text or text.strip("`") in (rel.as_posix(), rel.name):
            return code
        if text.startswith("`") and text.endswith("`"):
            return text
        return f"{text} ({code})"

    parts = re.split(r"(^(?:```|~~~).*?^(?:```|~~~)[^\n]*$)", markdown, flags=re.MULTILINE | re.DOTALL)
    return "".join(p if _FENCE.match(p) else _LINK.sub(one, p) for p in parts)


def on_page_markdown(markdown, page, config, files):
    """Rewrite the page's links to repository files outside the docs folder (see the module's text)."""
    docs_dir = Path(config["docs_dir"])
    repo = Path(config["config_file_path"]).parent
    return rewrite(markdown, (docs_dir / page.file.src_uri).parent, docs_dir, repo)
