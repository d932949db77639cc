"""Ctrl-C and SIGTERM, one policy for the package: both stop what runs the same way, as an exception.

- :func:`command_handlers`: the CLI's, while one command runs. SIGINT raises KeyboardInterrupt and
  SIGTERM :class:`~introspect.errors.Interrupted` (a KeyboardInterrupt too), so temporary files are
  removed and ``reproduce`` stops its workers and releases its lock last. A signal that comes while a
  module is being imported is held until the import is over (raised inside an extension's import, it
  can abort the process), then raised.
- :func:`sigterm_as_interrupt`: the same for SIGTERM around a sweep started from Python.
- :func:`ignored`: signals held off while a launcher starts or stops its workers (a process started
  meanwhile inherits them).
- :func:`ctrl_c_deferred`: Ctrl-C held while the package's heavy imports load.

The ``introspect`` console script (``_introspect_entry``) records signals from its first line, before
this module is loaded; it leaves them in :data:`PENDING`. Torch-free and light.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType

from introspect.errors import Interrupted

PENDING: list[int] = []  # received by the console script while it imported the CLI (before command_handlers)
RECEIVED: list[int] = []  # received while a command ran (an interrupt can surface as another error)
_DEFERRED: list[int] = []  # a signal that came during an import, raised once the import is over
_RETRY_SECONDS = 0.02
STOPPING = (signal.SIGINT, signal.SIGTERM)


def stop_word(signum: int) -> str:
    """How the CLI says a command was stopped by ``signum``."""
    return "terminated" if signum == signal.SIGTERM else "interrupted"


def _in_import(frame: FrameType | None) -> bool:
    """Is ``frame`` (or a caller) running an import? An exception raised there can cross C++ frames that
    cannot take it: torch's import then aborts the process (pybind11's error_already_set, SIGABRT)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _raise_for(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)


def _on_signal(signum: int, frame: FrameType | None) -> None:
    RECEIVED.append(signum)
    if _in_import(frame):  # deferred: raised by _retry once the import has finished
        _DEFERRED.append(signum)
        signal.setitimer(signal.ITIMER_REAL, _RETRY_SECONDS)
        return
    _raise_for(signum)


def _retry(signum: int, frame: FrameType | None) -> None:
    """SIGALRM: raise a deferred signal now, unless an import is still running (then look again soon)."""
    if not _DEFERRED:
        return
    if _in_import(frame):
        signal.setitimer(signal.ITIMER_REAL, _RETRY_SECONDS)
        return
    pending = _DEFERRED[0]
    _DEFERRED.clear()
    _raise_for(pending)


@contextlib.contextmanager
def command_handlers() -> Iterator[None]:
    """SIGINT and SIGTERM stop the command as exceptions meanwhile (:data:`RECEIVED` lists them); the
    previous handlers come back after, and no deferred signal fires then. A signal ignored at the start
    (a background job's SIGINT) stays ignored; outside the main thread nothing is installed."""
    old = {}
    RECEIVED.clear()
    _DEFERRED.clear()
    for sig in STOPPING:
        try:
            if signal.getsignal(sig) is signal.SIG_IGN:
                continue
            old[sig] = signal.signal(sig, _on_signal)
        except (ValueError, OSError):  # not the main thread
            pass
    if old:
        try:
            old[signal.SIGALRM] = signal.signal(signal.SIGALRM, _retry)
        except (ValueError, OSError):
            pass
    try:
        yield
    finally:
        if signal.SIGALRM in old:
            signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in old.items():
            try:
                signal.signal(sig, handler)
            except (ValueError, OSError, TypeError):
                pass


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`Interrupted` (a KeyboardInterrupt) in the main thread, as Ctrl-C does,
    unless a handler is installed already (the CLI's) or this is not the main thread."""
    old = None
    try:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            def handler(signum: int, frame: FrameType | None) -> None:
                raise Interrupted(signum)

            old = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def ignored(*sigs: int) -> Iterator[None]:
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


@contextlib.contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """A Ctrl-C while the heavy imports load is held until they end, then exits with one line: raised inside
    a C extension's import, a KeyboardInterrupt can come out as another error (numpy turns it into an
    ImportError), a traceback. Only where Ctrl-C still has Python's default handler, in the main thread."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if caught:  # the CLI's handlers are not up yet
        sys.stderr.write("introspect: interrupted\n")
        raise SystemExit(130)


__all__ = ["PENDING", "RECEIVED", "STOPPING", "command_handlers", "ctrl_c_deferred", "ignored",
           "sigterm_as_interrupt", "stop_word"]
