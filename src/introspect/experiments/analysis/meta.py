"""``meta.json``: the report's record of the run, as one record (``build`` writes it, the report reads it)."""

from __future__ import annotations

from dataclasses import dataclass

from introspect.records import JSONRecord, optional_field


@dataclass(frozen=True)
class RunMeta(JSONRecord):
    """The sweep's preset, its wall time (seconds, every session's), the command that ran it, the machine,
    the date the report was built, and how many sessions the wall time sums (None: not recorded)."""

    preset: str | None = None
    wall_time: float | None = None
    command: str | None = None
    machine: str | None = None
    date: str | None = None
    sessions: int | None = optional_field()
