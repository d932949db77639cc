"""Where a sweep's jobs run: one :class:`Launcher` protocol, a local process pool (the default,
:mod:`.local`) and a Ray cluster (:mod:`.ray`). The scheduler (:mod:`introspect.experiments.schedule`)
decides what runs when; a launcher only runs what it is given."""

from __future__ import annotations

import contextlib
import signal
from pathlib import Path
from typing import Protocol

from introspect.experiments.execute import JobReturn
from introspect.experiments.plan import Job

BACKENDS = ("local", "ray")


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
    if backend == "ray":
        from introspect.experiments.launchers.ray import RayLauncher

        return RayLauncher(ray_address, workers)
    from introspect.experiments.launchers.local import LocalLauncher

    return LocalLauncher(workers)


@contextlib.contextmanager
def signals_ignored(*sigs: int):
    """Signals ignored meanwhile (the main thread only): a process started now inherits SIG_IGN."""
    old = {}
    try:
        for sig in sigs:
            try:
                old[sig] = signal.signal(sig, signal.SIG_IGN)
            except (ValueError, OSError):
                pass
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
