"""A choreographer run's files, defined once for :mod:`.train`, which writes them, and the statistics and
``render``, which read them: the CSVs' columns and ``result.json`` (:class:`RunResult`). Its
``config.json`` is read as a :class:`~.config.ChoreographerConfig` (:func:`~.config.read_run_config`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from introspect.choreographer.config import ChoreographerConfig
from introspect.env import BEHAVIOURS
from introspect.errors import UsageError
from introspect.records import JSONRecord
from introspect.rundir import RESULT_FILE, RunDir

EPISODE, REWARD, SUCCESS, CHOICES = "episode", "reward", "success", "behaviours"
VALUE_COLUMNS = tuple(f"value_{b}" for b in BEHAVIOURS)  # the critic's value at each decision point
TRAIN_HEADER = [EPISODE, REWARD, SUCCESS, *VALUE_COLUMNS, CHOICES]  # train.csv: one row per training episode
EVAL_HEADER = [EPISODE, SUCCESS]  # eval.csv: one row per evaluation


SHIPPED = "shipped"  # the behaviours' provenance when none are given: the package's own


@dataclass(frozen=True)
class Provenance:
    """Where a run's inputs came from, as its ``config.json`` records them: part of the run's identity (a
    resumed run must read the same). Paths as given; a sweep's are relative to its folder."""

    behaviours: str = SHIPPED
    vae: str | None = None


def run_identity(config: ChoreographerConfig, provenance: Provenance | None) -> dict[str, Any]:
    """What a run folder's ``config.json`` holds, apart from the machine record: the config's fields and, if
    given, the provenance of its inputs."""
    return {**asdict(config), **(asdict(provenance) if provenance is not None else {})}


@dataclass(frozen=True)
class RunResult(JSONRecord):
    """A finished run's ``result.json``, its done marker: ``final_success`` is its last evaluation's, ``out``
    its folder as the training was given it. Written as ``to_json()``: the bytes of the dict it was before."""

    variant: str
    seed: int
    noise: float
    episodes: int
    final_success: float
    out: str


def read_run_result(run_dir: str | Path) -> RunResult:
    """A finished run's result (UsageError naming the file and what is wrong in it)."""
    values = RunDir(run_dir, "choreographer run").read_result()
    try:
        return RunResult.from_checked_json(values)
    except ValueError as exc:  # a scalar of the wrong kind, a key RunResult does not know
        raise UsageError(f"{Path(run_dir) / RESULT_FILE}: {exc}") from None
