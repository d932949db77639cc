"""The error types the CLI turns into one stderr line: UsageError exits 2, the faults exit 1."""

from __future__ import annotations

import errno as _errno


class UsageError(Exception):
    """Bad input from the user: an argument, a path, a file's contents. Nothing has been written."""


class NumericalFault(RuntimeError):
    """A NaN or inf in a loss or in weights: the run stops; a diagnostic is saved beside its outputs."""


class MachineFault(Exception):
    """The machine, not the input: a full disk, a read-only filesystem, no permission. Exit 1."""


class InUseError(UsageError):
    """Another process holds the lock of this folder or artifact."""


class Interrupted(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: stop cleanly, keep what was checkpointed."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = signum


# errno values that say the machine cannot do it (exit 1); any other OSError is the input's fault (exit 2)
MACHINE_ERRNOS = frozenset(getattr(_errno, name) for name in (
    "ENOSPC", "EDQUOT", "EROFS", "EACCES", "EPERM", "EIO", "ENOMEM", "EMFILE", "ENFILE", "ETXTBSY", "EBUSY",
    "ESTALE", "EAGAIN", "ENOLCK") if hasattr(_errno, name))


def os_error_line(exc: OSError, action: str = "") -> tuple[int, str]:
    """(exit status, one line) for an OSError: 1 for a fault of the machine, 2 for bad input."""
    what = exc.strerror or type(exc).__name__
    paths = [p for p in (exc.filename, exc.filename2) if p is not None]
    where = " -> ".join(str(p) for p in paths)
    line = f"{action + ' ' if action else ''}{where + ': ' if where else ''}{what}"
    return (1 if exc.errno in MACHINE_ERRNOS else 2), line.splitlines()[0] if line else type(exc).__name__
