"""The run folder: its file names and its rules, in one place.

A run folder holds one training run (behaviour cloning, or one choreographer run). Its contract:

- ``config.json``: the run's identity (its config and where its inputs came from), plus a record
  of the machine it was made on (``"machine"``, never compared). Written when the run starts; a
  folder whose ``config.json`` differs holds another run and is refused (UsageError).
- ``checkpoint.pt``: present while the run is unfinished; resuming loads it (weights-only).
- the done marker (``result.json`` for a choreographer run, ``behaviours.pt`` for cloning): written
  after every other artifact. A folder holding it is complete and is never run again (the
  checkpoint is removed just after; one left by a kill in between is ignored).
- ``FAILED``: the diagnostic of a numerical fault or a crash; removed when the run starts again.
- ``.lock``: held by the process that runs it (a second one is refused, naming the first).

A missing folder, an empty one, or one holding only ``FAILED`` and ``.lock`` is a fresh start.
Statistics, the report and ``render`` read finished runs through :func:`read_config` and the
file names below.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

from introspect.errors import UsageError
from introspect.fileio import atomic_torch_save, atomic_write_json, atomic_write_text, check_writable_dir, os_fault
from introspect.loading import load_checkpoint, read_json
from introspect.locks import LOCK_NAME, DirectoryLock
from introspect.options import flag_of

CONFIG_FILE = "config.json"  # identity of the run (+ MACHINE_KEY)
RESULT_FILE = "result.json"  # a choreographer run's done marker: its final numbers
CHECKPOINT_FILE = "checkpoint.pt"  # only while unfinished
FAILED_FILE = "FAILED"  # a diagnostic; also the suffix of a single-file artifact's (``vae.FAILED``)
MODEL_FILE = "model.pt"  # a finished choreographer run's actor-critic and readout
TRAIN_CSV = "train.csv"  # a choreographer run: one row per training episode
EVAL_CSV = "eval.csv"  # a choreographer run: one row per evaluation
TB_DIR = "tb"  # a choreographer run's TensorBoard log (--tensorboard)
MACHINE_KEY = "machine"  # config.json's record of where the run was made (not compared on resume)
FRESH_FILES = frozenset({FAILED_FILE, LOCK_NAME})  # what a folder may hold and still be a fresh start

T = TypeVar("T")


class RunDir:
    """One run folder. ``kind`` names it in messages ("choreographer run"); ``done_file`` is the
    artifact written last, which marks it complete; ``config_cls``: the run's config dataclass, whose
    flags name the fields a different run differs in (an identity key that is not one of its fields,
    like ``behaviours``, is named ``--behaviours``)."""

    def __init__(self, path: str | Path, kind: str, done_file: str = RESULT_FILE, config_cls: type | None = None):
        self.path = Path(path)
        self.kind, self.done_file, self.config_cls = kind, done_file, config_cls
        self.config = self.path / CONFIG_FILE
        self.checkpoint = self.path / CHECKPOINT_FILE
        self.failed = self.path / FAILED_FILE
        self.done = self.path / done_file

    def _flag(self, key: str) -> str:
        return flag_of(self.config_cls, key) if self.config_cls is not None else key

    # ------------------------------------------------------------------ state
    def is_complete(self, identity: dict[str, Any]) -> bool:
        """True if the folder holds this run, finished; False if it is to be started or resumed.
        UsageError if it holds anything else (another run, foreign files, a file instead)."""
        if self.config.exists():
            old = read_json(self.config, "run config")
            if not isinstance(old, dict):
                raise UsageError(f"{self.config} holds a JSON {type(old).__name__}, not a run config; "
                                 "choose another --out")
            old = {k: v for k, v in old.items() if k != MACHINE_KEY}  # a record, not identity
            old = {**getattr(self.config_cls, "EARLIER_VALUES", {}), **old}  # fields it predates
            if old != identity:
                diff = sorted(self._flag(k) for k in set(old) | set(identity) if old.get(k) != identity.get(k))
                raise UsageError(f"{self.path} holds a different run (differs in {', '.join(diff)}); "
                                 "choose another --out")
            return self.done.exists()
        if self.path.exists() or self.path.is_symlink():
            if not self.path.is_dir():
                raise UsageError(f"{self.path} is not a folder; choose another --out")
            try:
                names = [p.name for p in self.path.iterdir()]
            except OSError as exc:
                raise os_fault(exc, "read the run folder", self.path) from None
            if any(n not in FRESH_FILES for n in names):
                raise UsageError(f"{self.path} is not an empty folder and holds no {self.kind}")
        return False

    def run(self, identity: dict[str, Any], body: Callable[[], T]) -> T | None:
        """``body()`` under the folder's lock, unless the run is complete (then None). Checked
        before the lock creates anything (bad input writes nothing), and again under it."""
        if self.is_complete(identity):
            return None
        check_writable_dir(self.path, "run folder")
        with DirectoryLock(self.path):
            if self.is_complete(identity):
                return None
            return body()

    # ------------------------------------------------------------------ writes (under the lock)
    def start(self, identity: dict[str, Any], machine: dict[str, Any]) -> None:
        """A fresh start: the folder, its ``config.json``; an earlier failure's note goes."""
        self.path.mkdir(parents=True, exist_ok=True)
        self.clear_failure()
        atomic_write_json(self.config, {**identity, MACHINE_KEY: machine})

    def clear_failure(self) -> None:
        """An earlier attempt failed (or was interrupted): this one starts clean."""
        self.failed.unlink(missing_ok=True)

    def fail(self, message: str) -> Path:
        """Write the diagnostic; returns where it is."""
        atomic_write_text(self.failed, message.rstrip("\n") + "\n")
        return self.failed

    def save_checkpoint(self, state: dict[str, Any]) -> None:
        atomic_torch_save(self.checkpoint, state)

    def load_checkpoint(self, keys: Iterable[str]) -> dict[str, Any] | None:
        """The checkpoint (weights-only, holding ``keys``), or None if there is none."""
        return load_checkpoint(self.checkpoint, keys) if self.checkpoint.exists() else None

    def finish(self, result: dict[str, Any] | None = None) -> None:
        """The done marker (``result`` as ``result.json``, if given; else the caller has written it),
        then the checkpoint goes."""
        if result is not None:
            atomic_write_json(self.done, result)
        self.checkpoint.unlink(missing_ok=True)

    def read_result(self) -> dict[str, Any]:
        """A finished choreographer run's ``result.json``."""
        result = read_json(self.path / RESULT_FILE, "run result")
        if not isinstance(result, dict):
            raise UsageError(f"{self.path / RESULT_FILE} holds a JSON {type(result).__name__}, not a run result")
        return result


def read_config(run_dir: str | Path) -> dict[str, Any]:
    """A run folder's ``config.json`` (UsageError if it is missing or not an object)."""
    path = Path(run_dir) / CONFIG_FILE
    cfg: Any = read_json(path, "run config")
    if not isinstance(cfg, dict):
        raise UsageError(f"{path} holds a JSON {type(cfg).__name__}, not a run config")
    return cfg


def checkpoint_mismatch(path: Path, exc: BaseException) -> UsageError:
    """The one line for a checkpoint whose contents do not fit the run that loads it."""
    msg = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
    return UsageError(f"checkpoint {path} does not fit this run ({msg}); remove it to start over")


# What loading a checkpoint's contents into a model/optimizer raises when they do not fit.
CHECKPOINT_ERRORS = (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError)
