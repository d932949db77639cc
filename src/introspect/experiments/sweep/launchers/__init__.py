"""Where a sweep's jobs run: one :class:`Launcher` protocol, a local process pool (the default,
:mod:`.local`) and a Ray cluster (:mod:`.ray`). The scheduler (:mod:`introspect.experiments.sweep.schedule`)
decides what runs when; a launcher only runs what it is given."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

from introspect.experiments.config import BACKENDS
from introspect.experiments.sweep.execute import JobReturn
from introspect.experiments.sweep.launchers.local import LocalLauncher
from introspect.experiments.sweep.launchers.ray import RayLauncher
from introspect.experiments.sweep.plan import Job

__all__ = ["BACKENDS", "Launcher", "LocalLauncher", "RayLauncher", "make_launcher"]


class Launcher(Protocol):
    slots: int  # how many jobs it runs at once

    def submit(self, job: Job, root: Path) -> None:
        """Start ``job`` (its files under ``root``); at most ``slots`` at a time."""

    def wait_any(self) -> list[tuple[Job, JobReturn]]:
        """Block until at least one submitted job has ended; those jobs and their returns."""

    def close(self) -> None:
        """Every job has ended: release the workers."""

    def abort(self) -> None:
        """Stop now: running jobs are stopped and waited for, so nothing writes into the folder after."""


def make_launcher(backend: str, workers: int, ray_address: str | None = None) -> Launcher:
    """The launcher of ``backend`` (``ray`` needs the ``ray`` extra, imported when the launcher starts)."""
    if backend == "ray":
        return RayLauncher(ray_address, workers)
    return LocalLauncher(workers)
