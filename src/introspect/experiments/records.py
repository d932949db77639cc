"""Records that are JSON documents: frozen dataclasses with a generic ``to_json`` / ``from_json``
(the summary's records, the claims' rows). ``from_json`` builds nested dataclasses from the type hints and
refuses keys a record does not know, unless it is an open record (one another module writes, which may
grow), whose ``REST`` field keeps them.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import field
from typing import Any, Mapping, Union

from introspect.experiments.stats import to_jsonable

OMIT_NONE = {"omit_none": True}  # field metadata: the key is left out of the JSON when the value is None
# field metadata of an open record (one another module writes, which may grow): its other keys, as read
REST = {"rest": True}


# ----------------------------------------------------------------------------- JSON <-> dataclasses
def _to_json(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        out = {}
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if f.metadata.get("rest"):
                out.update({str(k): _to_json(x) for k, x in v.items() if str(k) not in out})
            elif not (f.metadata.get("omit_none") and v is None):
                out[f.name] = _to_json(v)
        return out
    if isinstance(value, Mapping):
        return {str(k): _to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_json(v) for v in value]
    return to_jsonable(value)


def _dataclass_from_json(tp: Any, value: Mapping) -> Any:
    hints = typing.get_type_hints(tp)
    fields = dataclasses.fields(tp)
    rest = next((f.name for f in fields if f.metadata.get("rest")), None)
    names = {f.name for f in fields if f.name != rest}
    unknown = {k: v for k, v in value.items() if k not in names}
    if unknown and rest is None:
        raise ValueError(f"{tp.__name__}: unknown field(s) {', '.join(sorted(unknown))}")
    kwargs = {k: _from_json(hints[k], v) for k, v in value.items() if k in names}
    if rest is not None:
        # a key recorded as null that reads as "not recorded" (None, left out of the JSON) stays with the
        # other keys, so the record is written back as it was read
        nulls = {f.name: None for f in fields if f.metadata.get("omit_none") and f.name in value
                 and value[f.name] is None}
        kwargs[rest] = {**unknown, **nulls}
    return tp(**kwargs)


def _from_json(tp: Any, value: Any) -> Any:
    """``value`` (parsed JSON) as type ``tp``: dataclasses, list/tuple/dict of them, optional ones."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)]
        return _from_json(inner[0], value) if len(inner) == 1 else value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ValueError(f"{tp.__name__}: expected an object, got {type(value).__name__}")
        return _dataclass_from_json(tp, value)
    if origin is list:
        return [_from_json(args[0], v) for v in value]
    if origin is tuple:
        return tuple(_from_json(args[0], v) for v in value)
    if origin is dict:
        return {k: _from_json(args[1], v) for k, v in value.items()}
    return value


class JSONRecord:
    """A dataclass that is a JSON document: ``to_json`` (NaN → null), ``from_json`` (refuses unknown keys
    unless the record keeps them in a ``REST`` field)."""

    def to_json(self) -> dict:
        return _to_json(self)

    @classmethod
    def from_json(cls, d: Mapping):
        return _from_json(cls, d)


def optional_field() -> Any:
    """A field of an open record: None when not recorded (older records lack it), and then left out of the JSON."""
    return field(default=None, metadata=OMIT_NONE)
