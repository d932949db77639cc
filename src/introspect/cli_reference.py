"""The command line's reference as Markdown, rendered from the parsers the CLI itself builds.

A command's options are the fields of its config dataclass (:mod:`introspect.options`) plus the few
path arguments :mod:`introspect.cli` adds; both reach ``introspect COMMAND --help`` through the same
argparse parser, and this module writes that parser out as Markdown: the usage line, then one table
row per option with its help (and default) and the values it accepts (the field's declared bounds and
choices, the ones ``validate()`` checks). The documentation site's CLI page is this module's output,
made at build time, so a new config field shows up there without editing any page.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from introspect import cli
from introspect.options import number_text

USAGE_WIDTH = 76  # the usage block's line width (argparse would use the terminal's)

_TABLE_OPEN = '<div class="cli-table" markdown="1">'  # the site's stylesheet keeps the first column on one line
_TYPES = {"int": "integer", "float": "number", "str": "text", "existing_file": "an existing file",
          "existing_dir": "an existing folder", "out_path": "a path"}


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of one command, with every option, as ``introspect NAME --help`` builds it.

    Args:
        name: a command of :data:`introspect.cli.COMMANDS`, e.g. ``"train-vae"``.

    Returns:
        The command's argparse sub-parser.
    """
    parser = cli.build_parser(name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = argparse.HelpFormatter(parser.prog, width=USAGE_WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return formatter.format_help().strip()


def _metavar(action: argparse.Action) -> str:
    if action.nargs == 0:
        return ""
    name = action.metavar or (action.dest if not action.option_strings else action.dest.upper())
    if isinstance(name, tuple):  # one name per value
        return " ".join(map(str, name))
    count = action.nargs if isinstance(action.nargs, int) else 1
    return " ".join([str(name)] * count)


def _field_meta(config_cls: type | None) -> dict[str, Any]:
    return {f.name: f.metadata for f in dataclasses.fields(config_cls)} if config_cls else {}


def _accepts(action: argparse.Action, meta: Any) -> str:
    """What the option takes: its type, and the bounds or choices declared on its config field."""
    if action.nargs == 0:
        return "switch"
    kind = _TYPES.get(getattr(action.type, "__name__", ""), "text")
    if action.nargs not in (None, 1):
        kind = f"{action.nargs} × {kind}"
    meta = meta or {}
    if meta.get("choices"):
        return "one of " + ", ".join(f"`{c}`" for c in meta["choices"])
    low, above, high = meta.get("low"), meta.get("above"), meta.get("high")
    if low is None and above is None:
        return kind if high is None else f"{kind} ≤ {number_text(high)}"
    start = f"[{number_text(low)}" if low is not None else f"({number_text(above)}"
    if high is None:
        return f"{kind} ≥ {number_text(low)}" if low is not None else f"{kind} > {number_text(above)}"
    return f"{kind} in {start}, {number_text(high)}]"


def _cell(text: str) -> str:
    """A table cell: a pipe outside code would split the row."""
    parts = str(text).replace("\n", " ").split("`")
    return "`".join(p if i % 2 else p.replace("|", "\\|") for i, p in enumerate(parts))


def _option_name(action: argparse.Action, meta: Any) -> str:
    if not action.option_strings:  # a positional argument
        return f"`{_metavar(action)}`"
    value = "" if (meta or {}).get("choices") else _metavar(action)  # the choices: in the "accepts" column
    return f"`{', '.join(action.option_strings)}{' ' + value if value else ''}`"


def command_markdown(name: str, level: int = 2) -> str:
    """One command's reference: its heading, what it does, its usage line and a table of its options.

    Args:
        name: a command of :data:`introspect.cli.COMMANDS`.
        level: the Markdown heading level of the command's title.

    Returns:
        Markdown text ending in a newline.
    """
    cmd = cli.COMMANDS[name]
    parser = command_parser(name)
    config_cls = cmd.config_class() if cmd.config else None
    meta = _field_meta(config_cls)
    out = [f"{'#' * level} introspect {name}", "", cmd.help[0].upper() + cmd.help[1:] + ".", "",
           "```text", _usage(parser), "```", ""]
    if cmd.config:
        out += [f"Options from the fields of `{cmd.config.name}` (`{cmd.config.module}`), besides the command's own "
                "arguments.", ""]
    out += [_TABLE_OPEN, "", "| option | description | accepts |", "|---|---|---|"]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        required = " **(required)**" if action.required or not action.option_strings else ""
        out.append(f"| {_option_name(action, meta.get(action.dest))}{required} | {_cell(action.help or '')} | "
                   f"{_cell(_accepts(action, meta.get(action.dest)))} |")
    out += ["", "</div>"]
    return "\n".join(out) + "\n"


def cli_reference(level: int = 2) -> str:
    """Every command of the command line, in the order ``introspect --help`` lists them.

    Args:
        level: the Markdown heading level of each command's title.

    Returns:
        Markdown text: a list of the commands (linked to their sections), then one section per command.
    """
    names = list(cli.COMMANDS)
    out = [_TABLE_OPEN, "", "| command | what it does |", "|---|---|"]
    out += [f"| [`introspect {n}`](#introspect-{n}) | {_cell(cli.COMMANDS[n].help)} |" for n in names]
    out += ["", "</div>", ""]
    for n in names:
        out.append(command_markdown(n, level))
    return "\n".join(out)
