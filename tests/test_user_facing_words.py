"""What a user reads states what the project is, not how it was made: no work session by its number, no
assistant called a helper, no issue by its number (the rule: scripts/making_of.py). Checked: README.md,
ARCHITECTURE.md, every docs/**/*.md, and ``introspect --help`` and ``introspect COMMAND --help`` for every
command. CHANGELOG.md is the project's history and is not checked."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import pytest

from introspect import cli

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("making_of", ROOT / "scripts" / "making_of.py")
making_of = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(making_of)

DOCUMENTS = [ROOT / "README.md", ROOT / "ARCHITECTURE.md", *sorted((ROOT / "docs").rglob("*.md"))]


def _report(source: str, text: str) -> str:
    hits = making_of.find_making_of(text)
    return "\n".join(f"{source}, line {line}: {phrase!r} ({what})" for line, phrase, what in hits)


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_document_says_nothing_of_how_the_project_was_made(path):
    problems = _report(str(path.relative_to(ROOT)), path.read_text(encoding="utf-8"))
    assert not problems, "say what is measured (CPU, command, commit), not when or by whom:\n" + problems


def _help(command: str | None) -> str:
    """``introspect [COMMAND] --help`` as the command line prints it, built in this process."""
    parser = cli.build_parser(command)
    if command is None:
        return parser.format_help()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command].format_help()


@pytest.mark.parametrize("command", [None, *cli.COMMANDS],
                         ids=lambda c: f"introspect {c} --help" if c else "introspect --help")
def test_a_help_text_says_nothing_of_how_the_project_was_made(command):
    source = f"`introspect {command + ' ' if command else ''}--help`"
    problems = _report(source, _help(command))
    assert not problems, "say what the option does, not its history:\n" + problems


def test_every_command_is_checked():
    """The commands come from the parser itself, so a new command's help is checked too."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(cli.COMMANDS) and len(cli.COMMANDS) >= 10
    assert "cmd_expert" not in _help(None) and "--episodes" in _help("expert")


@pytest.mark.parametrize("text, phrase", [
    ("make test took 6 min in session 5 (Xeon)", "session 5"),
    ("sessions 6 to 9 ran on an AMD EPYC", "sessions 6"),
    ("after the session-8 stop killed it", "session-8"),
    ("its first run (session\n7) was lost", "session 7"),
    ("Tests and review helpers shared the two cores", "helpers"),
    ("a helper's process shared the machine", "helper's"),
    ("shared by two Helpers.", "Helpers"),
    ("the behaviours shipped before issue 21", "issue 21"),
    ("see Issue #21", "Issue #21"),
    ("issues 19 and 21 asked for it", "issues 19"),
])
def test_the_rule_flags_the_making_of(text, phrase):
    assert [p for _, p, _ in making_of.find_making_of(text)] == [phrase]


@pytest.mark.parametrize("text", [
    "| sessions (the wall time is their sum) | 2 |",  # the report's Run table: a resumed sweep's attempts
    "4 h 21 min 14 s over two sessions of one sweep (costs/sweep.json)",
    "the sweep log's sessions are SweepSession records",
    "a Python helper function, the helper methods and `helpers.py` are code",
    "an issue tracker; this issue's target",
])
def test_the_rule_passes_the_domain_words(text):
    assert making_of.find_making_of(text) == []
