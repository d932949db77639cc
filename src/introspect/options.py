"""Options declared once: on the fields of the config dataclasses.

Each field of a config says its default, a one-line help and its bounds or choices (``option``,
``seed_option``...). From that one declaration:

- ``check_fields(config)`` (called by each config's ``validate()``) refuses a value out of bounds
  with a :class:`ConfigError` naming the field, for library users and the CLI alike;
- ``add_options(parser, Config)`` gives the command line a ``--field-name`` per field, with the
  field's default and help; ``config_from_args(Config, args)`` builds the config back;
- a ConfigError holds the fields it names as data, and the CLI writes each as its flag
  (``episodes`` -> ``--episodes``).

Torch-free and light: ``introspect --help`` imports this.
"""

from __future__ import annotations

import dataclasses
import math
import re
import reprlib
import types
import typing
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, overload

from introspect.errors import UsageError

MAX_SEED = 2**32 - 1  # what every random generator used here accepts (scikit-learn's random_state at most)
MAX_EPISODES = 10_000_000  # ~110 core-hours of one run's physics (50 steps of ~0.8 ms per episode)
EPISODES_WHY = "about 110 core-hours of physics per run already"
MAX_WORKERS = 1024
WORKERS_WHY = "one process each"

_T = TypeVar("_T")  # a field's value: ``option`` is typed as what its default (or default_factory) makes

if TYPE_CHECKING:  # _typeshed exists for the type checker only
    from _typeshed import DataclassInstance

    class _DataclassConfig(DataclassInstance, Protocol):
        """A :class:`Config` dataclass (what ``config_from_json`` reads a file into)."""

        def validate(self) -> None: ...


_C = TypeVar("_C", bound="_DataclassConfig")  # config_from_json returns the config class it is given


@dataclasses.dataclass(frozen=True)
class FieldName:
    """A config field named inside a :class:`ConfigError`'s message: written as the field for library
    callers, as its flag by the CLI."""

    name: str


class ConfigError(UsageError, ValueError):
    """A config field holds a value it cannot take: ``field`` names it; the message is text and the
    :class:`FieldName` s it names (the field, and the other fields of a rule across fields). :meth:`text`
    writes each field as its caller names it: the CLI's ``--episodes must be positive, got 0``. A message
    that names no field is prefixed by the field. A bad value: also a ValueError for library callers."""

    def __init__(self, field: str, *message: str | FieldName):
        self.field, self.message = field, message
        named = [m.name for m in message if isinstance(m, FieldName)]
        self.fields = (field, *(n for n in dict.fromkeys(named) if n != field))
        super().__init__(self.text())

    def text(self, name: Callable[[str], str] = str) -> str:
        """The message with each field written as ``name(field)``."""
        words = "".join(name(m.name) if isinstance(m, FieldName) else m for m in self.message)
        return words if any(isinstance(m, FieldName) for m in self.message) else f"{name(self.field)}: {words}"


@overload
def option(default: _T, help: str, *, low: float | None = None, high: float | None = None, why: str = "",
           choices: Sequence[Any] | None = None, flag: str | None = None, cli: bool = True,
           metavar: Any = None, label: str = "", default_factory: None = None, above: float | None = None) -> _T: ...


@overload
def option(default: None, help: str, *, low: float | None = None, high: float | None = None, why: str = "",
           choices: Sequence[Any] | None = None, flag: str | None = None, cli: bool = True, metavar: Any = None,
           label: str = "", default_factory: Callable[[], _T], above: float | None = None) -> _T: ...


def option(default: Any, help: str, *, low: float | None = None, high: float | None = None, why: str = "",
           choices: Sequence[Any] | None = None, flag: str | None = None, cli: bool = True,
           metavar: Any = None, label: str = "", default_factory: Callable[[], Any] | None = None,
           above: float | None = None) -> Any:  # Any: a dataclasses.Field, which the fields' types stand for
    """A config field: ``default``, a one-line ``help``, and what it may hold (``low``/``high``,
    inclusive; ``above``: strictly more than this, for values that cannot train at 0, like a learning
    rate; ``why`` says why ``high`` is there; ``choices``). ``flag``: the CLI name when it is not
    ``--field-name`` (e.g. ``--no-standardize``); ``cli=False``: not on the command line; ``label``:
    what an unknown choice is called in the error (default: the field's name)."""
    meta = {"help": help, "low": low, "high": high, "why": why, "choices": tuple(choices) if choices else None,
            "flag": flag, "cli": cli, "metavar": metavar, "label": label, "above": above}
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def seed_option(default: int | None = 0, help: str = "run seed") -> Any:
    return option(default, help, low=0, high=MAX_SEED,
                  why="2**32 - 1, what every random generator used here accepts")


def noise_option(help: str = "observation noise level in [0, 1]") -> float:
    return option(0.0, help, low=0.0, high=1.0)


def lr_option(default: float, help: str = "Adam learning rate") -> float:
    """A learning rate: more than 0 (nothing trains at 0) and at most 10."""
    return option(default, help, above=0.0, high=10.0, why="Adam's steps would be as large as the weights")


def episodes_option(default: int | tuple[int, ...] | None, help: str, high: int = MAX_EPISODES,
                    why: str = EPISODES_WHY) -> Any:
    return option(default, help, low=1, high=high, why=why)


def check_fields(config: Any) -> None:
    """Every field of ``config`` within its declared bounds and choices, every float finite
    (ConfigError naming the first field that is not)."""
    for f in dataclasses.fields(config):
        value, meta = getattr(config, f.name), f.metadata
        for v in value if isinstance(value, tuple) and meta.get("choices") is not None else (value,):
            if meta.get("choices") is not None and v is not None and v not in meta["choices"]:
                raise ConfigError(f.name, f"unknown {meta.get('label') or f.name.replace('_', ' ')} {v!r}; choose "
                                          f"from {', '.join(map(str, meta['choices']))}")
        low, high, above = meta.get("low"), meta.get("high"), meta.get("above")
        for v in value if isinstance(value, (tuple, list)) else (value,):
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f.name, FieldName(f.name), f" must be a finite number, got {v!r}")
            if v is None or (low is None and high is None and above is None):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f.name, FieldName(f.name), f" must be a number, got {v!r}")
            if above is not None and v <= above:
                raise ConfigError(f.name, FieldName(f.name), f" must be more than {number_text(above)}, got {v!r}")
            if low is not None and v < low:
                bound = "positive" if low == 1 else f"at least {number_text(low)}"
                raise ConfigError(f.name, FieldName(f.name), f" must be {bound}, got {v!r}")
            if high is not None and v > high:
                raise ConfigError(f.name, FieldName(f.name),
                                  f" {v!r} is more than the limit {number_text(high)}{_why(meta)}")


def number_text(x: float) -> str:
    """A bound as the messages and the CLI reference write it: ``1000000``, ``0.5``, ``1e-06`` (``:g``
    alone would write a million as ``1e+06``)."""
    return str(x) if isinstance(x, int) else f"{x:.12g}"


def _why(meta: Any) -> str:
    return f" ({meta['why']})" if meta.get("why") else ""


class Config:
    """Base of the config dataclasses: ``validate()`` checks every field's declared bounds; a config
    with rules across fields adds them after ``super().validate()``."""

    def validate(self) -> None:
        check_fields(self)


def flag_of(config_cls: type, field: str) -> str:
    """The command-line flag of a config field."""
    for f in dataclasses.fields(config_cls):
        if f.name == field:
            return f.metadata.get("flag") or "--" + field.replace("_", "-")
    return "--" + field.replace("_", "-")


@dataclasses.dataclass(frozen=True)
class FieldType:
    """A config field's type, resolved from its annotation: a scalar (int, float, str or bool), maybe None, or a
    tuple of one scalar type (``length`` values, or any number: -1)."""

    scalar: type
    optional: bool = False
    length: int | None = None  # a tuple's length (-1: any); None: not a tuple

    def problem(self, value: Any) -> str | None:
        """Why ``value`` (parsed JSON: lists for tuples) is not of this type, or None."""
        if value is None:
            return None if self.optional else "null"
        if self.length is None:
            return None if is_scalar(self.scalar, value) else f"not {SCALAR_KINDS[self.scalar]}"
        if not isinstance(value, (list, tuple)):
            return "not a list"
        if self.length >= 0 and len(value) != self.length:
            return f"not {self.length} values"
        return None if all(is_scalar(self.scalar, v) for v in value) else f"not a list of {SCALAR_KINDS[self.scalar]}s"


SCALAR_KINDS = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}  # what a JSON scalar is


def is_scalar(kind: type, v: Any) -> bool:
    """Is the parsed JSON value ``v`` of the scalar type ``kind`` (an int is a float; a bool is neither)?"""
    if kind is bool or isinstance(v, bool):  # JSON's true/false: only a bool, never a number
        return kind is bool and isinstance(v, bool)
    return isinstance(v, (int, float) if kind is float else kind)


def field_type(config_cls: type, name: str) -> FieldType | None:
    """The type of field ``name`` of ``config_cls``, or None if it is no :class:`FieldType` (a dict, a record)."""
    tp = typing.get_type_hints(config_cls)[name]
    args = typing.get_args(tp)
    optional = typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args
    if optional:
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            return None
        tp, args = inner[0], typing.get_args(inner[0])
    if typing.get_origin(tp) is tuple and args and len(set(args) - {Ellipsis}) == 1 and args[0] in SCALAR_KINDS:
        return FieldType(args[0], optional, -1 if Ellipsis in args else len(args))
    return FieldType(tp, optional) if tp in SCALAR_KINDS else None


def config_from_json(config_cls: type[_C], values: Any, required: Sequence[str] = ()) -> _C:
    """The config ``values`` (parsed JSON: a file's object) holds, every field's type checked (a list becomes a
    tuple; a field left out keeps its default, unless it is ``required``), then validated. UsageError naming
    an unknown or missing field; ConfigError naming a field of the wrong type, or out of bounds."""
    if not isinstance(values, dict):
        raise UsageError(f"holds a JSON {type(values).__name__}, not an object")
    known = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise UsageError(f"unknown field(s) {', '.join(map(str, unknown))}")
    missing = [n for n in required if n not in values]
    if missing:
        raise UsageError(f"{missing[0]} is missing")
    for name, value in values.items():
        kind = field_type(config_cls, name)
        problem = kind.problem(value) if kind is not None else "not a value a file can hold"
        if problem is not None:
            raise ConfigError(name, FieldName(name), f" has an invalid value {reprlib.repr(value)} ({problem})")
    config = config_cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
    config.validate()
    return config


# ASCII decimal parsers (bounds are checked later, by check_fields). A field of another type is a programming error.
def _ascii_number(kind: type) -> Any:
    """int / float of an ASCII decimal only: Python's own parsers also take '1_0' and other scripts' digits."""
    pattern = re.compile(r"[+-]?[0-9]+" if kind is int else
                         r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|[+-]?(inf|nan)", re.IGNORECASE)

    def parse(text: str) -> Any:
        if not pattern.fullmatch(text.strip()):
            raise ValueError(f"not an ASCII decimal number: {text!r}")
        return kind(text)

    parse.__name__ = kind.__name__  # argparse names the type in its error: "invalid int value: '1_0'"
    return parse


_PARSERS: dict[type, Any] = {int: _ascii_number(int), float: _ascii_number(float), str: str}


def _parse(config_cls: type, field: dataclasses.Field[Any]) -> Any:
    kind = field_type(config_cls, field.name)
    if kind is None or kind.scalar not in _PARSERS:
        raise TypeError(f"option {field.name}: its type {field.type!r} has no command-line parser")
    return _PARSERS[kind.scalar]


def add_options(parser: Any, config_cls: type, only: Sequence[str] | None = None,
                required: Sequence[str] = ()) -> None:
    """One argument per field of ``config_cls`` (those in ``only`` if given), in field order.

    bool fields become switches (``flag`` names the one that flips the default); tuple fields take
    as many values as their default has; ``required`` fields have no default on the command line."""
    for f in dataclasses.fields(config_cls):
        meta = f.metadata
        if not meta.get("cli", True) or (only is not None and f.name not in only):
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        flag = meta.get("flag") or "--" + f.name.replace("_", "-")
        help_text = meta.get("help", "")
        if field_type(config_cls, f.name) == FieldType(bool):
            parser.add_argument(flag, dest=f.name, action="store_false" if default else "store_true",
                                help=help_text)
            continue
        kw: dict[str, Any] = {"dest": f.name, "type": _parse(config_cls, f), "help": help_text}
        if meta.get("choices") is not None:  # checked by validate(), like every other bound
            kw["metavar"] = "|".join(map(str, meta["choices"]))
        if meta.get("metavar") is not None:
            kw["metavar"] = meta["metavar"]
        if isinstance(default, tuple):
            kw["nargs"] = len(default)
        if f.name in required:
            kw["required"] = True
        else:
            kw["default"] = list(default) if isinstance(default, tuple) else default
            if default is not None:
                shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
                kw["help"] = f"{help_text} (default {shown})"
        parser.add_argument(flag, **kw)


def config_from_args(config_cls: type, args: Any, **extra: Any) -> Any:
    """The config whose fields the parsed ``args`` hold (fields not on the command line keep their
    defaults; ``extra`` sets others)."""
    values = {}
    for f in dataclasses.fields(config_cls):
        if f.metadata.get("cli", True) and hasattr(args, f.name):
            v = getattr(args, f.name)
            values[f.name] = tuple(v) if isinstance(v, list) else v
    return config_cls(**{**values, **extra})
