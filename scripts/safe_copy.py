"""The copies scripts/publish_report.py and scripts/sweep_carry.py make out of a sweep folder.

Every copy reads its source without following a symbolic link (a link is refused, named, with its
target) and keeps the source's permissions or narrower (a 0640 file is never published 0644; the
umask narrows further). Each script fills a new folder beside its destination, which becomes the
destination only once it is whole (:func:`new_folder`), so a failure leaves nothing behind. Errors
are the command line's: :func:`run` prints one line and exits 2 for bad input, 1 for the machine.
Not a command: imported by the scripts beside it (like ``making_of``).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from introspect.errors import MachineFault, UsageError
from introspect.fileio import current_umask, file_kind, os_fault

CHUNK = 1 << 20


def refuse_link(path: Path) -> UsageError:
    """The refusal of a symbolic link found where a sweep's own file or folder should be."""
    try:
        target = os.readlink(path)
    except OSError:
        target = "?"
    return UsageError(f"refusing to copy {path}: it is a symbolic link (to {target}); a sweep folder's files "
                      "are its own: put the file itself there, or remove the link")


def check_no_link(path: Path) -> None:
    """``path`` (a sweep's file or folder, which may be missing) is not a symbolic link."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise os_fault(exc, "read", path) from None
    if stat.S_ISLNK(st.st_mode):
        raise refuse_link(path)


def walk(root: Path) -> Iterator[Path]:
    """Every entry under ``root`` that is not a folder, sorted (links and special files included: whoever
    copies one refuses it). Folders are entered without following a link, so nothing outside is reached."""
    try:
        entries = sorted(os.scandir(root), key=lambda e: e.name)
    except OSError as exc:
        raise os_fault(exc, "read", root) from None
    for entry in entries:
        path = Path(entry.path)
        try:
            is_dir = entry.is_dir(follow_symlinks=False)
        except OSError as exc:
            raise os_fault(exc, "read", path) from None
        if is_dir:
            yield from walk(path)
        else:
            yield path


@contextlib.contextmanager
def open_source(path: Path) -> Iterator[tuple[object, int]]:
    """``path`` opened for reading, and its permission bits; refused (UsageError) if it is a symbolic link
    or not a regular file."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)  # O_NONBLOCK: a FIFO does not hang
    except OSError as exc:
        if exc.errno == errno.ELOOP or os.path.islink(path):
            raise refuse_link(path) from None
        raise os_fault(exc, "read", path) from None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UsageError(f"refusing to copy {path}: it is {file_kind(st.st_mode)}, not a regular file")
        yield f, stat.S_IMODE(st.st_mode)


def read_source(path: Path) -> tuple[bytes, int]:
    """The bytes and permission bits of the regular file ``path`` (see :func:`open_source`)."""
    with open_source(path) as (f, mode):
        try:
            return f.read(), mode
        except OSError as exc:
            raise os_fault(exc, "read", path) from None


def _write_chunks(src, dst) -> None:
    shutil.copyfileobj(src, dst, CHUNK)


def temp_file(path: Path, mode: int, fill: Callable[[object], None]) -> Path:
    """A new temp file beside ``path`` holding what ``fill(file)`` writes, with permissions ``mode`` or
    narrower (no execute bit, the umask applied), fsynced: ready for ``os.replace`` onto ``path``."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise os_fault(exc, "write", path) from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode & 0o666 & ~current_umask())
            fill(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise os_fault(exc, "write", path) from None
        raise
    return Path(tmp)


def copy_file(src: Path, dst: Path) -> None:
    """Copy the regular file ``src`` to ``dst`` (its folder made), through a temp file and a rename; the
    copy's permissions are the source's or narrower."""
    with open_source(src) as (f, mode):
        try:
            dst.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise os_fault(exc, "create the folder of", dst) from None
        tmp = temp_file(dst, mode, lambda out: _write_chunks(f, out))
    try:
        os.replace(tmp, dst)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise os_fault(exc, "write", dst) from None


# ----------------------------------------------------------------------------- the destination folder
def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where the system cannot."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def dest_problem(dest: Path, replace: bool = False) -> str | None:
    """Why ``dest`` cannot become the new folder: it is a link or not a folder, or (without ``replace``)
    a folder that is not empty. None if it is absent, an empty folder, or (``replace``) a folder."""
    try:
        st = os.lstat(dest)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise os_fault(exc, "read", dest) from None
    if not stat.S_ISDIR(st.st_mode):
        kind = "a file" if stat.S_ISREG(st.st_mode) else file_kind(st.st_mode)
        return f"{dest} exists and is {kind}, not a folder"
    if not replace:
        try:
            if any(os.scandir(dest)):
                return f"{dest} exists and is not an empty folder"
        except OSError as exc:
            raise os_fault(exc, "read", dest) from None
    return None


def _swap_in(new: Path, dest: Path, replace: bool) -> None:
    problem = dest_problem(dest, replace)
    if problem is not None:
        raise UsageError(problem + "; nothing was written")
    if not os.path.lexists(dest):
        os.rename(new, dest)
        return
    if not replace:
        try:
            os.rename(new, dest)  # over an empty folder
        except OSError as exc:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
                raise UsageError(f"{dest} is no longer empty (written meanwhile); nothing was written") from None
            raise
        return
    if _exchange(new, dest):  # ``new`` now holds the old folder
        shutil.rmtree(new, ignore_errors=True)
        return
    old = new.with_name(new.name + ".old")
    os.rename(dest, old)
    try:
        os.rename(new, dest)
    except OSError:
        os.rename(old, dest)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def new_folder(dest: Path, replace: bool = False) -> Iterator[Path]:
    """A new empty folder beside ``dest`` to fill in the block; when the block ends without an error it
    becomes ``dest``: it takes the place of an empty folder or, with ``replace``, of the folder there
    (whose files all go, in one exchange where the system has it). On an error (or Ctrl-C) the new
    folder and any parent made for it are removed and ``dest`` is as it was."""
    made: list[Path] = []
    p = dest.parent
    while not os.path.lexists(p) and p != p.parent:
        made.append(p)
        p = p.parent
    try:
        for folder in reversed(made):
            os.mkdir(folder)
        tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".new"))
    except OSError as exc:
        for folder in made:
            with contextlib.suppress(OSError):
                os.rmdir(folder)
        raise os_fault(exc, "write into", dest.parent) from None
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes 0700; a folder follows the umask
        _swap_in(tmp, dest, replace)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        for folder in made:
            with contextlib.suppress(OSError):
                os.rmdir(folder)
        if isinstance(exc, OSError):
            raise os_fault(exc, "write", dest) from None
        if isinstance(exc, (UsageError, MachineFault)) and str(tmp) in str(exc):  # named as the user knows it
            raise type(exc)(str(exc).replace(str(tmp), str(dest))) from None
        raise
