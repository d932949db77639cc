"""Safe loads: reads of regular files under a size bound (JSON documents), weights-only torch loads and
checkpoints, ``.npz`` datasets without pickles, the sha256 of a file and of a module's state dict, and the
check of a state dict against its model. A bad file is one :class:`UsageError` naming it and what is wrong."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import warnings
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from introspect.errors import MACHINE_ERRNOS, MachineFault, UsageError
from introspect.fileio import file_kind, os_fault

if TYPE_CHECKING:
    import torch


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise os_fault(exc, "read", path) from None
    return h.hexdigest()


def module_sha256(module: torch.nn.Module) -> str:
    """sha256 of a module's state dict (names, dtypes, shapes and bytes): which network a recording is of. The
    same for a network read from its file and for one in memory, however its file was saved."""
    import torch  # the caller holds tensors or wants them, so torch is loaded: this module stays light

    h = hashlib.sha256()
    for name, t in module.state_dict().items():
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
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


def safe_torch_load(path: str | os.PathLike[str], what: str = "checkpoint") -> Any:
    """``torch.load(weights_only=True)``: a crafted pickle runs no code; any failure is a UsageError."""
    import torch  # the caller holds tensors or wants them, so torch is loaded: this module stays light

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
    except Exception as exc:  # noqa: BLE001 -- unpickling refused, truncated zip, not a torch file...
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"{what} {path} is not a valid weights-only torch file ({msg[:160]})") from None


def load_checkpoint(path: str | os.PathLike[str], keys: Iterable[str], what: str = "checkpoint") -> dict[str, Any]:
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
    import torch  # the caller holds tensors or wants them, so torch is loaded: this module stays light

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


def safe_np_load(path: str | os.PathLike[str], what: str = "dataset") -> dict[str, np.ndarray]:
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


def read_bounded_bytes(path: str | os.PathLike[str], what: str = "file", limit: int = MAX_JSON_BYTES) -> bytes:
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


def read_json(path: str | os.PathLike[str], what: str = "file", limit: int = MAX_JSON_BYTES) -> Any:
    """The JSON document in ``path``, a regular file of at most ``limit`` bytes (:func:`read_bounded_bytes`);
    UsageError if it is not one, or not JSON."""
    path = Path(path)
    data = read_bounded_bytes(path, what, limit)
    try:
        return json.loads(data.decode())
    except (ValueError, RecursionError) as exc:  # not UTF-8, not JSON, nested too deep, an int too long
        why = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise UsageError(f"{what} {path} is not valid JSON ({why[:160]})") from None


def read_json_dict(path: str | os.PathLike[str], what: str = "file") -> dict[str, Any]:
    """:func:`read_json` that must hold a JSON object."""
    obj = read_json(path, what)
    if not isinstance(obj, dict):
        raise UsageError(f"{what} {path} holds a JSON {type(obj).__name__}, not an object")
    return obj
