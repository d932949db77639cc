"""MkDocs hook: Sphinx cross-reference roles in the docstrings read as plain code on the site.

The package's docstrings name other objects the Sphinx way, ``:func:`~.vae.vae_health```; rendered
as Markdown that shows the role itself, ``:func:`` before the name. This writes such a reference as
the name in code, its last component only when the role asks so with ``~``
(``:func:`~.vae.vae_health``` -> ``vae_health``; ``:class:`Preset``` -> ``Preset``).
"""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|data|mod|attr|exc|obj|const):<code>(~?)\.*([^<]*)</code>")


def plain(html: str) -> str:
    """``html`` with its rendered Sphinx roles replaced by the names they refer to, in code."""
    return _ROLE.sub(lambda m: f"<code>{m[2].rsplit('.', 1)[-1] if m[1] else m[2]}</code>", html)


def on_page_content(html, page, config, files):
    """Rewrite the rendered roles of the page (only the API pages hold docstrings)."""
    return plain(html)
