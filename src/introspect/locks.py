"""Locks: one process at a time on a run folder (:class:`DirectoryLock`) or a single-file artifact
(:func:`artifact_lock`); a second one gets one line naming the holder."""

from __future__ import annotations

import fcntl
import os
import platform
from pathlib import Path
from typing import IO

from introspect.errors import InUseError, UsageError
from introspect.fileio import check_target, os_fault


class PathLock:
    """An exclusive ``flock`` on ``lock_file`` (kept: removing it would race), held by this process
    until exit; a second holder gets one line naming the first (pid and host)."""

    def __init__(self, lock_file: str | os.PathLike[str], what: str):
        self.path = Path(lock_file)
        self.what = what
        self.fh: IO[str] | None = None  # open while held

    def __enter__(self) -> PathLock:
        check_target(self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise UsageError(f"cannot lock {self.what}: a part of {self.path.parent} is a file, not a folder") \
                from None
        except OSError as exc:
            raise os_fault(exc, "create", self.path.parent) from None
        try:
            fh = open(self.path, "a+")
        except OSError as exc:
            raise os_fault(exc, "lock", self.what) from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise InUseError(f"{self.what} is in use by {holder}; wait for it or choose another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {platform.node()}\n")
        fh.flush()
        self.fh = fh
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fh is not None:
            fcntl.flock(self.fh, fcntl.LOCK_UN)
            self.fh.close()
            self.fh = None


class DirectoryLock(PathLock):
    """An exclusive lock on a run folder (``<folder>/.lock``): two processes on one folder cannot
    corrupt it (``reproduce``, ``train-choreographer``, ``train-behaviours``)."""

    def __init__(self, root: str | os.PathLike[str]):
        super().__init__(Path(root) / ".lock", str(root))


LOCK_NAME = ".lock"


def artifact_lock(path: str | os.PathLike[str]) -> PathLock:
    """The lock of a single-file artifact (a VAE): ``.<name>.lock`` beside it."""
    path = Path(path)
    return PathLock(path.parent / f".{path.name}.lock", str(path))
