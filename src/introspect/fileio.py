"""Atomic writes, safe loads and the one place that decides what may be written where.

Every file this package writes goes through :func:`atomic_write_bytes`: a temp file in the same
folder, fsync, a rename, so a half-written file is never read as complete; it honours the
umask; it refuses to replace anything that is not a regular file (a folder, a device, a FIFO, a
symlink) or a file the running command reads (its inputs, see :func:`protect_inputs`). Commands
name their outputs up front (:func:`claim_outputs`): collisions between them, with their inputs,
and an unwritable destination are refused before any work. Nothing is ever unpickled. Every
``OSError`` becomes a :class:`UsageError` (bad input) or a :class:`MachineFault` (the machine).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from introspect.errors import MACHINE_ERRNOS, MachineFault, UsageError


def os_fault(exc: OSError, action: str, path: str | os.PathLike[str]) -> Exception:
    """The one-line error for an OSError while doing ``action`` on ``path``: a MachineFault (full
    disk, read-only filesystem, no permission...) or a UsageError (not a folder, not found...)."""
    why = exc.strerror or str(exc) or type(exc).__name__
    msg = f"cannot {action} {path}: {why}".splitlines()[0]
    return MachineFault(msg) if exc.errno in MACHINE_ERRNOS else UsageError(msg)


def current_umask() -> int:
    """The process umask, read without changing it (Linux), else by setting it back at once."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# (st_dev, st_ino) of the files the running command reads: never written over (see protect_inputs)
_PROTECTED: dict[tuple[int, int], str] = {}


@contextlib.contextmanager
def protect_inputs(inputs: Mapping[str, str | os.PathLike[str] | None]) -> Iterator[None]:
    """While active, :func:`atomic_write_bytes` refuses to replace any of these files
    (``{role: path}``; missing paths and None are ignored)."""
    added = []
    for role, p in inputs.items():
        if p is None:
            continue
        try:
            st = os.stat(p)
        except OSError:
            continue
        key = (st.st_dev, st.st_ino)
        if key not in _PROTECTED:
            _PROTECTED[key] = f"{role} {p}"
            added.append(key)
    try:
        yield
    finally:
        for key in added:
            _PROTECTED.pop(key, None)


def file_kind(mode: int) -> str:
    """What a file is, in words ("a file", "a folder", "a FIFO", "a device"...), from its mode."""
    for test, name in ((stat.S_ISREG, "a file"), (stat.S_ISDIR, "a folder"), (stat.S_ISLNK, "a symbolic link"),
                       (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_target(path: str | os.PathLike[str]) -> None:
    """Refuse (UsageError) to write ``path`` if it exists and is not a regular file, or is an input."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except NotADirectoryError:
        raise UsageError(f"cannot write {path}: a part of its path is a file, not a folder") from None
    except OSError as exc:
        raise os_fault(exc, "write", path) from None
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"refusing to write {path}: it is {file_kind(st.st_mode)}, not a regular file")
    owner = _PROTECTED.get((st.st_dev, st.st_ino))
    if owner is not None:
        raise UsageError(f"refusing to write {path}: it is the {owner} this command reads; choose another --out")


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, exclusive: bool = False) -> None:
    """Write ``data`` to ``path`` through a temp file in the same folder and a rename.

    ``exclusive``: fail (UsageError) if ``path`` exists by then, instead of replacing it."""
    path = Path(path)
    check_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise UsageError(f"cannot write {path}: a part of its path is a file, not a folder") from None
    except OSError as exc:
        raise os_fault(exc, "create the folder of", path) from None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise os_fault(exc, "write", path) from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~current_umask())  # mkstemp makes 0600; outputs follow the umask
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if exclusive:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise UsageError(f"{path} exists (written by another process meanwhile); nothing replaced") from None
            os.unlink(tmp)
        else:
            os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise os_fault(exc, "write", path) from None
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_write_csv(path: str | os.PathLike[str], header: list[str], rows: Iterable[Iterable[Any]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def torch_bytes(obj: Any) -> bytes:
    """What ``torch.save`` writes of ``obj``: the bytes :func:`atomic_torch_save` puts in its file."""
    import torch  # the caller holds tensors, so torch is loaded already; this module stays light

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def atomic_torch_save(path: str | os.PathLike[str], obj: Any) -> None:
    atomic_write_bytes(path, torch_bytes(obj))


def atomic_savez(path: str | os.PathLike[str], exclusive: bool = False, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **cast(dict[str, Any], arrays))  # (numpy's stubs type **kwds as its own flags)
    atomic_write_bytes(path, buf.getvalue(), exclusive=exclusive)


# ----------------------------------------------------------------------------- before any work
def _nearest_existing(path: Path) -> Path:
    p = path
    while True:
        try:
            os.lstat(p)
            return p
        except FileNotFoundError:
            if p.parent == p:
                return p
            p = p.parent
        except NotADirectoryError:
            p = p.parent
        except OSError:
            return p


PACKAGE_DIR = Path(__file__).resolve().parent  # the installed package: never an output


def _inside_package(folder: Path) -> Path | None:
    """The package folder if ``folder`` (resolved, symlinks followed) lies in it, else None."""
    try:
        resolved = folder.resolve()
    except (OSError, RuntimeError):
        return None
    return PACKAGE_DIR if resolved == PACKAGE_DIR or PACKAGE_DIR in resolved.parents else None


def check_writable_dir(folder: str | os.PathLike[str], what: str = "output folder") -> None:
    """Can files be created in ``folder`` (made if missing)? Checked by creating and removing a temp
    file in it, or in its nearest existing ancestor: UsageError if a part of it is not a folder,
    MachineFault if the filesystem is read-only or the permission is missing. Writes nothing."""
    folder = Path(folder)
    inside = _inside_package(folder)
    if inside is not None:
        raise UsageError(f"{what} {folder} is inside the installed introspect package ({inside}); its files "
                         "(the shipped behaviours among them) are not outputs: choose another --out")
    base = _nearest_existing(folder)
    try:
        st = os.stat(base)
    except OSError as exc:
        raise os_fault(exc, f"use the {what}", folder) from None
    if not stat.S_ISDIR(st.st_mode):
        if base == folder:
            raise UsageError(f"{what} {folder} is {file_kind(st.st_mode)}, not a folder")
        raise UsageError(f"cannot create the {what} {folder}: {base} is {file_kind(st.st_mode)}, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(dir=base, prefix=".introspect-probe.", suffix=".tmp")
    except OSError as exc:
        raise os_fault(exc, f"write into the {what}", folder if base == folder else base) from None
    os.close(fd)
    os.unlink(tmp)


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.parent.resolve() / a.name == b.parent.resolve() / b.name


def claim_outputs(outputs: Mapping[str, str | os.PathLike[str]],
                  inputs: Mapping[str, str | os.PathLike[str] | None] = {}, option: str = "--out") -> None:
    """Before any work, for the fixed set of files a command will write (``{role: path}``): no two
    are the same file, none is one of the command's ``inputs`` (``{role: path}``), each is absent or
    a regular file, and each folder is writable. UsageError / MachineFault otherwise."""
    outs = {role: Path(p) for role, p in outputs.items()}
    ins = {role: Path(p) for role, p in inputs.items() if p is not None}
    roles = list(outs)
    for i, a in enumerate(roles):
        for b in roles[i + 1:]:
            if _same(outs[a], outs[b]):
                raise UsageError(f"{option}: the {a} and the {b} would both be {outs[a]}; choose another name")
        for role, p in ins.items():
            if _same(outs[a], p):
                raise UsageError(f"{option}: the {a} would be written over the {role} {p}; choose another name")
    for p in outs.values():
        check_target(p)
    for folder in sorted({str(p.parent) for p in outs.values()}):
        check_writable_dir(folder)
