"""A finished choreographer run's curves, read from its run folder, and whether it is whole.

A run directory holds ``eval.csv`` and ``train.csv``, whose columns :mod:`introspect.choreographer.records`
defines (``EVAL_HEADER``, ``TRAIN_HEADER``). Every cell is checked before it is used: an episode is a whole
number from 0 to ``MAX_EPISODES``, a success a fraction from 0 to 1, a reward or a critic's value a finite
number within ``VALUE_BOUND`` (a value's cell is empty where its decision point was not reached), the
behaviours the heads chosen (``0-1-2``, or empty). A run with any other cell is not used; the file, the
line and the cell say why.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from introspect.choreographer.config import read_run_config
from introspect.choreographer.records import (
    CHOICES,
    EPISODE,
    EVAL_HEADER,
    REWARD,
    SUCCESS,
    TRAIN_HEADER,
    VALUE_COLUMNS,
    read_run_result,
)
from introspect.env import BEHAVIOURS
from introspect.errors import MachineFault, UsageError
from introspect.loading import read_bounded_bytes
from introspect.options import MAX_EPISODES
from introspect.rundir import CONFIG_FILE, EVAL_CSV, FAILED_FILE, RESULT_FILE, TRAIN_CSV

DECISION_POINTS: tuple[str, ...] = BEHAVIOURS  # the choreographer decides at the start of each
# |reward| and |value| in train.csv: a run's rewards are +1 or -1 per decision point, and its values the
# critic's estimates of their discounted sums; a number beyond this is no run's (and would swamp the curves)
VALUE_BOUND = 1e6
MAX_CSV_BYTES = 100 * MAX_EPISODES  # a train.csv row is about 60 bytes: room for the longest run
MAX_FAILED_BYTES = 1 << 20  # a FAILED file holds a diagnostic of a few lines
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")  # what the runs write; no nan, inf, 1_0
_CHOICES = re.compile(rf"[0-{len(BEHAVIOURS) - 1}](?:-[0-{len(BEHAVIOURS) - 1}]){{0,{len(BEHAVIOURS) - 1}}}")


class RunLoadError(ValueError):
    """A run directory's CSV files are missing or malformed; ``incomplete``: cut short or unfinished."""

    def __init__(self, message: str, incomplete: bool = False):
        super().__init__(message)
        self.incomplete = incomplete


@dataclass(frozen=True)
class RunProblem:
    """Why a run is not used: its reason, and whether the run is incomplete (cut short, still running,
    killed) rather than failed."""

    reason: str
    incomplete: bool = False


@dataclass
class RunCurves:
    """One run's curves. ``train_values`` is N×3 (approach, grasp, retract), NaN where
    the decision point was not reached."""

    run_dir: str
    eval_episodes: np.ndarray
    eval_success: np.ndarray
    train_episodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    train_reward: np.ndarray = field(default_factory=lambda: np.zeros(0))
    train_success: np.ndarray = field(default_factory=lambda: np.zeros(0))
    train_values: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    train_behaviours: list[str] = field(default_factory=list)


def _shown(text: str) -> str:
    return repr(text) if len(text) <= 40 else repr(text[:40]) + "..."


def _number(text: str | None, where: str, low: float, high: float, kind: str, allow_empty: bool = False,
            whole: bool = False) -> float:
    """A cell as a number from ``low`` to ``high`` (NaN for an empty cell, if ``allow_empty``); a
    :class:`RunLoadError` naming ``where`` and saying it must be ``kind`` otherwise."""
    text = (text or "").strip()
    if text == "" and allow_empty:
        return math.nan
    x = float(text) if _NUMBER.fullmatch(text) else math.nan
    if not low <= x <= high or (whole and not x.is_integer()):
        raise RunLoadError(f"{where} must be {kind}, got {_shown(text) if text else 'an empty cell'}")
    return x


def _episodes(path: Path, rows: list[tuple[int, dict[str, str]]]) -> np.ndarray:
    kind = f"a whole number from 0 to {MAX_EPISODES:,}"
    return np.array([int(_number(r[EPISODE], f"{path}: line {n}: {EPISODE}", 0, MAX_EPISODES, kind, whole=True))
                     for n, r in rows], dtype=np.int64)


def _fractions(path: Path, rows: list[tuple[int, dict[str, str]]]) -> np.ndarray:
    return np.array([_number(r[SUCCESS], f"{path}: line {n}: {SUCCESS}", 0.0, 1.0, "a fraction from 0 to 1")
                     for n, r in rows], dtype=float)


def _bounded(text: str | None, where: str, allow_empty: bool = False) -> float:
    return _number(text, where, -VALUE_BOUND, VALUE_BOUND, f"a number from {-VALUE_BOUND:g} to {VALUE_BOUND:g}",
                   allow_empty)


def _choices(text: str | None, where: str) -> str:
    text = (text or "").strip()
    if text and not _CHOICES.fullmatch(text):
        raise RunLoadError(f"{where} must be the heads chosen at the decision points (such as "
                           f"{'-'.join(str(i) for i in range(len(BEHAVIOURS)))}), got {_shown(text)}")
    return text


def _read_rows(path: Path, required: Sequence[str]) -> list[tuple[int, dict[str, str]]]:
    """The rows of a CSV file, each with its line number; a row with more or fewer fields than the
    header (a file cut mid-line, a stray comma) is an error, never read as empty cells. The file must be a
    regular file of at most ``MAX_CSV_BYTES``."""
    try:
        text = read_bounded_bytes(path, "run file", MAX_CSV_BYTES).decode()
    except (UsageError, MachineFault) as exc:
        raise RunLoadError(str(exc)) from None
    except UnicodeDecodeError:
        raise RunLoadError(f"{path}: not a text CSV file") from None
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames or []
        missing = [c for c in required if c not in header]
        if missing:
            raise RunLoadError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = []
        for r in reader:
            if None in r or None in r.values():
                n = sum(v is not None for k, v in r.items() if k is not None) + len(r.get(None) or [])
                raise RunLoadError(f"{path}: line {reader.line_num} has {n} fields, the header {len(header)} "
                                   "(cut short?)")
            rows.append((reader.line_num, r))
        return rows
    except csv.Error as exc:
        raise RunLoadError(f"{path}: not a CSV file ({exc})") from None


def _dedupe_sorted(episodes: np.ndarray) -> np.ndarray:
    """Indices that sort by episode, keeping the *last* row of a repeated episode
    (a resumed run may re-write a row)."""
    last: dict[int, int] = {}
    for i, e in enumerate(episodes.tolist()):
        last[int(e)] = i
    return np.array([last[e] for e in sorted(last)], dtype=np.int64)


def load_run(run_dir: str | Path) -> RunCurves:
    """Read ``eval.csv`` (required) and ``train.csv`` (optional) of one run.

    Rows are sorted by episode; a repeated episode keeps its last row. Raises
    :class:`RunLoadError` when ``eval.csv`` is missing, empty or malformed, or a cell of either file is
    not within its bounds (the module's docstring); the message names the file, the line and the column."""
    run_dir = Path(run_dir)
    eval_path = run_dir / EVAL_CSV
    if not eval_path.is_file():
        raise RunLoadError(f"{run_dir}: missing eval.csv")
    ours = (run_dir / CONFIG_FILE).exists()  # a train-choreographer run: it must be whole
    if ours:
        for name in (EVAL_CSV, TRAIN_CSV):
            if (run_dir / name).is_file() and not _ends_with_newline(run_dir / name):
                raise RunLoadError(f"{run_dir}: incomplete: {name} does not end with a full line (cut short?)",
                                   incomplete=True)
    rows = _read_rows(eval_path, EVAL_HEADER)
    if not rows:
        raise RunLoadError(f"{eval_path}: no evaluation rows")
    ep, su = _episodes(eval_path, rows), _fractions(eval_path, rows)
    order = _dedupe_sorted(ep)
    run = RunCurves(str(run_dir), ep[order], su[order])

    train_path = run_dir / TRAIN_CSV
    if train_path.exists():
        # a train.csv without the choices column reads as choices unknown (empty)
        trows = _read_rows(train_path, [c for c in TRAIN_HEADER if c != CHOICES])
        if trows:
            tep, tsu = _episodes(train_path, trows), _fractions(train_path, trows)
            rew = np.array([_bounded(r[REWARD], f"{train_path}: line {n}: {REWARD}") for n, r in trows])
            val = np.array([[_bounded(r[c], f"{train_path}: line {n}: {c}", True) for c in VALUE_COLUMNS]
                            for n, r in trows], dtype=float).reshape(-1, len(VALUE_COLUMNS))
            beh = [_choices(r.get(CHOICES), f"{train_path}: line {n}: {CHOICES}") for n, r in trows]
            o = _dedupe_sorted(tep)
            run.train_episodes, run.train_reward, run.train_success = tep[o], rew[o], tsu[o]
            run.train_values = val[o]
            run.train_behaviours = [beh[i] for i in o]
    if ours:
        problem = incomplete_reason(run_dir, run)
        if problem is not None:
            raise RunLoadError(f"{run_dir}: incomplete: {problem}", incomplete=True)
    return run


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() == 0:
            return False
        f.seek(-1, 2)
        return f.read(1) == b"\n"


def incomplete_reason(run_dir: str | Path, run: RunCurves) -> str | None:
    """Why a train-choreographer run (a folder with ``config.json``) is not whole, or None: its
    ``eval.csv`` must hold exactly the evaluations and its ``train.csv`` exactly the training episodes
    its config promises, both ending with a full line, and its last evaluation must be the final
    success its ``result.json`` states."""
    run_dir = Path(run_dir)
    try:
        config = read_run_config(run_dir)
    except (UsageError, MachineFault) as exc:  # an unreadable file, or an odd one: why this run is not used
        return str(exc)
    n, every = config.episodes, config.eval_every
    for name in (EVAL_CSV, TRAIN_CSV):
        path = run_dir / name
        if not path.is_file():
            return f"no {name}"
        if not _ends_with_newline(path):
            return f"{name} does not end with a full line (cut short?)"
    promised = config.evaluation_points()
    got = [int(e) for e in run.eval_episodes]
    if got != promised:
        return (f"eval.csv holds {len(got)} of the {len(promised)} evaluations config.json promises "
                f"({n} episodes, one every {every}){'' if set(got) <= set(promised) else '; and others'}")
    tep = [int(e) for e in run.train_episodes]
    if tep != list(range(1, n + 1)):
        return f"train.csv holds {len(tep)} of the {n} training episodes config.json promises"
    if (run_dir / RESULT_FILE).exists():
        try:
            final = read_run_result(run_dir).final_success
        except (UsageError, MachineFault) as exc:
            return str(exc)
        if not abs(final - float(run.eval_success[-1])) <= 1e-5:  # a NaN final success is no match either
            return f"eval.csv ends at {run.eval_success[-1]:g}, result.json's final success is {final!r}"
    return None


def run_failure(run_dir: str | Path) -> RunProblem | None:
    """Why a run counts as failed (a ``FAILED`` file's message, unfinished, or no ``eval.csv``), else None."""
    run_dir = Path(run_dir)
    failed = run_dir / FAILED_FILE
    if (run_dir / RESULT_FILE).exists():
        failed = run_dir / ".no-such-file"  # finished after an earlier failure: the finish counts
    elif (run_dir / CONFIG_FILE).exists():  # a real run folder that has not finished
        if not failed.exists():
            return RunProblem("incomplete (no result.json): still running or killed", incomplete=True)
    if failed.exists():
        try:
            msg = read_bounded_bytes(failed, "failure diagnostic", MAX_FAILED_BYTES).decode(errors="replace").strip()
        except (UsageError, MachineFault) as exc:
            msg = f"FAILED ({exc})"
        return RunProblem(msg.splitlines()[0][:500] if msg else "FAILED (no message)")
    if not (run_dir / EVAL_CSV).is_file():
        return RunProblem("missing eval.csv" if run_dir.is_dir() else "run directory missing")
    return None
