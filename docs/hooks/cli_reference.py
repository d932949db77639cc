"""MkDocs hook: fills the command-line reference page from the command line's own parsers.

``docs/reference/cli.md`` holds the marker below; at build time it is replaced by
``introspect.cli_reference.cli_reference()``, which renders the argparse parser of every command
(built from the config dataclasses, where each option is declared once). A new config field
therefore appears on the page without editing it.
"""

from __future__ import annotations

PAGE = "reference/cli.md"
MARKER = "<!-- cli-reference -->"


def on_page_markdown(markdown, page, config, files):
    """Replace the marker of the CLI page with the generated reference (other pages pass unchanged)."""
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"{PAGE} lost its marker {MARKER}: the generated reference has nowhere to go")
    from introspect.cli_reference import cli_reference

    return markdown.replace(MARKER, cli_reference(level=2))
