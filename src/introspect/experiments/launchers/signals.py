"""Signals held off while a launcher starts or stops its workers (a process started meanwhile inherits them)."""

from __future__ import annotations

import contextlib
import signal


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
