"""The record of a job that failed when the sweep last ran it: the engine makes it, the summary and the
report keep and show it."""

from __future__ import annotations

from dataclasses import dataclass

from introspect.records import JSONRecord


@dataclass(frozen=True)
class FailedJob(JSONRecord):
    """A job that failed when the sweep last ran it, and why: its key, its kind, what it writes (a run's
    folder, the video's file) and its fault (the exception's class, its message's first line, whether the
    machine is to blame)."""

    key: str
    kind: str
    output: str
    exception: str
    message: str
    machine: bool = False

    @property
    def error(self) -> str:
        """One line for people: "RuntimeError: ..."."""
        return f"{self.exception}: {self.message}" if self.message else self.exception
