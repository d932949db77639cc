"""The command line's parts: a command's record (:class:`Command`), the argument types (paths checked as
they are parsed), the shared flags ``--json`` and ``--behaviours``, and how a command prints its result.
Every other option is a config field (:mod:`introspect.options`). Light: ``introspect --help`` imports this.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from introspect.machine import software
from introspect.options import add_options, config_from_args


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad argument as one line and exit 2 (argparse prints the whole usage)."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


class VersionAction(argparse.Action):
    """``--version``: the package's version and git commit (:func:`~introspect.machine.software`), looked up
    only when asked for, then exit 0."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kw: Any) -> None:  # kw: argparse's own
        super().__init__(option_strings, dest, nargs=0, help="print the version and the git commit, and exit", **kw)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None) -> NoReturn:
        print(software())
        raise SystemExit(0)


# ---------------------------------------------------------------- paths (every other option is a config field)
def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except (OSError, ValueError):  # a name too long, an embedded NUL...
        return False


def existing_file(text: str) -> Path:
    p = Path(text)
    try:
        ok = p.is_file()
    except (OSError, ValueError):
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"file not found: {text}" if not _exists(p) else f"not a file: {text}")
    return p


def existing_dir(text: str) -> Path:
    p = Path(text)
    if not _exists(p):
        raise argparse.ArgumentTypeError(f"not found: {text}")
    return p


def out_path(text: str) -> Path:
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"not a usable path: {text!r}")
    return Path(text)


def json_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def behaviours_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--behaviours", type=existing_dir, default=None,
                   help="folder (or .pt file) of trained behaviours (default: the shipped, noise-free ones)")


def emit(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, sort_keys=True))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


@dataclass(frozen=True)
class ConfigRef:
    """A command's config class, by module and name: imported only when the command runs or shows its help."""

    module: str
    name: str

    def load(self) -> type:
        return getattr(importlib.import_module(self.module), self.name)


@dataclass(frozen=True)
class Command:
    """One subcommand: its help line, its config class (whose fields are its options), its other
    arguments (paths, ``--json``) and its body."""

    help: str
    config: ConfigRef | None
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Any], None]
    required: tuple[str, ...] = ()  # config fields with no default on the command line
    resumes: bool = True  # False: it keeps nothing to go on from (it measures and prints), so it starts over

    def config_class(self) -> type:
        assert self.config is not None, "a command without a config"
        return self.config.load()

    def add_options(self, p: argparse.ArgumentParser) -> None:
        self.add_arguments(p)
        if self.config is not None:
            add_options(p, self.config_class(), required=self.required)

    def config_from(self, a: argparse.Namespace) -> Any:
        return config_from_args(self.config_class(), a) if self.config is not None else None


def again_hint(command: Command | None, kept: str = "") -> str:
    """What to do after an interruption: resume, or (a command that keeps nothing) start over."""
    if command is not None and not command.resumes:
        return "nothing was kept: run it again to start over"
    return f"run the same command again to resume{kept}"
