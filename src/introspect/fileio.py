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
import hashlib
import io
import json
import os
import stat
import tempfile
import warnings
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from introspect.errors import MACHINE_ERRNOS, MachineFault, UsageError


def os_fault(exc: OSError, action: str, path: str | os.PathLike) -> Exception:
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
def protect_inputs(inputs: Mapping[str, str | os.PathLike | None]) -> Iterator[None]:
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
    """What a file that is not a regular file is, in words ("a FIFO", "a device"...), from its mode."""
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISLNK, "a symbolic link"), (stat.S_ISCHR, "a device"),
                       (stat.S_ISBLK, "a device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_target(path: str | os.PathLike) -> None:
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


def atomic_write_bytes(path: str | os.PathLike, data: bytes, exclusive: bool = False) -> None:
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


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_write_csv(path: str | os.PathLike, header: list[str], rows: Iterable[Iterable[Any]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def atomic_torch_save(path: str | os.PathLike, obj: Any) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def atomic_savez(path: str | os.PathLike, exclusive: bool = False, **arrays: np.ndarray) -> None:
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


def check_writable_dir(folder: str | os.PathLike, what: str = "output folder") -> None:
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


def claim_outputs(outputs: Mapping[str, str | os.PathLike], inputs: Mapping[str, str | os.PathLike | None] = {},
                  option: str = "--out") -> None:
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


# ----------------------------------------------------------------------------- loads
def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise os_fault(exc, "read", path) from None
    return h.hexdigest()


def _readable_file(path: Path, what: str) -> None:
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        raise UsageError(f"{what} not found: {path}") from None
    except OSError as exc:
        raise os_fault(exc, f"read the {what}", path) from None
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{what} {path} is {file_kind(st.st_mode)}, not a file")
    if not os.access(path, os.R_OK):
        raise MachineFault(f"cannot read the {what} {path}: Permission denied")


def safe_torch_load(path: str | os.PathLike, what: str = "checkpoint") -> Any:
    """``torch.load(weights_only=True)``: a crafted pickle runs no code; any failure is a UsageError."""
    path = Path(path)
    _readable_file(path, what)
    try:
        with warnings.catch_warnings():  # torch warns on odd pickles; the error line below says it all
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except OSError as exc:
        if exc.errno in MACHINE_ERRNOS:
            raise os_fault(exc, f"read the {what}", path) from None
        raise UsageError(f"{what} {path} is not a valid weights-only torch file ({exc})") from None
    except Exception as exc:  # unpickling refused, truncated zip, not a torch file...
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"{what} {path} is not a valid weights-only torch file ({msg[:160]})") from None


def load_checkpoint(path: str | os.PathLike, keys: Iterable[str], what: str = "checkpoint") -> dict:
    """A resumable job's checkpoint (:func:`safe_torch_load`), checked to be a dict holding ``keys``."""
    ck = safe_torch_load(path, what)
    if not isinstance(ck, dict):
        raise UsageError(f"{what} {path} is not a checkpoint dict; remove it to start over")
    missing = [k for k in keys if k not in ck]
    if missing:
        raise UsageError(f"{what} {path} has no {', '.join(repr(k) for k in missing)}; remove it to start over")
    return ck


def state_dict_problem(model: torch.nn.Module, state: object, finite: bool = True) -> str | None:
    """What keeps ``state`` from loading into ``model``, in one line (the first missing or unexpected
    key, a wrong shape, not a tensor, NaN/inf if ``finite``), or None if it fits."""
    if not isinstance(state, dict):
        return "is not a state dict"
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    extra = [k for k in state if k not in expected]
    if missing or extra:
        return f"does not match the architecture (missing {missing[:3]}, unexpected {extra[:3]})"
    for k, v in expected.items():
        got = state[k]
        if not isinstance(got, torch.Tensor) or got.shape != v.shape:
            shape = tuple(got.shape) if isinstance(got, torch.Tensor) else type(got).__name__
            return f"{k} has shape {shape}, expected {tuple(v.shape)}"
        if finite and not torch.isfinite(got).all():
            return f"{k} holds NaN or inf"
    return None


def check_state_dict(model: torch.nn.Module, state: object, what: str) -> None:
    """:func:`state_dict_problem` as a UsageError naming ``what`` (before ``load_state_dict``,
    whose errors are pages long)."""
    problem = state_dict_problem(model, state)
    if problem is not None:
        raise UsageError(f"{what}{'' if problem.startswith(('is ', 'does ')) else ':'} {problem}")


def safe_np_load(path: str | os.PathLike, what: str = "dataset") -> dict[str, np.ndarray]:
    """``np.load(allow_pickle=False)`` into a dict; any failure is a UsageError."""
    path = Path(path)
    _readable_file(path, what)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except OSError as exc:
        if exc.errno in MACHINE_ERRNOS:
            raise os_fault(exc, f"read the {what}", path) from None
        raise UsageError(f"{what} {path} is not a readable .npz without pickles ({str(exc)[:160]})") from None
    except (ValueError, zipfile.BadZipFile, EOFError, AttributeError, TypeError) as exc:
        raise UsageError(f"{what} {path} is not a readable .npz without pickles ({str(exc)[:160]})") from None


MAX_JSON_BYTES = 16 << 20  # a JSON input (a preset, a run's config or result, a record): the largest is a few kB


class InputError(UsageError):
    """A file a command reads is missing, not a regular file, or larger than its bound: ``reason`` says which,
    without the path (for a caller that words the line itself)."""

    def __init__(self, message: str, path: Path, reason: str):
        super().__init__(message)
        self.path, self.reason = path, reason


def read_bounded_bytes(path: str | os.PathLike, what: str = "file", limit: int = MAX_JSON_BYTES) -> bytes:
    """The bytes of ``path``, which must be a regular file of at most ``limit`` bytes, checked before it is
    read and again on the open file: a folder, a device (``/dev/zero``), a FIFO (never waited on) or a
    larger file is an :class:`InputError`; no permission, a :class:`MachineFault`."""
    path = Path(path)

    def check(st: os.stat_result) -> None:
        if not stat.S_ISREG(st.st_mode):
            kind = file_kind(st.st_mode)
            raise InputError(f"{what} {path} is {kind}, not a regular file", path, f"it is {kind}, not a regular file")
        if st.st_size > limit:
            raise InputError(f"{what} {path} holds {st.st_size:,} bytes, more than the {limit:,} it may",
                             path, f"it holds {st.st_size:,} bytes, more than the {limit:,} it may")

    def fault(exc: OSError) -> Exception:
        if isinstance(exc, (FileNotFoundError, NotADirectoryError)):
            return InputError(f"{what} not found: {path}", path, "not found")
        if exc.errno in MACHINE_ERRNOS:
            return os_fault(exc, f"read the {what}", path)
        why = (exc.strerror or type(exc).__name__).splitlines()[0]
        return InputError(f"cannot read the {what} {path}: {why}", path, why)

    try:
        check(os.stat(path))
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # O_NONBLOCK: a FIFO swapped in never blocks
    except OSError as exc:
        raise fault(exc) from None
    except ValueError:  # an embedded NUL
        raise InputError(f"{what} not found: {path!r}", path, "not found") from None
    try:
        with os.fdopen(fd, "rb") as f:
            check(os.fstat(f.fileno()))  # the file opened is the one checked
            data = f.read(limit + 1)
    except OSError as exc:
        raise fault(exc) from None
    if len(data) > limit:  # it grew meanwhile
        raise InputError(f"{what} {path} holds more than the {limit:,} bytes it may", path,
                         f"it holds more than the {limit:,} bytes it may")
    return data


def read_json(path: str | os.PathLike, what: str = "file", limit: int = MAX_JSON_BYTES) -> Any:
    """The JSON document in ``path``, a regular file of at most ``limit`` bytes (:func:`read_bounded_bytes`);
    UsageError if it is not one, or not JSON."""
    path = Path(path)
    data = read_bounded_bytes(path, what, limit)
    try:
        return json.loads(data.decode())
    except (ValueError, RecursionError) as exc:  # not UTF-8, not JSON, nested too deep, an int too long
        why = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise UsageError(f"{what} {path} is not valid JSON ({why[:160]})") from None


def read_json_dict(path: str | os.PathLike, what: str = "file") -> dict:
    """:func:`read_json` that must hold a JSON object."""
    obj = read_json(path, what)
    if not isinstance(obj, dict):
        raise UsageError(f"{what} {path} holds a JSON {type(obj).__name__}, not an object")
    return obj
