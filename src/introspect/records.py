"""Records that are JSON documents: frozen dataclasses with a generic ``to_json`` / ``from_json`` (the
introspection stage's VAE info, health, separation scores and t-SNE result; the sweep's summary; the
claims' rows). ``from_json`` builds nested dataclasses from the type hints and refuses keys a record does
not know, unless it is an open record (one another module writes, which may grow), whose ``REST`` field
keeps them; ``scalar_problem`` checks the types of a file's scalars before they become a record.
Shared, below every stage: it knows no stage's records.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from collections.abc import Mapping
from dataclasses import field
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar, Union

import numpy as np

from introspect.options import SCALAR_KINDS, is_scalar

OMIT_NONE = {"omit_none": True}  # field metadata: the key is left out of the JSON when the value is None
# field metadata of an open record (one another module writes, which may grow): its other keys, as read
REST = {"rest": True}


def to_jsonable(obj: Any, keep_nan: bool = False) -> Any:
    """Recursively convert numpy scalars/arrays, tuples and paths; NaN/inf → None (kept as floats with
    ``keep_nan``, which ``json.dumps`` writes as ``NaN``/``Infinity``)."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v, keep_nan) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, keep_nan) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v, keep_nan) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if keep_nan or math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


# ----------------------------------------------------------------------------- JSON <-> dataclasses
def _to_json(value: Any, keep_nan: bool) -> Any:
    if dataclasses.is_dataclass(value):
        out = {}
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if f.metadata.get("rest"):
                out.update({str(k): _to_json(x, keep_nan) for k, x in v.items() if str(k) not in out})
            elif not (f.metadata.get("omit_none") and v is None):
                out[f.name] = _to_json(v, keep_nan)
        return out
    if isinstance(value, Mapping):
        return {str(k): _to_json(v, keep_nan) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_json(v, keep_nan) for v in value]
    return to_jsonable(value, keep_nan)


def _dataclass_from_json(tp: Any, value: Mapping[str, Any]) -> Any:
    hints = typing.get_type_hints(tp)
    fields = dataclasses.fields(tp)
    rest = next((f.name for f in fields if f.metadata.get("rest")), None)
    names = {f.name for f in fields if f.name != rest}
    unknown = {k: v for k, v in value.items() if k not in names}
    if unknown and rest is None:
        raise ValueError(f"{tp.__name__}: unknown field(s) {', '.join(sorted(unknown))}")
    missing = [f.name for f in fields if f.name not in value and f.name != rest and f.init
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{tp.__name__}: no {', '.join(missing)}")
    kwargs = {k: _from_json(hints[k], v) for k, v in value.items() if k in names}
    if rest is not None:
        # a key recorded as null that reads as "not recorded" (None, left out of the JSON) stays with the
        # other keys, so the record is written back as it was read
        nulls = {f.name: None for f in fields if f.metadata.get("omit_none") and f.name in value
                 and value[f.name] is None}
        kwargs[rest] = {**unknown, **nulls}
    return tp(**kwargs)


def _from_json(tp: Any, value: Any) -> Any:
    """``value`` (parsed JSON) as type ``tp``: dataclasses, list/tuple/dict of them, optional ones. A value
    of the wrong kind for a container or a record is a ValueError."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)]
        return _from_json(inner[0], value) if len(inner) == 1 else value
    if isinstance(tp, type) and issubclass(tp, Enum):
        return tp(value)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ValueError(f"{tp.__name__}: expected an object, got {type(value).__name__}")
        return _dataclass_from_json(tp, value)
    if origin in (list, tuple, dict):
        kind = Mapping if origin is dict else (list, tuple)
        if not isinstance(value, kind):
            raise ValueError(f"expected {'an object' if origin is dict else 'a list'}, got {type(value).__name__}")
    if origin is list:
        return [_from_json(args[0], v) for v in value]
    if origin is tuple:
        return tuple(_from_json(args[0], v) for v in value)
    if origin is dict:
        return {k: _from_json(args[1], v) for k, v in value.items()}
    return value


_R = TypeVar("_R", bound="JSONRecord")  # from_json makes the record class it is called on


class JSONRecord:
    """A dataclass that is a JSON document: ``to_json`` (NaN → null, unless ``keep_nan``: a file that has
    always held ``NaN`` keeps it), ``from_json`` (refuses unknown keys unless the record keeps them in a
    ``REST`` field)."""

    def to_json(self, *, keep_nan: bool = False) -> dict[str, Any]:
        return _to_json(self, keep_nan)

    @classmethod
    def from_json(cls: type[_R], d: Mapping[str, Any]) -> _R:
        return _from_json(cls, d)

    @classmethod
    def from_checked_json(cls: type[_R], d: Mapping[str, Any]) -> _R:
        """:meth:`from_json` after :func:`scalar_problem`: a file's record, every scalar of the right kind;
        ValueError, one line saying what is wrong, if it is not one."""
        problem = scalar_problem(cls, d)
        if problem is not None:
            raise ValueError(problem)
        return cls.from_json(d)


def scalar_problem(tp: type, values: Mapping[str, Any], required: tuple[str, ...] = ()) -> str | None:
    """Why ``values`` (parsed JSON) cannot be the dataclass ``tp``'s scalar fields (str, int, float, bool),
    as one line, or None: a field without a default or in ``required`` is missing, or a field holds
    another JSON type (an int is a float; a bool is neither). ``from_json`` checks no scalar's type; keys
    that are not fields are the caller's to judge."""
    hints = typing.get_type_hints(tp)
    for f in dataclasses.fields(tp):
        kind = hints[f.name]
        if f.name not in values:
            no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if no_default or f.name in required:
                return f"{f.name} is missing"
            continue
        if kind in SCALAR_KINDS and not is_scalar(kind, values[f.name]):
            return f"{f.name} must be {SCALAR_KINDS[kind]}, got {reprlib.repr(values[f.name])}"
    return None


def optional_field() -> Any:
    """A field of an open record: None when not recorded (older records lack it), and then left out of the JSON."""
    return field(default=None, metadata=OMIT_NONE)
